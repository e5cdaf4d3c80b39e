"""Pilot: best-of-K self-imitation (expert iteration) from the DAgger policy.

Run from the repository root: ``python research/kickstart/pilots/self_improvement/si_pilot.py 0 8 64 6 1e-4 2 -``
(seed, K, seeds per round, rounds, learning rate, epochs; ``filtered_bc_k8.log``).
"""

import argparse
import json
import time

import numpy as np

from uav_marl.common.threads import limit_threads
from uav_marl.learn.imitation import Demonstrations, clone
from uav_marl.policy.predictors import load_policy
from uav_marl.sim.config import get_scenario
from uav_marl.sim.rollout import run_episodes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("seed", type=int, help="the shipped mappo-dagger-aco seed to start from")
    ap.add_argument("K", type=int, help="sampled episodes per seed")
    ap.add_argument("E", type=int, help="episode seeds per round")
    ap.add_argument("rounds", type=int)
    ap.add_argument("lr", type=float, help="the cloning's learning rate")
    ap.add_argument("epochs", type=int, help="the cloning's epochs per round")
    ap.add_argument("out", help="unused (the example passes -)")
    args = ap.parse_args()
    limit_threads(1)

    seed = args.seed
    K = args.K
    E = args.E
    rounds = args.rounds
    lr = args.lr
    epochs = args.epochs
    cfg = get_scenario("train")
    pred = load_policy(f"results/models/mappo-dagger-aco/seed_{seed}.json")

    def evaluate(tag):
        seeds = [10000 + k for k in range(100)]
        res = {}
        for mode in ("spread", "sample"):
            rows = run_episodes(pred, cfg, seeds, method="mappo-dagger-aco", action_mode=mode)
            res[mode] = (np.mean([r["observation_rate"] for r in rows]), np.mean([r["exploration_rate"] for r in rows]))
        print(tag, json.dumps(res), flush=True)
        return res

    log = [evaluate("round 0")]
    for r in range(rounds):
        t0 = time.perf_counter()
        seeds = [3_000_000 + 10_000 * seed + E * r + k for k in range(E)]
        samples = []
        for j in range(K):
            steps = []

            def rec(world, obs, actions, steps=steps):
                steps.append((obs.copy(), world.masks.astype(np.int8), actions.copy()))

            rows = run_episodes(pred, cfg, seeds, method=f"si-{r}-{j}", action_mode="sample", batch=E,
                                on_batch_step=rec)
            o = np.stack([s[0] for s in steps], 1)
            m = np.stack([s[1] for s in steps], 1)
            a = np.stack([s[2] for s in steps], 1)
            samples.append((o, m, a, np.array([[x["observation_rate"], x["exploration_rate"]] for x in rows])))
        rates = np.stack([s[3] for s in samples])  # (K, E, 2)
        z = (rates - rates.mean(0)) / (rates.std(0) + 1e-9)
        best = z.sum(-1).argmax(0)  # (E,)
        gain = rates[best, np.arange(E)].mean(0) - rates.mean((0, 1))
        obs_sel = np.stack([samples[best[e]][0][e] for e in range(E)])
        M = np.stack([samples[best[e]][1][e] for e in range(E)])
        A = np.stack([samples[best[e]][2][e] for e in range(E)]).astype(np.int64)
        t1 = time.perf_counter()
        demos = Demonstrations("self", seeds, obs_sel, M, A)
        stats = clone(pred.policy, demos, epochs=epochs, learning_rate=lr, seed=r, validation=0.1)
        pred.policy.set_training_mode(False)
        print(
            f"round {r + 1}: mean {rates.mean((0, 1))} selected gain {gain} rollouts {t1 - t0:.0f}s "
            f"clone {stats['seconds']:.0f}s acc {stats.get('val_accuracy')}",
            flush=True,
        )
        log.append(evaluate(f"round {r + 1}"))


if __name__ == "__main__":
    main()
