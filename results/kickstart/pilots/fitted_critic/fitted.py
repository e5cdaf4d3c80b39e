"""Pilot: a critic of each UAV's own action fitted on branched worlds, then one soft policy improvement.

Why (README "Why PPO does not move from here", "Rollout improvement on branched worlds"): at the
DAgger policy the part of PPO's advantage that depends on a UAV's own action is 0.08 of its spread,
and the branched-world labels that plan on the true state improve the policy a great deal
(+0.05 / +0.06) but cannot be cloned from the window: their argmax depends on where the targets
really are. What a UAV can act on is the *expected* gain of each action given what it sees,
``A(o, a) = E[gain(s, a) | o]``. The privileged gains are unbiased samples of ``gain(s, a)`` at
the true state ``s``, so a regression of them on the window ``o`` estimates exactly that (a
critic of the observation, fitted on returns with the world's future noise taken out by common
random numbers). This script

1. ``label``: plays the policy (``spread``) on fresh seeds, ``batch`` episodes in lockstep; every
   ``every``-th step it branches every episode into one copy per (UAV, available action) and
   ``futures`` fresh random futures (the same for all branches of a state), the UAV takes that
   action and the others the policy's, then all follow the policy for ``horizon`` steps; per branch
   the exact partial sums of the observation rate (7) and of the exploration rate (9) over those
   steps, minus the policy's own action's (paired by future). Chunks of ``batch`` episodes are
   written atomically to ``OUT/chunks/`` and skipped when present, so an interrupted run resumes;
   ``--worker i --workers n`` splits the chunks between processes.
2. ``fit``: regresses the two gains (each standardised) on the window with a copy of the policy's
   own window extractor and a new linear head of 2 x 9, masked squared error on the available
   actions (each row's own action at 0), episodes split 90 / 10 for a held-out check (R^2 per
   head; the labelled gains of the action the critic picks, against the oracle's pick); then the
   improved policy ``q(a) ~ pi(a | o) exp(A(o, a) / tau)`` with ``A = A_obs + w A_expl`` in units
   of its labels' standard deviation. ``--play-ws`` / ``--play-taus`` play it directly on the
   validation seeds (``10000 + k``); ``--merge`` writes it, exactly, as one policy of twice the
   width (``merge``) to ``OUT/NAME/policy.json``; otherwise it is distilled into a copy of the
   policy (cross-entropy on the labelled states and on ``--distill-episodes`` whole episodes
   labelled by the critic; ``--raw``: on the privileged gains themselves, the control). Either
   is evaluated on the validation seeds (``OUT/NAME/summary.json``).
3. ``features``: replays the labelled episodes and writes more inputs per labelled state
   (``extra_channels``); ``fit --extra NAME`` fits the critic on the window plus some of them. The
   labels do not depend on what the critic reads, so inputs can be compared on the same labels.
   ``--extra summary`` (the ``obs_summary`` channels) can be merged: the policy then observes them
   (plugin method ``pilot-fpi-summary``); the others are diagnostics (fit only). ``fit --gates``
   reports, on the held-out rows, the pick's labelled gains when the UAVs a gate marks as
   tracking keep their action (``gated_picks``).

    python fitted.py label POLICY.json OUT [--episodes 480] [--batch 8] [--futures 2] [--horizon 10]
        [--every 4] [--seed-base 5000000] [--worker 0 --workers 2]
    python fitted.py fit POLICY.json OUT NAME [--w-expl 0.6] [--tau 0.2] [--merge] [--play-ws W ...]
        [--play-taus TAU ...] [--skip-distill] [--distill-episodes N] [--raw] [--extra NAME] [--gates]
    python fitted.py features POLICY.json OUT
"""
from __future__ import annotations

import argparse
import copy
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from uav_marl.config import get_scenario
from uav_marl.grid import block_means
from uav_marl.predictors import load_policy
from uav_marl.rollout import policy_actions
from uav_marl.threads import limit_threads
from uav_marl.world import World

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "rollout_improvement"))
from rollout_pi import evaluate, fit_distribution  # noqa: E402  (the sibling pilot's)


def parts(w: World) -> tuple[np.ndarray, np.ndarray]:
    """The observation rate (7) and the exploration rate (9) accrued so far, per copy: each target's
    observed steps over ``V T``, each cell's last covered step over ``T L^2`` (exact partial sums)."""
    c = w.config
    T = c.max_steps
    return (w.target_observed_steps.sum(axis=1) / (c.n_targets * T),
            w.coverage.reshape(w.batch, -1).sum(axis=1) / (T * c.n_cells))


