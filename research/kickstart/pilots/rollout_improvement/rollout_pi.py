"""Pilot: one step of rollout policy improvement (Bertsekas) with common random numbers, distilled.

The diagnosis (README "Why PPO does not move"): at the DAgger policy, the part of PPO's advantage that
depends on a UAV's own action is about 0.08 of its standard deviation, so PPO's updates are mostly
noise. Here each action is instead compared with the others in the *same* future: the world is
branched into one copy per (UAV, action) with the same random streams (targets, sensor), the UAV
takes that action, everyone else the policy's, and all follow the policy (``spread``) for ``H``
steps; the branch score is the metrics' own gain over those steps (observation rate (7) +
exploration rate (9), both exact partial sums). The improved action is the best branch (the policy's
own when no branch beats it). The team acts with the improved actions (so the labelled states are the
improved policy's), the labels are cloned into the policy with a small step, and the result is
evaluated on the validation seeds.

    python rollout_pi.py POLICY.json OUT_DIR [--episodes 48] [--horizon 10] [--every 4] [--futures 4]
        [--belief] [--w-expl W] [--z Z] [--soft TAU]

With ``--soft`` the team plays the policy itself and the policy moves towards ``pi exp(gain / TAU)``
on the labelled states instead. The result is ``OUT_DIR/policy.json`` (the shipped format): the
``POLICY.json`` of a next round.
"""
from __future__ import annotations

import argparse
import copy
import json
import time
from pathlib import Path

import numpy as np

from uav_marl.common.threads import limit_threads
from uav_marl.learn.imitation import Demonstrations, clone
from uav_marl.policy.predictors import load_policy
from uav_marl.sim.config import get_scenario
from uav_marl.sim.rollout import policy_actions, run_episodes
from uav_marl.sim.world import World


def score(w: World, w_expl: float = 1.0) -> np.ndarray:
    """Observation rate (7) + ``w_expl`` x exploration rate (9) accrued so far, per copy (their exact
    partial sums: each target's observed steps over ``V T``, each cell's last covered step over ``T L^2``)."""
    c = w.config
    T = c.max_steps
    return (w.target_observed_steps.sum(axis=1) / (c.n_targets * T)
            + w_expl * w.coverage.reshape(w.batch, -1).sum(axis=1) / (T * c.n_cells))


