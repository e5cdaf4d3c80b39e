"""One world of B copies against B one-copy worlds: environment steps per second (training scenario).

    python benchmarks/bench_batch.py [--steps 200] [--batches 1 16 64 256]
    python benchmarks/bench_batch.py --variant obs_clock=true exploration_reward=coverage

Each measurement steps ``B`` copies for ``--steps`` steps with random valid actions and builds the
observations every step (what a policy needs): ``World(config, B)`` as one array program, against
``B`` one-copy worlds (the env's) stepped one after the other; env steps/s counts every copy's
step. Both run in this process, interleaved, best of ``--repeats``; one thread.

``--variant FIELD=VALUE ...`` measures instead what scenario options cost: one world of B copies
of the training scenario against the same with the options set (values read as JSON, else as
strings), interleaved, as a ratio.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

import uav_marl
from uav_marl.common.threads import limit_threads
from uav_marl.sim.world import World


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
    parser.add_argument("--variant", nargs="+", metavar="FIELD=VALUE", default=None,
                        help="time these ScenarioConfig options against the training scenario")
    args = parser.parse_args()
    limit_threads(1)
    config = uav_marl.get_scenario("train")
    if args.variant:
        variant = config.replace(**dict(_option(text) for text in args.variant))
        print(f"| B | training scenario, env steps/s | with {' '.join(args.variant)}, env steps/s | ratio |\n"
              "|---|---|---|---|")
        for b in args.batches:
            base = var = 0.0
            for _ in range(args.repeats):
                base = max(base, batched(config, b, args.steps))
                var = max(var, batched(variant, b, args.steps))
            print(f"| {b} | {base:,.0f} | {var:,.0f} | {var / base:.2f} |", flush=True)
        return
    print("| B | B one-copy worlds, env steps/s | one world of B copies, env steps/s | ratio |\n|---|---|---|---|")
    for b in args.batches:
        seq = bat = 0.0
        for _ in range(args.repeats):
            seq = max(seq, sequential(config, b, max(args.steps // max(b // 16, 1), 20)))
            bat = max(bat, batched(config, b, args.steps))
        print(f"| {b} | {seq:,.0f} | {bat:,.0f} | {bat / seq:.2f} |", flush=True)


def _option(text: str) -> tuple[str, object]:
    if "=" not in text:
        raise SystemExit(f"--variant takes FIELD=VALUE, got {text!r}")
    field, value = text.split("=", 1)
    try:
        return field, json.loads(value)
    except json.JSONDecodeError:
        return field, value


if __name__ == "__main__":
    main()
