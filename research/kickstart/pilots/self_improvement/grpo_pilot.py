"""Pilot: group-relative policy gradient (GRPO-style) on common random numbers, from the DAgger policy.

Run from the repository root: ``python research/kickstart/pilots/self_improvement/grpo_pilot.py --seed 0 --iters 40
--lr 1e-4 --epochs 1 --eval_every 3`` (``grpo_lr1e-4.log``; ``--iters 30 --lr 3e-5 --epochs 2``: ``grpo_lr3e-5.log``).
"""

import argparse
import copy
import json
import time

import numpy as np
import torch as th

from uav_marl.common.threads import limit_threads
from uav_marl.policy.predictors import load_policy
from uav_marl.sim.config import get_scenario
from uav_marl.sim.rollout import run_episodes


def dist(obs, masks, net):
    return net.get_distribution({"obs": obs, "action_mask": masks}).distribution


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--K", type=int, default=16)
    ap.add_argument("--E", type=int, default=32)
    ap.add_argument("--iters", type=int, default=20)
    ap.add_argument("--lr", type=float, default=3e-5)
    ap.add_argument("--epochs", type=int, default=2)
    ap.add_argument("--clip", type=float, default=0.2)
    ap.add_argument("--kl", type=float, default=0.05)
    ap.add_argument("--mb", type=int, default=8192)
    ap.add_argument("--w_expl", type=float, default=1.0)
    ap.add_argument("--eval_every", type=int, default=2)
    ap.add_argument("--save", default=None)
    a = ap.parse_args()
    limit_threads(1)
    th.manual_seed(a.seed)
    cfg = get_scenario("train")
    pred = load_policy(f"results/models/mappo-dagger-aco/seed_{a.seed}.json")
    policy = pred.policy
    ref = copy.deepcopy(policy)
    ref.set_training_mode(False)
    opt = th.optim.Adam(policy.parameters(), lr=a.lr)

    def evaluate(tag):
        seeds = [10000 + k for k in range(100)]
        res = {}
        for mode in ("spread", "sample"):
            rows = run_episodes(pred, cfg, seeds, method="mappo-dagger-aco", action_mode=mode, batch=50)
            res[mode] = [round(float(np.mean([r[k] for r in rows])), 4)
                         for k in ("observation_rate", "exploration_rate")]
        print(tag, json.dumps(res), flush=True)

    evaluate("iter 0")
    for it in range(a.iters):
        t0 = time.perf_counter()
        seeds = [3_000_000 + 100_000 * a.seed + a.E * it + k for k in range(a.E)]
        obs_all, M, A, R = [], [], [], []
        policy.set_training_mode(False)
        for j in range(a.K):
            steps = []

            def rec(world, obs, actions, steps=steps):
                steps.append((obs.copy(), world.masks.astype(np.int8), actions.copy()))

            rows = run_episodes(
                pred, cfg, seeds, method=f"grpo-{it}-{j}", action_mode="sample", batch=a.E, on_batch_step=rec
            )
            obs_all.append(np.stack([s[0] for s in steps], 1))
            M.append(np.stack([s[1] for s in steps], 1))
            A.append(np.stack([s[2] for s in steps], 1))
            R.append([[x["observation_rate"], x["exploration_rate"]] for x in rows])
        R = np.array(R)  # (K, E, 2)
        z = (R - R.mean(0)) / (R.std(0) + 1e-9)
        s = z[..., 0] + a.w_expl * z[..., 1]
        adv = (s - s.mean(0)) / (s.std(0) + 1e-9)  # (K, E)
        obs_all = np.stack(obs_all)
        M = np.stack(M)
        A = np.stack(A)  # (K, E, T, n, ...)
        T, n = obs_all.shape[2], obs_all.shape[3]
        X = th.as_tensor(obs_all.reshape(-1, *obs_all.shape[4:]), dtype=th.float32)
        Mk = th.as_tensor(M.reshape(-1, 9), dtype=th.float32)
        Ac = th.as_tensor(A.reshape(-1), dtype=th.long)
        Ad = th.as_tensor(np.repeat(adv.reshape(-1), T * n), dtype=th.float32)
        t1 = time.perf_counter()
        with th.no_grad():
            old = th.cat(
                [dist(X[i : i + a.mb], Mk[i : i + a.mb], policy).log_prob(Ac[i : i + a.mb])
                 for i in range(0, len(X), a.mb)]
            )
        policy.set_training_mode(True)
        stats = []
        g = th.Generator().manual_seed(it)
        for _ in range(a.epochs):
            order = th.randperm(len(X), generator=g)
            for i in range(0, len(X), a.mb):
                idx = order[i : i + a.mb]
                d = dist(X[idx], Mk[idx], policy)
                logp = d.log_prob(Ac[idx])
                ratio = th.exp(logp - old[idx])
                pg = -th.min(ratio * Ad[idx], th.clamp(ratio, 1 - a.clip, 1 + a.clip) * Ad[idx]).mean()
                with th.no_grad():
                    rp = dist(X[idx], Mk[idx], ref).probs
                p = d.probs
                kl = (p * (th.log(p + 1e-12) - th.log(rp + 1e-12))).sum(-1).mean()
                loss = pg + a.kl * kl
                opt.zero_grad()
                loss.backward()
                th.nn.utils.clip_grad_norm_(policy.parameters(), 1.0)
                opt.step()
                stats.append((float(pg.detach()), float(kl.detach()), float((ratio.detach() - 1).abs().mean())))
        policy.set_training_mode(False)
        st = np.mean(stats, 0)
        print(
            f"iter {it + 1}: group mean {R.mean((0, 1)).round(4)} pg {st[0]:.4f} kl {st[1]:.4f} |r-1| {st[2]:.4f} "
            f"rollout {t1 - t0:.0f}s update {time.perf_counter() - t1:.0f}s",
            flush=True,
        )
        if (it + 1) % a.eval_every == 0:
            evaluate(f"iter {it + 1}")
        if a.save:
            th.save(policy.state_dict(), a.save)


if __name__ == "__main__":
    main()