def sample_targets(probability: np.ndarray, n_targets: int, rng: np.random.Generator) -> np.ndarray:
    """Target positions ``(n_targets, 2)`` drawn from one UAV's map ``P_i`` (``(W, H)``): the cells it
    believes occupied (``P > 0.6``, most probable first) hold one target each, the rest are drawn
    without replacement in proportion to ``P`` elsewhere; a uniform offset inside the cell."""
    p = probability.reshape(-1)
    believed = np.flatnonzero(p > 0.6)
    believed = believed[np.argsort(-p[believed], kind="stable")][:n_targets]
    rest = np.setdiff1d(np.arange(p.size), believed)
    weights = p[rest] / p[rest].sum()
    drawn = rng.choice(rest, n_targets - len(believed), replace=False, p=weights)
    cells = np.concatenate([believed, drawn])
    height = probability.shape[1]
    return np.stack([cells // height, cells % height], axis=1) + rng.random((n_targets, 2))


def improved_actions(pred, world: World, base: np.ndarray, horizon: int, futures: int,
                     key: tuple[int, ...], belief_targets: bool = False, w_expl: float = 1.0,
                     z: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Each UAV's best first action against the policy's continuation (copy 0 of ``world``), and the
    gain of each (UAV, action) branch over the policy's own action (``nan``: unavailable).

    Each branch is played in ``futures`` random futures, fresh streams drawn from ``key`` (not the
    episode's own: the labels must not know the future), the same futures for every branch. With
    ``belief_targets`` the targets of UAV ``i``'s branches start where ``sample_targets`` draws them
    from ``P_i`` (one draw per future), not at their true positions: the teacher then knows what the
    UAV knows of the targets (the UAVs' true positions and the global coverage it still uses).
    An action replaces the policy's own only where its gain, paired by future, is more than ``z``
    standard errors above 0 (``z = 0``: any gain)."""
    n = world.config.n_uavs
    avail = world.masks[0].astype(bool)  # (n, 9)
    uav, act = np.nonzero(avail)
    first = np.repeat(base[None, :], len(uav), axis=0)
    first[np.arange(len(uav)), uav] = act
    k = len(uav)
    w = world.replicate(0, k * futures)
    for m in range(futures):
        targets, sensors = (np.random.default_rng([*key, m, i]) for i in (0, 1))
        w.target_rngs[m * k : (m + 1) * k] = [copy.deepcopy(targets) for _ in range(k)]
        w.sensor_rngs[m * k : (m + 1) * k] = [copy.deepcopy(sensors) for _ in range(k)]
    if belief_targets:
        rng = np.random.default_rng([*key, futures, 2])
        probability = world.probability()[0]
        drawn = np.stack([[sample_targets(probability[i], world.config.n_targets, rng) for i in range(n)]
                          for _ in range(futures)])  # (futures, n, V, 2)
        w.target_positions = drawn[np.repeat(np.arange(futures), k), np.tile(uav, futures)]
        w.target_cells = np.floor(w.target_positions).astype(np.int64)
    start = score(w, w_expl)
    w.step(np.tile(first, (futures, 1)), check=False)
    for _ in range(min(horizon, world.config.max_steps - world.t) - 1):
        w.step(policy_actions(pred, w, w.observations(), "spread")[0], check=False)
    per_future = np.full((futures, n, 9), np.nan)
    per_future[:, uav, act] = (score(w, w_expl) - start).reshape(futures, k)
    diff = per_future - per_future[:, np.arange(n), base][:, :, None]  # paired by future
    gain = diff.mean(axis=0)  # (n, 9), nan where unavailable
    se = diff.std(axis=0, ddof=1) / np.sqrt(futures) if futures > 1 else np.zeros_like(gain)
    passed = np.nan_to_num(gain, nan=-np.inf) > np.maximum(z * np.nan_to_num(se), 1e-12)
    candidate = np.where(passed, gain, -np.inf)
    best = np.where(passed.any(axis=1), candidate.argmax(axis=1), base)
    return best, gain


def label_episodes(pred, config, seeds, horizon: int, every: int, futures: int, belief_targets: bool,
                   w_expl: float, z: float, act_base: bool = False):
    """Episodes played by the improved policy (``act_base``: by the policy itself), labelled; also
    the labelled states' windows, masks, policy probabilities and gains (for the soft update)."""
    obs_all, mask_all, act_all, rows, gains, changed = [], [], [], [], [], []
    soft = {"obs": [], "masks": [], "probs": [], "gains": []}
    for s in seeds:
        world = World(config, 1)
        world.reset([s])
        o_ep, m_ep, a_ep = [], [], []
        for t in range(config.max_steps):
            observations = world.observations()
            actions, probs, _ = policy_actions(pred, world, observations, "spread")
            base, obs = actions[0], observations[0]
            if t % every == 0:
                best, gain = improved_actions(pred, world, base, horizon, futures, (s, t), belief_targets, w_expl, z)
                changed.append(best != base)
                gains.append(gain)
                soft["obs"].append(obs), soft["masks"].append(world.masks[0].copy())
                soft["probs"].append(probs[0]), soft["gains"].append(gain)
            else:
                best = base
            o_ep.append(obs), m_ep.append(world.masks[0].astype(np.int8)), a_ep.append(best)
            world.step((base if act_base else best)[None, :])
        m = world.metrics(0)
        rows.append({"seed": s, "observation_rate": m["observation_rate"], "exploration_rate": m["exploration_rate"]})
        print(json.dumps(rows[-1]), flush=True)
        obs_all.append(np.stack(o_ep)), mask_all.append(np.stack(m_ep)), act_all.append(np.stack(a_ep))
    return (Demonstrations("rollout", list(seeds), np.stack(obs_all), np.stack(mask_all),
                           np.stack(act_all).astype(np.int64), rows), np.stack(gains), np.stack(changed),
            {k: np.concatenate(v) for k, v in soft.items()})


def fit_distribution(policy, X, M, Q, epochs: int, optimizer, batch_size: int = 512, generator=None) -> None:
    """``epochs`` passes of cross-entropy from the target distributions ``Q`` (rows, 9) to the
    policy's on windows ``X`` and masks ``M`` (tensors), minibatches in a random order."""
    import torch as th

    policy.set_training_mode(True)
    for _ in range(epochs):
        for idx in th.randperm(len(X), generator=generator).split(batch_size):
            dist = policy.get_distribution({"obs": X[idx], "action_mask": M[idx]})
            logp = th.log(dist.distribution.probs.clamp_min(1e-12))
            loss = -(Q[idx] * logp).sum(dim=1).mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
    policy.set_training_mode(False)


def soft_update(policy, soft, tau: float, epochs: int, lr: float, batch_size: int = 512, seed: int = 0) -> dict:
    """KL-regularised policy improvement on the labelled states: cross-entropy towards
    ``q(a) ~ pi_old(a) exp(gain(a) / tau)`` over the available actions (MPO's / mirror descent's
    improved policy; a gain of one ``tau`` multiplies an action's odds by e)."""
    import torch as th

    masks = soft["masks"].astype(bool)
    logits = np.log(np.maximum(soft["probs"], 1e-12)) + np.nan_to_num(soft["gains"], nan=0.0) / tau
    logits = np.where(masks, logits, -np.inf)
    q = np.exp(logits - logits.max(axis=1, keepdims=True))
    q /= q.sum(axis=1, keepdims=True)
    X = th.as_tensor(soft["obs"], dtype=th.float32)
    M = th.as_tensor(masks, dtype=th.float32)
    Q = th.as_tensor(q, dtype=th.float32)
    optimizer = th.optim.Adam(policy.parameters(), lr=lr)
    fit_distribution(policy, X, M, Q, epochs, optimizer, batch_size, th.Generator().manual_seed(seed))
    kl = float((q * (np.log(np.maximum(q, 1e-12)) - np.log(np.maximum(soft["probs"], 1e-12)))).sum(axis=1).mean())
    return {"states": len(X), "tau": tau, "mean_kl_target_to_old": kl,
            "share_target_argmax_changed": float((q.argmax(1) != soft["probs"].argmax(1)).mean())}


def evaluate(pred, config, seeds, tag):
    out = {}
    for mode in ("spread", "sample"):
        r = run_episodes(pred, config, seeds, method="mappo-dagger-aco", action_mode=mode, batch=50)
        out[mode] = {k: float(np.mean([x[k] for x in r])) for k in ("observation_rate", "exploration_rate")}
    print(tag, json.dumps(out), flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("policy")
    ap.add_argument("out")
    ap.add_argument("--episodes", type=int, default=48)
    ap.add_argument("--horizon", type=int, default=10)
    ap.add_argument("--every", type=int, default=4)
    ap.add_argument("--futures", type=int, default=4)
    ap.add_argument("--belief", action="store_true", help="branch targets drawn from the UAV's own map")
    ap.add_argument("--w-expl", type=float, default=1.0, help="weight of the exploration rate in the score")
    ap.add_argument("--z", type=float, default=0.0, help="relabel only gains this many standard errors above 0")
    ap.add_argument("--soft", type=float, default=None, metavar="TAU",
                    help="act with the policy and move it towards pi exp(gain / TAU) on the labelled states "
                         "instead of cloning the improved actions")
    ap.add_argument("--epochs", type=int, default=4)
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--seed-base", type=int, default=3_000_000)
    ap.add_argument("--val-episodes", type=int, default=100)
    a = ap.parse_args()
    limit_threads(1)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    config = get_scenario("train")
    pred = load_policy(a.policy)  # a previous round's OUT/policy.json starts the next round
    started = time.perf_counter()
    seeds = [a.seed_base + k for k in range(a.episodes)]
    base_rows = run_episodes(pred, config, seeds, method="mappo-dagger-aco", action_mode="spread", batch=50)
    demos, gains, changed, soft = label_episodes(pred, config, seeds, a.horizon, a.every, a.futures, a.belief,
                                                 a.w_expl, a.z, act_base=a.soft is not None)
    label_s = time.perf_counter() - started
    np.save(out / "gains.npy", gains)
    g = np.nan_to_num(gains, nan=-np.inf).max(axis=2)  # (states, n): best gain over the own action
    summary = {
        "args": vars(a), "label_seconds": label_s,
        "policy_spread_on_label_seeds": {k: float(np.mean([r[k] for r in base_rows]))
                                         for k in ("observation_rate", "exploration_rate")},
        "played_on_label_seeds": {k: float(np.mean([r[k] for r in demos.episodes]))
                                          for k in ("observation_rate", "exploration_rate")},
        "share_of_labels_changed": float(changed.mean()),
        "mean_best_gain": float(np.maximum(g, 0).mean()),
    }
    print(json.dumps(summary), flush=True)
    val = list(range(10000, 10000 + a.val_episodes))
    summary["validation_before"] = evaluate(pred, config, val, "before")
    if a.soft is not None:
        summary["soft_update"] = soft_update(pred.policy, soft, a.soft, a.epochs, a.lr)
    else:
        stats = clone(pred.policy, demos, epochs=a.epochs, learning_rate=a.lr, batch_size=512)
        summary["clone"] = {k: v for k, v in stats.items() if k != "history"}
    summary["validation_after"] = evaluate(pred, config, val, "after")
    export(pred.policy, a.policy, out, summary)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))


def export(policy, start: str, out: Path, summary: dict) -> None:
    """The improved policy in the shipped format (``out/policy.{json,pt}``): the start's metadata,
    so ``uav-marl evaluate --method METHOD --model out/policy.json`` evaluates it."""
    from uav_marl.policy.predictors import export_policy

    meta = json.loads(Path(start).read_text())
    for key in ("format", "parameters", "sha256"):
        meta.pop(key, None)
    meta.update(run=f"rollout_improvement/{out.name}", final_eval=summary.get("validation_after", {}))
    export_policy(policy, out / "policy", meta)


if __name__ == "__main__":
    main()