def branch_gains(pred, world: World, base: np.ndarray, horizon: int, futures: int, keys) -> tuple:
    """Per copy ``b`` of ``world``, UAV and action: the gain in observation and in exploration over
    the policy's own action ``base[b]`` (``(B, n, 9)`` each, ``nan`` where unavailable), with the
    true state now and ``futures`` fresh futures drawn from ``keys[b]`` (not the episode's own)."""
    B, n = base.shape
    bb, uu, aa = np.nonzero(world.masks.astype(bool))
    K = len(bb)
    first = base[bb].copy()
    first[np.arange(K), uu] = aa
    w = World(world.config, K * futures)
    w.load_copies(world, np.tile(bb, futures))
    for m in range(futures):
        gens = [(np.random.default_rng([*keys[b], m, 0]), np.random.default_rng([*keys[b], m, 1])) for b in range(B)]
        for j in range(K):
            w.target_rngs[m * K + j] = copy.deepcopy(gens[bb[j]][0])
            w.sensor_rngs[m * K + j] = copy.deepcopy(gens[bb[j]][1])
    o0, e0 = parts(w)
    w.step(np.tile(first, (futures, 1)), check=False)
    for _ in range(min(horizon, world.config.max_steps - world.t) - 1):
        w.step(policy_actions(pred, w, w.observations(), "spread")[0], check=False)
    o1, e1 = parts(w)
    out = []
    for d in (o1 - o0, e1 - e0):
        per = np.full((futures, B, n, 9), np.nan)
        per[:, bb, uu, aa] = d.reshape(futures, K)
        own = np.take_along_axis(per, np.broadcast_to(base[None, :, :, None], (futures, B, n, 1)), axis=3)
        out.append((per - own).mean(axis=0))
    return tuple(out)


def label_chunk(pred, config, seeds, horizon: int, every: int, futures: int) -> dict:
    world = World(config, len(seeds))
    world.reset(list(seeds))
    rec = {k: [] for k in ("obs", "masks", "probs", "base", "gain_obs", "gain_expl", "seed", "t")}
    for t in range(config.max_steps):
        obs = world.observations()
        actions, probs, _ = policy_actions(pred, world, obs, "spread")
        if t % every == 0:
            g_obs, g_expl = branch_gains(pred, world, actions, horizon, futures, [(int(s), t) for s in seeds])
            rec["obs"].append(obs.astype(np.float16))
            rec["masks"].append(world.masks.astype(bool))
            rec["probs"].append(probs.astype(np.float32))
            rec["base"].append(actions.astype(np.int8))
            rec["gain_obs"].append(g_obs.astype(np.float32))
            rec["gain_expl"].append(g_expl.astype(np.float32))
            rec["seed"].append(np.asarray(seeds, dtype=np.int64))
            rec["t"].append(np.full(len(seeds), t, dtype=np.int64))
        world.step(actions)
    out = {k: np.concatenate(v) for k, v in rec.items()}
    m = [world.metrics(b) for b in range(len(seeds))]
    out["episode_seed"] = np.asarray(seeds, dtype=np.int64)
    out["episode_obs"] = np.asarray([x["observation_rate"] for x in m])
    out["episode_expl"] = np.asarray([x["exploration_rate"] for x in m])
    return out


def label(a) -> None:
    out = Path(a.out) / "chunks"
    out.mkdir(parents=True, exist_ok=True)
    config = get_scenario("train")
    pred = load_policy(a.policy)
    seeds = [a.seed_base + k for k in range(a.episodes)]
    chunks = [seeds[i:i + a.batch] for i in range(0, len(seeds), a.batch)]
    for i, chunk in enumerate(chunks):
        path = out / f"chunk_{chunk[0]}.npz"
        if i % a.workers != a.worker or path.exists():
            continue
        started = time.perf_counter()
        data = label_chunk(pred, config, chunk, a.horizon, a.every, a.futures)
        tmp = path.with_suffix(".tmp.npz")
        np.savez_compressed(tmp, **data)
        os.replace(tmp, path)
        print(json.dumps({"chunk": chunk[0], "episodes": len(chunk), "seconds": round(time.perf_counter() - started, 1),
                          "observation_rate": round(float(data["episode_obs"].mean()), 4),
                          "exploration_rate": round(float(data["episode_expl"].mean()), 4)}), flush=True)
    (Path(a.out) / "label_args.json").write_text(json.dumps(vars(a), indent=2))


# the critic's channels beyond the window, as indices into ``extra_channels``
EXTRA = {"window": [], "summary": [0, 1], "privileged": [0, 1, 2, 3], "history": [4, 5, 6, 7],
         "true-window": [2], "true-blocks": [3], "memory": [8, 9], "true-disc": [2], "true-outside": [2],
         "evidence": [4, 5]}
DIAGNOSTIC = ("privileged", "history", "true-window", "true-blocks", "memory", "true-disc", "true-outside",
              "evidence")
# the true targets' window channel kept only inside (outside) the UAV's sensing disc (R_s = 3)
DISC_ONLY = {"true-disc": True, "true-outside": False}


def sensing_disc(size: int, radius: float = 3.0) -> np.ndarray:
    """``(size, size)``: the window cells within ``radius`` of its centre (the training scenario's disc)."""
    d = np.arange(size) - size // 2
    return (d[:, None] ** 2 + d[None, :] ** 2) <= radius ** 2
