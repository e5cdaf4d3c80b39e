"""One world of B copies against B one-copy worlds: environment steps per second (training scenario).

    python benchmarks/bench_batch.py [--steps 200] [--batches 1 16 64 256]

Each measurement steps ``B`` copies for ``--steps`` steps with random valid actions and builds the
observations every step (what a policy needs): ``World(config, B)`` as one array program, against
``B`` one-copy worlds (the env's) stepped one after the other; env steps/s counts every copy's
step. Both run in this process, interleaved, best of ``--repeats``; one thread.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import uav_marl
from uav_marl.threads import limit_threads
from uav_marl.world import World


def sequential(config, batch: int, steps: int) -> float:
    worlds = []
    for s in range(batch):
        w = World(config, 1)
        w.reset([s])
        worlds.append(w)
    rng = np.random.default_rng(0)
    start = time.perf_counter()
    for _ in range(steps):
        for w in worlds:
            w.step(np.argmax(rng.random(w.masks.shape) * w.masks, axis=-1))
            w.observations()
    return batch * steps / (time.perf_counter() - start)


def batched(config, batch: int, steps: int) -> float:
    bw = World(config, batch)
    bw.reset(list(range(batch)))
    rng = np.random.default_rng(0)
    start = time.perf_counter()
    for _ in range(steps):
        bw.step(np.argmax(rng.random(bw.masks.shape) * bw.masks, axis=-1))
        bw.observations()
    return batch * steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 16, 64, 256])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    limit_threads(1)
    config = uav_marl.get_scenario("train")
    print("| B | B one-copy worlds, env steps/s | one world of B copies, env steps/s | ratio |\n|---|---|---|---|")
    for b in args.batches:
        seq = bat = 0.0
        for _ in range(args.repeats):
            seq = max(seq, sequential(config, b, max(args.steps // max(b // 16, 1), 20)))
            bat = max(bat, batched(config, b, args.steps))
        print(f"| {b} | {seq:,.0f} | {bat:,.0f} | {bat / seq:.2f} |", flush=True)


if __name__ == "__main__":
    main()
