"""Environment speed: steps per second through the PettingZoo parallel API, and the step split.

    python benchmarks/bench_env.py [--steps 5000] [--repeats 3]

Random valid actions are drawn from the action masks in one vectorised call per step. The printed
``env steps/s`` is the best of ``--repeats`` timed runs (the machine is shared: the minimum time is
the least disturbed). The split times the parts of ``World.step`` and, as "pettingzoo layer +
observations", everything else in ``env.step`` (action checks, observation windows, dicts).
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

import uav_marl
from uav_marl import ScenarioConfig

CASES = {
    "train (20x20, 5 UAVs, 7 targets)": uav_marl.SCENARIOS["train"],
    "40x40, 10 UAVs, 20 targets": uav_marl.SCENARIOS["40x40"].replace(n_uavs=10),
    "80x80, 40 UAVs, 40 targets": ScenarioConfig(width=80, height=80, n_uavs=40, n_targets=40),
}


def random_valid_actions(rng: np.random.Generator, agents: list[str], infos: dict) -> dict:
    masks = np.stack([infos[a]["action_mask"] for a in agents])
    actions = np.argmax(rng.random(masks.shape) * masks, axis=1)
    return dict(zip(agents, actions.tolist()))


def run(config: ScenarioConfig, steps: int, seed: int = 0, timings: dict | None = None) -> float:
    env = uav_marl.parallel_env(config)
    rng = np.random.default_rng(seed)
    _, infos = env.reset(seed=seed)
    env.world.timings = timings
    done = 0
    start = time.perf_counter()
    while done < steps:
        if not env.agents:
            _, infos = env.reset()
        _, _, _, _, infos = env.step(random_valid_actions(rng, env.agents, infos))
        done += 1
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}, one process")
    print(f"{args.steps} env steps per run, best of {args.repeats}; random valid actions\n")
    rows = []
    for name, config in CASES.items():
        steps = max(args.steps // max(1, config.n_uavs * config.n_cells // 2000), 200)
        best = min(run(config, steps) for _ in range(args.repeats))
        timings: dict[str, float] = {}
        total = run(config, steps, timings=timings)
        timings["pettingzoo layer + observations"] = total - sum(timings.values())
        per_step_us = 1e6 * best / steps
        rows.append((name, config, steps / best, per_step_us))
        print(f"{name}: {steps / best:,.0f} env steps/s ({per_step_us:,.1f} us/step, "
              f"{steps / best * config.n_uavs:,.0f} agent steps/s)")
        for part, seconds in timings.items():
            print(f"    {part:<34s} {1e6 * seconds / steps:8.1f} us/step  ({100 * seconds / total:4.1f}%)")
    print("\nscaling: us per step / (n_uavs x cells)")
    for name, config, _, per_step_us in rows:
        print(f"    {name:<34s} {1e3 * per_step_us / (config.n_uavs * config.n_cells):8.3f} ns")


if __name__ == "__main__":
    main()
