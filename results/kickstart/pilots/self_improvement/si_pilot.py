"""Pilot: best-of-K self-imitation (expert iteration) from the DAgger policy.

Run from the repository root: ``python results/kickstart/pilots/self_improvement/si_pilot.py 0 8 64 6 1e-4 2 -``
(seed, K, seeds per round, rounds, learning rate, epochs; ``filtered_bc_k8.log``).
"""

import json
import sys
import time

import numpy as np

from uav_marl.config import get_scenario
from uav_marl.imitation import Demonstrations, clone
from uav_marl.predictors import load_policy
from uav_marl.rollout import run_episodes
from uav_marl.threads import limit_threads

limit_threads(1)

seed = int(sys.argv[1])
K = int(sys.argv[2])
E = int(sys.argv[3])
rounds = int(sys.argv[4])
lr = float(sys.argv[5])
epochs = int(sys.argv[6])
out = sys.argv[7]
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

        rows = run_episodes(pred, cfg, seeds, method=f"si-{r}-{j}", action_mode="sample", batch=E, on_batch_step=rec)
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
