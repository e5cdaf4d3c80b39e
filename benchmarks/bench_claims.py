"""What deciding in index order costs: a policy reading ``obs_claims`` (one forward pass per UAV
index and step, ``rollout.policy_actions``) against one without the channel (one pass per step for
every UAV), the same episodes in lockstep, as a ratio measured in one run.

    python benchmarks/bench_claims.py [--episodes 16] [--repeats 3]

A: the shipped ``mappo-bc-planner-claims`` seed 0; B: the shipped ``mappo-bc-planner`` seed 0 (the
same network reading one channel fewer). Each row: the training scenario or a Fig. 7 point, A and B
timed in turn, ``--repeats`` interleaved rounds, the best of each (the machine may be shared).
Printed: seconds per episode (all copies in one batch) and the ratio A / B.

Then PPO's training loop (skipped with ``--no-ppo``): SB3's ``learn`` for ``--rollouts`` rollouts of
``mappo-dagger-planner-claims``'s network and PPO settings on 8 env copies, ``planner-filter``
labelling every step as in DAgger (A: ``obs_claims``, the
policy decoding each team in index order and ``ClaimsCallback`` filling the kept observations; B:
the same without the channel, one forward pass per step), interleaved, best of ``--repeats``.
Printed: env steps per second and the ratio B / A (how many times longer A takes).
"""

from __future__ import annotations

import argparse
import platform
import time

from uav_marl import SCENARIOS
from uav_marl.bench.harness import cached_predictor, default_models
from uav_marl.common.threads import limit_threads
from uav_marl.methods import registry
from uav_marl.sim.rollout import run_episodes

POINTS = {"train (20x20, 5 UAVs)": SCENARIOS["train"], "40x40, 10 UAVs": SCENARIOS["40x40"].replace(n_uavs=10)}
METHODS = ("mappo-bc-planner-claims", "mappo-bc-planner")


def episode_time(method: str, config, episodes: int) -> float:
    predictor = cached_predictor(method, None, str(default_models(method)[0]))
    config = config.replace(**registry.get(method).eval_overrides())
    start = time.perf_counter()
    run_episodes(predictor, config, list(range(episodes)), method=method, action_mode="spread", batch=episodes)
    return (time.perf_counter() - start) / episodes


def ppo_steps_per_second(claims: bool, rollouts: int) -> float:
    from stable_baselines3.common.callbacks import CallbackList

    from uav_marl.envs.vec_env import make_vec_env
    from uav_marl.learn.callbacks import ClaimsCallback
    from uav_marl.learn.train import build_model

    method = "mappo-dagger-planner-claims"
    spec = registry.get(method)
    config = SCENARIOS["train"].replace(**{**spec.eval_overrides(), "obs_claims": claims})
    params = spec.make_params({"n_envs": 8})
    venv = make_vec_env(config, params.n_envs, include_state=True, teacher=params.teacher)  # DAgger's labels
    model = build_model(method, venv, params, seed=0)
    steps = rollouts * params.n_envs * params.n_steps
    start = time.perf_counter()
    model.learn(total_timesteps=steps * config.n_uavs, callback=CallbackList([ClaimsCallback()] if claims else []))
    venv.close()
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--rollouts", type=int, default=2, help="PPO rollouts per timing")
    parser.add_argument("--no-ppo", dest="ppo", action="store_false", help="skip PPO's training loop")
    args = parser.parse_args()
    limit_threads(1)
    print(f"python {platform.python_version()}, {platform.machine()}, one process, {args.episodes} episodes in "
          f"lockstep, best of {args.repeats} interleaved rounds\n")
    print("| scenario | A: claims, decoded in order, s/episode | B: one pass per step, s/episode | A / B |")
    print("|---|---|---|---|")
    for name, config in POINTS.items():
        best = {m: float("inf") for m in METHODS}
        for _ in range(args.repeats):
            for m in METHODS:
                best[m] = min(best[m], episode_time(m, config, args.episodes))
        a, b = (best[m] for m in METHODS)
        print(f"| {name} | {a:.3f} | {b:.3f} | {a / b:.2f} |")
    if args.ppo:
        print(f"\nPPO on the training scenario, 8 copies, {args.rollouts} rollouts (collection, update) per timing\n")
        print("| A: claims, decoded in order, env steps/s | B: one pass per step, env steps/s | B / A |")
        print("|---|---|---|")
        best = {True: 0.0, False: 0.0}
        for _ in range(args.repeats):
            for claims in (True, False):
                best[claims] = max(best[claims], ppo_steps_per_second(claims, args.rollouts))
        print(f"| {best[True]:.0f} | {best[False]:.0f} | {best[False] / best[True]:.2f} |")


if __name__ == "__main__":
    main()
