"""The Bayes filter's cost: a world step with ``belief_filter`` ``local`` or ``team`` against the
paper's maps alone, at the three scales of Fig. 7, as a ratio measured in one run.

    python benchmarks/bench_filter.py [--steps 400] [--repeats 5] [--batch 1 16]

For each scale and batch size the three beliefs are timed in turn, ``--repeats`` rounds, each time
the best of the rounds (the machine is shared: the minimum is the least disturbed); the same seeds
and random actions for all three. Printed: microseconds per world step (all copies) and the ratio
to the paper's step.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from uav_marl import SCENARIOS
from uav_marl.common.threads import limit_threads
from uav_marl.sim.world import World

SCALES = {"20x20, 5 UAVs, 10 targets": SCENARIOS["20x20"], "30x30, 5 UAVs, 15 targets": SCENARIOS["30x30"],
          "40x40, 10 UAVs, 20 targets": SCENARIOS["40x40"].replace(n_uavs=10)}
BELIEFS = ("none", "local", "team")


def step_time(config, batch: int, steps: int, seed: int = 0) -> float:
    world = World(config, batch)
    world.reset(list(range(seed, seed + batch)))
    rng = np.random.default_rng(seed)
    actions = rng.integers(0, 9, (steps, batch, config.n_uavs))
    start = time.perf_counter()
    for k in range(steps):
        if world.t >= config.max_steps:
            world.reset(list(range(seed, seed + batch)))
        world.step(actions[k], check=False)
    return (time.perf_counter() - start) / steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--batch", type=int, nargs="+", default=[1, 16])
    args = parser.parse_args()
    limit_threads(1)
    print(f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}, one process, "
          f"{args.steps} world steps per timing, best of {args.repeats} interleaved rounds\n")
    print("| scale | copies | paper maps, us/step | + local filter | ratio | + team filter | ratio |")
    print("|---|---|---|---|---|---|---|")
    for name, base in SCALES.items():
        for batch in args.batch:
            configs = {b: base.replace(belief_filter=b) for b in BELIEFS}
            best = {b: float("inf") for b in BELIEFS}
            for _ in range(args.repeats):
                for b in BELIEFS:
                    best[b] = min(best[b], step_time(configs[b], batch, args.steps))
            us = {b: 1e6 * best[b] for b in BELIEFS}
            print(f"| {name} | {batch} | {us['none']:,.0f} | {us['local']:,.0f} | {us['local'] / us['none']:.2f}x | "
                  f"{us['team']:,.0f} | {us['team'] / us['none']:.2f}x |", flush=True)


if __name__ == "__main__":
    main()
