"""Old against new in one run: environment speed and evaluation episodes per second, as ratios.

    python benchmarks/bench_compare.py --baseline /path/to/old/checkout [--repeats 3]

Each measurement runs in a fresh process with ``PYTHONPATH`` (and the working folder) set to one
checkout, alternating baseline and current, best of ``--repeats``; the ratio is current / baseline
speed (> 1: the current tree is faster). Both trees must be importable with this interpreter.

- ``env``: environment steps per second through the PettingZoo parallel API, random valid actions,
  at ``bench_env.py``'s three scales (training scenario, 40x40 / 10 UAVs, 80x80 / 40 UAVs).
- ``batched world``: ``bench_batch.py``'s rate: ``B`` copies stepped as one world, observations built
  every step (trees before issue 18: ``uav_marl.batch.BatchedWorld``).
- ``evaluate``: marginal seconds per episode of ``uav-marl evaluate --jobs 1`` (everything an
  episode costs, model loading included; start-up cancels out) for each method given (learned
  methods need a model in each tree: ``--model-baseline`` / ``--model-current``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ENV_SNIPPET = r"""
import json, sys, time
import numpy as np
import uav_marl
from uav_marl.common.threads import limit_threads
limit_threads(1)  # what every process of the suite does first
if sys.argv[1] == "80x80":  # bench_env.py's third scale
    config = uav_marl.ScenarioConfig(width=80, height=80, n_uavs=int(sys.argv[2]), n_targets=40)
else:
    config = uav_marl.get_scenario(sys.argv[1], int(sys.argv[2]))
steps = int(sys.argv[3])
env = uav_marl.parallel_env(config)
rng = np.random.default_rng(0)
_, infos = env.reset(seed=0)
done = 0
start = time.perf_counter()
while done < steps:
    if not env.agents:
        _, infos = env.reset()
    masks = np.stack([infos[a]["action_mask"] for a in env.agents])
    actions = np.argmax(rng.random(masks.shape) * masks, axis=1)
    _, _, _, _, infos = env.step(dict(zip(env.agents, actions.tolist())))
    done += 1
print(json.dumps({"steps_per_s": steps / (time.perf_counter() - start)}))
"""

BATCH_SNIPPET = r"""
import json, sys, time
import numpy as np
import uav_marl
from uav_marl.common.threads import limit_threads
limit_threads(1)  # what every process of the suite does first
try:  # trees before the one batch-first world (issue 18) had uav_marl.batch.BatchedWorld
    from uav_marl.batch import BatchedWorld as World
except ImportError:
    from uav_marl.sim.world import World
config = uav_marl.get_scenario("train")
batch, steps = int(sys.argv[1]), int(sys.argv[2])
world = World(config, batch)
world.reset(list(range(batch)))
rng = np.random.default_rng(0)
start = time.perf_counter()
for _ in range(steps):
    world.step(np.argmax(rng.random(world.masks.shape) * world.masks, axis=-1))
    world.observations()
print(json.dumps({"steps_per_s": batch * steps / (time.perf_counter() - start)}))
"""


def run_in(tree: Path, args: list[str], threads: int = 1) -> str:
    env = dict(os.environ, PYTHONPATH=str(tree), OMP_NUM_THREADS=str(threads), OPENBLAS_NUM_THREADS=str(threads),
               MKL_NUM_THREADS=str(threads))
    out = subprocess.run([sys.executable, *args], cwd=tree, env=env, capture_output=True, text=True, check=True)
    return out.stdout


def env_speed(tree: Path, scenario: str, uavs: int, steps: int) -> float:
    return json.loads(run_in(tree, ["-c", ENV_SNIPPET, scenario, str(uavs), str(steps)]).strip().splitlines()[-1])[
        "steps_per_s"]


def batch_speed(tree: Path, batch: int, steps: int) -> float:
    return json.loads(run_in(tree, ["-c", BATCH_SNIPPET, str(batch), str(steps)]).strip().splitlines()[-1])[
        "steps_per_s"]


def command_seconds(tree: Path, method: str, episodes: int, model: str | None) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        args = ["-m", "uav_marl", "evaluate", "--method", method, "--scenario", "train", "--episodes", str(episodes),
                "--jobs", "1", "--out", f"{tmp}/e.csv"]
        if model:
            args += ["--model", model]
        start = time.perf_counter()
        run_in(tree, args)
        return time.perf_counter() - start


def evaluate_seconds(tree: Path, method: str, episodes: int, model: str | None) -> float:
    """Marginal seconds per episode (start-up and imports cancel): (T(1 + E) - T(1)) / E."""
    return (command_seconds(tree, method, 1 + episodes, model) - command_seconds(tree, method, 1, model)) / episodes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", required=True, type=Path, help="the old checkout")
    parser.add_argument("--current", type=Path, default=Path(__file__).resolve().parent.parent)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--methods", nargs="*", default=["random", "acmommt", "aco", "greedy"])
    parser.add_argument("--learned", default=None, help="a learned method to time too")
    parser.add_argument("--model-baseline", default=None)
    parser.add_argument("--model-current", default=None)
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--batches", type=int, nargs="*", default=[1, 16, 64, 256],
                        help="batched-world sizes to time (bench_batch.py's)")
    args = parser.parse_args()
    trees = {"baseline": args.baseline.resolve(), "current": args.current.resolve()}
    print(f"baseline {trees['baseline']}\ncurrent  {trees['current']}\n")
    print("| workload | baseline | current | current / baseline speed |\n|---|---|---|---|")
    for scenario, uavs, share in (("train", 5, 1), ("40x40", 10, 4), ("80x80", 40, 40)):
        best = {k: 0.0 for k in trees}
        for _ in range(args.repeats):
            for name, tree in trees.items():
                best[name] = max(best[name], env_speed(tree, scenario, uavs, max(args.steps // share, 100)))
        print(f"| env steps/s, {scenario} {uavs} UAVs | {best['baseline']:,.0f} | {best['current']:,.0f} | "
              f"{best['current'] / best['baseline']:.2f} |", flush=True)
    for batch in args.batches:
        best = {k: 0.0 for k in trees}
        for _ in range(args.repeats):
            for name, tree in trees.items():
                best[name] = max(best[name], batch_speed(tree, batch, max(args.steps // batch, 20)))
        print(f"| batched world, B = {batch}: env steps/s (train, with observations) | {best['baseline']:,.0f} | "
              f"{best['current']:,.0f} | {best['current'] / best['baseline']:.2f} |", flush=True)
    jobs = [(m, None, None) for m in args.methods]
    if args.learned:
        jobs.append((args.learned, args.model_baseline, args.model_current))
    for method, model_a, model_b in jobs:
        best = {k: float("inf") for k in trees}
        for _ in range(args.repeats):
            for name, tree in trees.items():
                model = model_a if name == "baseline" else model_b
                best[name] = min(best[name], evaluate_seconds(tree, method, args.episodes, model))
        print(f"| evaluate {method}: s/episode (train scenario, {args.episodes} episodes, 1 job) | "
              f"{best['baseline']:.3f} | {best['current']:.3f} | {best['baseline'] / best['current']:.2f} |",
              flush=True)


if __name__ == "__main__":
    main()