MEMORY = (0.5, 0.8)  # the smoothing factors of the averages of P that ``extra_channels`` reads
HISTORY = 8  # steps of P maps that ``extra_channels`` reads


def extra_channels(world: World, past: list, averages: list) -> np.ndarray:
    """float16 ``(B, n, 10, L_o, L_o)``: what the critic of ``--extra`` may read beyond the window.
    0-1: the ``obs_summary`` channels (block means of the UAV's whole ``P`` and ``E / t``: an
    observation a policy may have). 2-3, for the diagnostic only: the true targets (each UAV's
    window of the true occupancy and its block means over the grid), which no policy observes.
    4-7: the UAV's own past ``P`` maps ``past`` (newest last) read through its window now: one, two
    and three steps ago, and the largest over the last ``HISTORY`` steps. With ``eta`` 0.1 the
    belief forgets a detection within a step or two, so this is what a UAV could remember of where
    targets were (a function of its own observations). 8-9: the windows of ``averages``, the UAV's
    own exponential averages of its ``P`` map, ``A_t = l A_{t-1} + (1 - l) P_t`` for each ``l`` of
    ``MEMORY``: with ``P_F`` 0.1 a UAV's disc has about three false detections a step, which an
    average over steps tells from a target that stays."""
    c = world.config
    state = world.global_state()
    window = (lambda maps: world.windows(maps, outside=0.0)[:, :, None])  # noqa: E731
    now = world.probability()
    older = [past[-k] if len(past) >= k else np.full_like(now, 0.5) for k in (1, 2, 3)]
    return np.concatenate([
        block_means(now, c.obs_size)[:, :, None],
        block_means(world.search_status / float(max(world.t, 1)), c.obs_size)[:, :, None],
        window(state[:, 0]),
        np.broadcast_to(block_means(state[:, 0], c.obs_size)[:, None, None],
                        (world.batch, c.n_uavs, 1, c.obs_size, c.obs_size)),
        *[window(m) for m in older],
        window(np.max(past, axis=0) if past else np.full_like(now, 0.5)),
        *[window(m) for m in averages],
    ], axis=2).astype(np.float16)


def features(a) -> None:
    """Replays each labelled chunk's episodes (the policy is deterministic with ``spread`` and the
    world's streams are the seeds') and writes ``chunks/extra_<first seed>.npz``: ``extra_channels``
    at the labelled steps, the replayed windows checked against the chunk's."""
    folder = Path(a.out) / "chunks"
    pred = load_policy(a.policy)
    config = get_scenario("train")
    for path in sorted(folder.glob("chunk_*[0-9].npz")):
        target = folder / path.name.replace("chunk_", "extra_")
        if target.exists():
            continue
        chunk = dict(np.load(path))
        seeds = [int(s) for s in chunk["episode_seed"]]
        world = World(config, len(seeds))
        world.reset(seeds)
        steps = sorted(set(chunk["t"].tolist()))
        rec, windows, past, averages = [], [], [], [world.probability() for _ in MEMORY]
        for t in range(config.max_steps):
            obs = world.observations()
            averages = [lam * m + (1 - lam) * world.probability() for lam, m in zip(MEMORY, averages)]
            if t in steps:
                rec.append(extra_channels(world, past, averages))
                windows.append(obs.astype(np.float16))
            past = [*past[-(HISTORY - 1):], world.probability()]
            world.step(policy_actions(pred, world, obs, "spread")[0])
        if not np.array_equal(np.concatenate(windows), chunk["obs"]):
            raise SystemExit(f"{path}: the replayed episodes' windows differ from the labelled ones")
        tmp = target.with_suffix(".tmp.npz")
        np.savez_compressed(tmp, extra=np.concatenate(rec))
        os.replace(tmp, target)
        print(f"{target.name}: {len(seeds)} episodes replayed, windows identical", flush=True)


def load_chunks(folder: Path, extra: str = "window") -> dict:
    files = sorted((folder / "chunks").glob("chunk_*[0-9].npz"))
    if not files:
        raise SystemExit(f"no labelled chunks in {folder / 'chunks'}: run `fitted.py label` first")
    parts_ = [dict(np.load(f)) for f in files]
    if EXTRA[extra]:  # the critic's input beyond the window, channels first
        for f, p in zip(files, parts_):
            more = f.with_name(f.name.replace("chunk_", "extra_"))
            if not more.exists():
                raise SystemExit(f"no {more.name} for --extra {extra}: run `fitted.py features` first")
            channels = np.load(more)["extra"][:, :, EXTRA[extra]]
            if extra == "evidence":  # detections that persist: min(P_t, P_t-1), min(P_t, P_t-1, P_t-2)
                now = p["obs"][:, :, :1]
                channels = np.concatenate([np.minimum(now, channels[:, :, :1]),
                                           np.minimum(now, channels.min(axis=2, keepdims=True))], axis=2)
            if extra in DISC_ONLY:  # the true targets inside, or only outside, the sensing disc
                disc = sensing_disc(channels.shape[-1])
                channels = channels * (disc if DISC_ONLY[extra] else ~disc)
            p["obs"] = np.concatenate([p["obs"], channels], axis=2)
    return {k: np.concatenate([p[k] for p in parts_]) for k in parts_[0]}


def fit(a) -> None:
    import torch as th

    limit_threads(1)
    th.manual_seed(a.seed)
    data = load_chunks(Path(a.out), a.extra)
    n_rows, n = data["base"].shape
    obs = data["obs"].reshape(n_rows * n, *data["obs"].shape[2:]).astype(np.float32)
    masks = data["masks"].reshape(n_rows * n, 9)
    probs = data["probs"].reshape(n_rows * n, 9)
    raw = {k: data[f"gain_{k}"].reshape(n_rows * n, 9) for k in ("obs", "expl")}
    sigma = {k: float(np.nanstd(v[masks])) for k, v in raw.items()}
    seed_of_row = np.repeat(data["seed"], n)
    episodes = np.unique(seed_of_row)
    rng = np.random.default_rng(a.seed)
    held = np.isin(seed_of_row, rng.choice(episodes, max(1, len(episodes) // 10), replace=False))
    target = np.stack([np.nan_to_num(raw[k] / sigma[k], nan=0.0) for k in ("obs", "expl")], axis=1)  # (N, 2, 9)

    def scale(w: float) -> float:
        """The standard deviation of the labels ``observation + w x exploration``: the unit of ``tau``."""
        return float(np.nanstd((raw["obs"] + w * raw["expl"])[masks]))

    def combine(two, w: float):
        """``(A_obs + w A_expl) / scale(w)`` from the two standardised heads (arrays or tensors)."""
        return (sigma["obs"] * two[:, 0] + w * sigma["expl"] * two[:, 1]) / scale(w)

    pred = load_policy(a.policy)
    policy = pred.policy
    extractor = widened(copy.deepcopy(policy.pi_features_extractor), obs.shape[1])
    head = th.nn.Linear(extractor.features_dim, 18)
    th.nn.init.zeros_(head.weight), th.nn.init.zeros_(head.bias)  # starts at "no action gains"
    net = th.nn.Sequential()  # for .parameters()
    net.add_module("extractor", extractor), net.add_module("head", head)

    def predict2(x, m, b):
        """The fitted gains in observation and exploration (standardised) of each action over the
        policy's own action ``b`` (0 there): ``(rows, 2, 9)``."""
        f = head(extractor({"obs": x, "action_mask": m})).view(-1, 2, 9)
        return f - f.gather(2, b[:, None, None].expand(-1, 2, 1))

    X = th.as_tensor(obs)
    M = th.as_tensor(masks, dtype=th.float32)
    Y = th.as_tensor(target, dtype=th.float32)
    Bi = th.as_tensor(data["base"].reshape(-1).astype(np.int64))
    train_idx = th.as_tensor(np.flatnonzero(~held))
    optimizer = th.optim.Adam(net.parameters(), lr=a.critic_lr)
    started = time.perf_counter()
    history = []
    for epoch in range(a.critic_epochs):
        for idx in train_idx[th.randperm(len(train_idx))].split(512):
            err = (predict2(X[idx], M[idx], Bi[idx]) - Y[idx]) * M[idx][:, None, :]
            loss = (err ** 2).sum() / (2 * M[idx].sum())
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        history.append(heldout_fit(predict2, X, M, Bi, held, masks, target, sigma, sorted({a.w_expl, *a.play_ws})))
        print("critic epoch", epoch, json.dumps(history[-1]), flush=True)
    critic_s = time.perf_counter() - started
    gates = gated_picks(predict2, X, M, Bi, held, masks, target, sigma, a.w_expl, Path(a.out)) if a.gates else {}
    with th.no_grad():
        fitted2 = np.concatenate([predict2(X[i:i + 4096], M[i:i + 4096], Bi[i:i + 4096]).numpy()
                                  for i in range(0, len(X), 4096)])
    advantage = combine(target, a.w_expl) if a.raw else combine(fitted2, a.w_expl)
    config = get_scenario("train").replace(obs_summary=a.extra == "summary")  # the windows the critic reads
    val = list(range(10000, 10000 + a.val_episodes))
    played = {}
    if not a.raw:  # the improved policy itself, before any distillation: pi exp(A / tau) played directly
        for w in a.play_ws:
            for tau in a.play_taus:
                critic = lambda x, m, b, w=w: combine(predict2(x, m, b), w)  # noqa: E731
                key = f"w={w} tau={tau}"
                played[key] = evaluate(Improved(pred, critic, tau), config, val, f"played {key}")
    # soft improvement on every labelled state (the held-out tenth included: its labels were not fitted)
    q = improved_distribution(probs, masks, advantage, a.tau)
    kl = float((q * (np.log(np.maximum(q, 1e-12)) - np.log(np.maximum(probs, 1e-12)))).sum(axis=1).mean())
    changed = float((q.argmax(1) != probs.argmax(1)).mean())
    predict = lambda x, m, b: combine(predict2(x, m, b), a.w_expl)  # noqa: E731  (the distillation's critic)
    summary = {"args": vars(a), "played_before_distillation": played,
               "rows": int(len(X)), "episodes": int(len(episodes)), "gain_sigma": sigma,
               "critic_seconds": critic_s, "critic_history": history, "gates": gates,
               "improvement": {"mean_kl_target_to_old": kl, "share_target_argmax_changed": changed},
               "labelled_episodes_played": {"observation_rate": float(data["episode_obs"].mean()),
                                            "exploration_rate": float(data["episode_expl"].mean())}}
    print(json.dumps(summary["improvement"]), flush=True)
    out = Path(a.out) / a.name
    out.mkdir(parents=True, exist_ok=True)
    if a.skip_distill:
        (out / "summary.json").write_text(json.dumps(summary, indent=2))
        return
    if a.merge:  # the improved policy itself, exactly, as one network of twice the width
        with th.no_grad():  # the head's two halves combined as ``predict`` combines its outputs
            weight = combine(head.weight.view(2, 9, -1).transpose(0, 1), a.w_expl) / a.tau
            bias = combine(head.bias.view(2, 9).T, a.w_expl) / a.tau
        path = merge(policy, extractor, weight, bias, a.policy, out, a.method, obs.shape[1])
        merged = load_policy(path)
        check = Improved(pred, predict, a.tau)
        x, m_ = obs[:20000], masks[:20000]
        diff = np.abs(merged.action_probabilities(x, m_)[0] - check.action_probabilities(x, m_)[0]).max()
        print(f"merged network: largest difference to pi exp(A / tau) on 20,000 labelled rows {diff:.2e}", flush=True)
        summary["merge"] = {"max_abs_probability_difference": float(diff), "parameters": merged.info["parameters"]}
        summary["validation_after"] = evaluate(merged, config, val, "merged")
        (out / "summary.json").write_text(json.dumps(summary, indent=2))
        return
    # the distillation: the labelled states' q, then (``--distill-episodes``) the states of whole
    # episodes, played first by the improved policy and then by the student (DAgger), each step
    # labelled with the improved policy's q: the critic labels any state at the cost of a forward pass
    teacher = Improved(copy.deepcopy(pred), predict, a.tau)
    sets = [(X, M, th.as_tensor(q, dtype=th.float32))]
    distill_seeds = [a.distill_seed_base + k for k in range(a.distill_episodes)]
    rounds = [distill_seeds[r::a.distill_rounds] for r in range(a.distill_rounds)] if distill_seeds else [[]]
    optimizer = th.optim.Adam(policy.parameters(), lr=a.lr)
    started = time.perf_counter()
    for r, seeds_r in enumerate(rounds):
        if seeds_r:
            sets.append(collect(teacher if r == 0 else pred, teacher, config, seeds_r))
        Xa, Ma, Qa = (th.cat([s_[i] for s_ in sets]) for i in range(3))
        fit_distribution(policy, Xa, Ma, Qa, a.epochs, optimizer)
        with th.no_grad():
            agree = float((policy.get_distribution({"obs": Xa[-20000:], "action_mask": Ma[-20000:]}).distribution.probs
                           .argmax(1) == Qa[-20000:].argmax(1)).float().mean())
        print(f"distillation round {r}: {len(Xa)} rows, agreement with q's argmax on the newest {min(20000, len(Xa))} "
              f"{agree:.3f}", flush=True)
    summary["distillation"] = {"rows": int(len(Xa)), "seconds": time.perf_counter() - started, "agreement": agree}
    summary["validation_after"] = evaluate(pred, config, val, "after")
    export(policy, a.policy, out, summary, a.method)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))


def widened(extractor, channels: int):
    """``extractor`` (a copy of the policy's window CNN) reading ``channels`` input channels: the
    first convolution's weights for the window's own channels kept, zeros for the new ones, so the
    fit starts from the window critic's features."""
    import torch as th

    conv = extractor.cnn[0]
    if conv.in_channels == channels:
        return extractor
    wide = th.nn.Conv2d(channels, conv.out_channels, conv.kernel_size, padding=conv.padding)
    with th.no_grad():
        wide.weight.zero_()
        wide.weight[:, :conv.in_channels] = conv.weight
        wide.bias.copy_(conv.bias)
    extractor.cnn[0] = wide
    return extractor


def improved_distribution(probs: np.ndarray, masks: np.ndarray, advantage: np.ndarray, tau: float) -> np.ndarray:
    """``q(a) ~ pi(a) exp(A(a) / tau)`` over the available actions; ``tau = 0``: all on the argmax of
    ``A`` (the policy's own action at 0, so it stays where no action gains)."""
    if tau == 0:
        q = np.zeros_like(probs)
        q[np.arange(len(q)), np.where(masks, advantage, -np.inf).argmax(axis=1)] = 1.0
        return q
    logits = np.where(masks, np.log(np.maximum(probs, 1e-12)) + np.where(masks, advantage, 0.0) / tau, -np.inf)
    q = np.exp(logits - logits.max(axis=1, keepdims=True))
    return q / q.sum(axis=1, keepdims=True)


class Improved:
    """The improved policy ``pi exp(A / tau)`` as a policy predictor for ``uav_marl.rollout`` (the
    policy and the fitted critic, both evaluated per step): what the distillation aims at."""

    def __init__(self, pred, predict, tau: float):
        self.pred, self.predict, self.tau = pred, predict, tau

    def initial_state(self, rows: int):
        return None

    def action_probabilities(self, observations, masks, state=None, episode_start=None):
        import torch as th

        probs, _ = self.pred.action_probabilities(observations[:, :self.pred.channels], masks)
        base = np.where(masks.astype(bool), probs, -1.0).argmax(axis=1)
        with th.no_grad():
            adv = self.predict(th.as_tensor(observations, dtype=th.float32),
                               th.as_tensor(np.asarray(masks, dtype=np.float32)), th.as_tensor(base)).numpy()
        return improved_distribution(probs, masks.astype(bool), adv, self.tau), None


def export(policy, start: str, out: Path, summary: dict, method: str) -> None:
    """The improved policy in the shipped format (``out/policy.{json,pt}``) under ``method`` (the
    plugin ``fpi.py`` registers it), the start's other metadata kept:
    ``UAV_MARL_PLUGINS=fpi uav-marl evaluate --method pilot-fpi --model out/policy.json``."""
    from uav_marl.predictors import export_policy

    meta = json.loads(Path(start).read_text())
    for key in ("format", "parameters", "sha256"):
        meta.pop(key, None)
    meta.update(method=method, run=f"fitted_critic/{out.parent.name}/{out.name}", start=str(start),
                final_eval=summary.get("validation_after", {}))
    export_policy(policy, out / "policy", meta)


def merge(policy, critic_extractor, weight, bias, start: str, out: Path, method: str, channels: int = 3) -> Path:
    """``softmax(logits_pi(o) + weight . phi_c(o) + bias)`` (= ``pi exp(A / tau)``: A's offset at the
    policy's own action is the same for every action of a row, so it cancels) as one policy of the
    same family with twice the channels and width: each layer block-diagonal, the policy's extractor
    in the first half and the critic's in the second, the action layer reading both. So the improved
    policy ships as an ordinary policy file (``out/policy.json``) and nothing is distilled. A critic
    of ``channels`` > 3 (``--extra summary``) makes it a policy of the ``obs_summary`` windows whose
    first half reads only the paper's three channels (zero weights on the others)."""
    import torch as th
    from gymnasium import spaces

    from uav_marl import registry
    from uav_marl.policies import policy_kwargs
    from uav_marl.predictors import actor_observation_space, export_policy
    from uav_marl.registry import build_dataclass

    meta = json.loads(Path(start).read_text())
    spec = registry.get(meta["algo"])
    meta["params"].update(hidden=2 * meta["params"]["hidden"], channels=2 * meta["params"]["channels"])
    meta["obs_channels"] = channels
    params = build_dataclass(spec.params_class(), meta["params"], owner="merged params")
    space = actor_observation_space(meta["obs_size"], meta.get("obs_channels", 3))
    big = spec.policy_class()(space, spaces.Discrete(9), lambda _: 0.0,
                              **policy_kwargs(params, spec.centralised, spec.recurrent, inference=True))
    halves = (policy.pi_features_extractor, critic_extractor)
    state = big.state_dict()
    with th.no_grad():
        for name in [k for k in state if k.startswith("features_extractor.")]:
            key = name[len("features_extractor."):]
            parts_ = [h.state_dict()[key] for h in halves]
            if parts_[0].dim() == 1:  # biases: stacked
                state[name] = th.cat(parts_)
            elif key == "cnn.0.weight":  # the first convolution reads the same window (the policy's
                own = th.zeros((parts_[0].shape[0], *parts_[1].shape[1:]))  # half: its 3 channels only)
                own[:, :parts_[0].shape[1]] = parts_[0]
                state[name] = th.cat([own, parts_[1]], dim=0)
            else:  # block-diagonal: each half reads only its own half of the layer below
                (o0, i0), (o1, i1) = parts_[0].shape[:2], parts_[1].shape[:2]
                block = th.zeros((o0 + o1, i0 + i1, *parts_[0].shape[2:]))
                block[:o0, :i0], block[o0:, i0:] = parts_
                state[name] = block
        state["action_net.weight"] = th.cat([policy.action_net.weight, weight], dim=1)
        state["action_net.bias"] = policy.action_net.bias + bias
    big.load_state_dict(state, strict=False)
    for key in ("format", "parameters", "sha256"):
        meta.pop(key, None)
    meta.update(method=method, run=f"fitted_critic/{out.parent.name}/{out.name}", start=str(start), final_eval={})
    export_policy(big, out / "policy", meta)
    return out / "policy.json"


def collect(actor, teacher, config, seeds, batch: int = 50):
    """Windows, masks and the ``teacher``'s distribution at every step of ``seeds`` played by
    ``actor`` (``spread``), as tensors."""
    import torch as th

    out = ([], [], [])
    for i in range(0, len(seeds), batch):
        world = World(config, len(seeds[i:i + batch]))
        world.reset(seeds[i:i + batch])
        for _ in range(config.max_steps):
            obs = world.observations()
            actions, _, _ = policy_actions(actor, world, obs, "spread")
            flat, masks = obs.reshape(-1, *obs.shape[2:]), world.masks.reshape(-1, 9)
            q, _ = teacher.action_probabilities(flat, masks)
            for part, value in zip(out, (flat.astype(np.float32), masks.astype(np.float32), q.astype(np.float32))):
                part.append(value)
            world.step(actions, check=False)
    return tuple(th.as_tensor(np.concatenate(part)) for part in out)


def heldout_fit(predict2, X, M, Bi, held, masks, target, sigma, ws) -> dict:
    """On the held-out episodes' rows: R^2 of each fitted head (the available actions other than the
    policy's own), and for each weight ``w`` the labelled gains in observation and in exploration
    (x 10^3, raw units) of the action the fitted ``A_obs + w A_expl`` picks (the own action at 0
    included), against the oracle's pick on the labels themselves (the policy's own: 0)."""
    import torch as th

    idx = np.flatnonzero(held)
    with th.no_grad():
        f = np.concatenate([predict2(X[i], M[i], Bi[i]).numpy() for i in np.array_split(idx, max(1, len(idx) // 4096))])
    y = target[idx]  # (rows, 2, 9)
    own = np.zeros_like(masks[idx])
    own[np.arange(len(idx)), Bi.numpy()[idx]] = True
    m = masks[idx] & ~own
    out = {"heldout_rows": int(len(idx))}
    for h, name in enumerate(("obs", "expl")):
        err = np.where(m, (f[:, h] - y[:, h]) ** 2, 0.0).sum()
        out[f"r2_{name}"] = round(float(1 - err / np.where(m, (y[:, h] - y[:, h][m].mean()) ** 2, 0.0).sum()), 4)
    avail, rows = masks[idx], np.arange(len(idx))
    for w in ws:
        def pick(v):
            return np.where(avail, np.where(own, 0.0, v), -np.inf).argmax(1)
        mine = pick(sigma["obs"] * f[:, 0] + w * sigma["expl"] * f[:, 1])
        best = pick(sigma["obs"] * y[:, 0] + w * sigma["expl"] * y[:, 1])
        for who, a_ in (("fitted", mine), ("oracle", best)):
            out[f"w{w}_{who}_pick_gain_obs_e3"] = round(float(y[rows, 0, a_].mean() * sigma["obs"] * 1e3), 4)
            out[f"w{w}_{who}_pick_gain_expl_e3"] = round(float(y[rows, 1, a_].mean() * sigma["expl"] * 1e3), 4)
        out[f"w{w}_changed"] = round(float((mine != Bi.numpy()[idx]).mean()), 4)
    return out


def gated_picks(predict2, X, M, Bi, held, masks, target, sigma, w: float, folder: Path) -> dict:
    """On the held-out rows: the labelled gains (x 10^3) of the fitted ``A_obs + w A_expl``'s pick
    when the UAVs a gate marks as tracking keep the policy's own action. The gates read the UAV's
    sensing disc: the largest ``P``, the largest average of ``P`` (factor 0.8), the largest
    ``min(P_t, P_t-1)`` (two detections in a row), each above its 50th, 70th and 85th percentile;
    and, as the oracle, a true target in the disc. Whether any gate a UAV could compute keeps the
    observation the step gives up."""
    import torch as th

    idx = np.flatnonzero(held)
    with th.no_grad():
        f = np.concatenate([predict2(X[i], M[i], Bi[i]).numpy() for i in np.array_split(idx, max(1, len(idx) // 4096))])
    files = sorted((folder / "chunks").glob("extra_*[0-9].npz"))
    extra = np.concatenate([np.load(x)["extra"] for x in files])
    extra = extra.reshape(-1, *extra.shape[2:])[idx].astype(np.float32)
    window = X[idx, 0].numpy()
    disc = sensing_disc(window.shape[-1])

    def largest(v):
        return np.where(disc, v, 0.0).reshape(len(idx), -1).max(axis=1)

    features = {"P": largest(window), "average of P (0.8)": largest(extra[:, 9]),
                "min(P_t, P_t-1)": largest(np.minimum(window, extra[:, 4]))}
    y, base, rows = target[idx], Bi.numpy()[idx], np.arange(len(idx))
    avail, own = masks[idx], np.zeros_like(masks[idx])
    own[rows, base] = True
    pick = np.where(avail, np.where(own, 0.0, sigma["obs"] * f[:, 0] + w * sigma["expl"] * f[:, 1]), -np.inf).argmax(1)

    def gains(gate):
        a_ = np.where(gate, base, pick)
        return {"gated": round(float(gate.mean()), 3), "changed": round(float((a_ != base).mean()), 3),
                "obs_e3": round(float(y[rows, 0, a_].mean() * sigma["obs"] * 1e3), 4),
                "expl_e3": round(float(y[rows, 1, a_].mean() * sigma["expl"] * 1e3), 4)}

    out = {"none": gains(np.zeros(len(idx), dtype=bool))}
    for name, v in features.items():
        for q in (0.5, 0.7, 0.85):
            out[f"largest {name} in the disc >= its {int(q * 100)}th percentile"] = gains(v >= np.quantile(v, q))
    out["oracle: a true target in the disc"] = gains(largest(extra[:, 2]) > 0.5)
    for name, g in out.items():
        print(f"gate {name}: {json.dumps(g)}", flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="cmd", required=True)
    lab = sub.add_parser("label")
    lab.add_argument("policy")
    lab.add_argument("out")
    lab.add_argument("--episodes", type=int, default=480)
    lab.add_argument("--batch", type=int, default=8)
    lab.add_argument("--futures", type=int, default=2)
    lab.add_argument("--horizon", type=int, default=10)
    lab.add_argument("--every", type=int, default=4)
    lab.add_argument("--seed-base", type=int, default=5_000_000)
    lab.add_argument("--worker", type=int, default=0)
    lab.add_argument("--workers", type=int, default=1)
    fe = sub.add_parser("features")
    fe.add_argument("policy")
    fe.add_argument("out")
    ft = sub.add_parser("fit")
    ft.add_argument("policy")
    ft.add_argument("out")
    ft.add_argument("name")
    ft.add_argument("--w-expl", type=float, default=0.6, help="the exploration gain's weight in A")
    ft.add_argument("--tau", type=float, default=0.2, help="in units of A's labels' standard deviation")
    ft.add_argument("--play-ws", type=float, nargs="*", default=[],
                    help="the exploration weights of --play-taus (each w with each tau)")
    ft.add_argument("--play-taus", type=float, nargs="*", default=[],
                    help="also play pi exp(A / tau) itself (no distillation) on the validation seeds at these tau")
    ft.add_argument("--skip-distill", action="store_true", help="only fit the critic and play --play-taus")
    ft.add_argument("--merge", action="store_true",
                    help="ship pi exp(A / tau) itself as one network of twice the width instead of distilling it")
    ft.add_argument("--raw", action="store_true", help="improve on the privileged gains themselves (control)")
    ft.add_argument("--gates", action="store_true",
                    help="also report the held-out pick gains with tracking UAVs kept at their action (needs features)")
    ft.add_argument("--extra", choices=list(EXTRA), default="window",
                    help="what the critic reads: the policy's window; with the obs_summary channels (the merged "
                         "policy then observes them); with the true targets too, or with the UAV's past P maps "
                         "(diagnostics: fit only)")
    ft.add_argument("--critic-epochs", type=int, default=6)
    ft.add_argument("--critic-lr", type=float, default=3e-4)
    ft.add_argument("--epochs", type=int, default=4)
    ft.add_argument("--distill-episodes", type=int, default=0,
                    help="distil also on the states of this many whole episodes (labelled by the critic)")
    ft.add_argument("--distill-rounds", type=int, default=2,
                    help="the first round's episodes are played by the improved policy, the others by the student")
    ft.add_argument("--distill-seed-base", type=int, default=6_000_000)
    ft.add_argument("--lr", type=float, default=3e-4)
    ft.add_argument("--seed", type=int, default=0)
    ft.add_argument("--method", default="pilot-fpi", help="the method name the exported policy carries")
    ft.add_argument("--val-episodes", type=int, default=100)
    a = ap.parse_args()
    if a.cmd == "fit" and a.raw and (a.merge or a.distill_episodes):
        ap.error("--raw (the privileged gains themselves) labels only the labelled states: "
                 "not with --merge or --distill-episodes")
    if a.cmd == "fit" and a.extra != "window" and a.distill_episodes:
        ap.error("--extra: the student reads only the window, so distil with --extra window or --merge")
    if a.cmd == "fit" and a.extra in DIAGNOSTIC and (a.play_taus or not a.skip_distill):
        ap.error(f"--extra {a.extra}: no policy observes that yet (privileged: the true targets), so only with "
                 "--skip-distill (and no --play-taus)")
    limit_threads(1)
    {"label": label, "features": features, "fit": fit}[a.cmd](a)


if __name__ == "__main__":
    main()
