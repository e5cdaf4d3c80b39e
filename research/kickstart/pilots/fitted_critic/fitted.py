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

from uav_marl.common.threads import limit_threads
from uav_marl.learn import improve
from uav_marl.learn.improve import Improved, LabelledRows, fit_critic, improved_distribution
from uav_marl.policy.predictors import load_policy
from uav_marl.sim.config import get_scenario
from uav_marl.sim.grid import block_means
from uav_marl.sim.rollout import policy_actions
from uav_marl.sim.world import World

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "rollout_improvement"))
from rollout_pi import evaluate, fit_distribution  # noqa: E402  (the sibling pilot's)


def label(a) -> None:
    """``uav_marl.learn.improve.label`` of the policy on ``--episodes`` seeds from ``--seed-base``, one JSON
    line per chunk written."""
    config = get_scenario("train")
    seeds = [a.seed_base + k for k in range(a.episodes)]
    improve.label(load_policy(a.policy), config, Path(a.out) / "chunks", seeds, batch=a.batch, horizon=a.horizon,
                  every=a.every, futures=a.futures, worker=a.worker, workers=a.workers,
                  log=lambda row: print(json.dumps(row), flush=True))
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
    th.manual_seed(a.seed)  # before the policy loads (its layers' initialisation draws), as the pilot always did
    data = load_chunks(Path(a.out), a.extra)
    rows = LabelledRows.from_chunks(data, a.seed)
    obs, masks, probs, target, sigma = rows.obs, rows.masks, rows.probs, rows.target, rows.sigma
    combine = rows.combine
    episodes = np.unique(data["seed"])
    pred = load_policy(a.policy)
    policy = pred.policy
    started = time.perf_counter()
    critic_, history = fit_critic(policy, rows, a.critic_epochs, a.critic_lr, seed=None,
                                  report_ws=sorted({a.w_expl, *a.play_ws}),
                                  log=lambda epoch, h: print("critic epoch", epoch, json.dumps(h), flush=True))
    critic_s = time.perf_counter() - started
    predict2 = critic_.predict2
    X, M = th.as_tensor(obs), th.as_tensor(masks, dtype=th.float32)
    gates = gated_picks(critic_, a.w_expl, Path(a.out)) if a.gates else {}
    fitted2 = critic_.gains()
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
        meta = {**json.loads(Path(a.policy).read_text()), "run": f"fitted_critic/{out.parent.name}/{out.name}",
                "start": str(a.policy), "final_eval": {}}
        merged = load_policy(improve.merge(policy, critic_, a.w_expl, a.tau, meta, out / "policy", a.method))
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


def export(policy, start: str, out: Path, summary: dict, method: str) -> None:
    """The improved policy in the shipped format (``out/policy.{json,pt}``) under ``method`` (the
    plugin ``fpi.py`` registers it), the start's other metadata kept:
    ``UAV_MARL_PLUGINS=fpi uav-marl evaluate --method pilot-fpi --model out/policy.json``."""
    from uav_marl.policy.predictors import export_policy

    meta = json.loads(Path(start).read_text())
    for key in ("format", "parameters", "sha256"):
        meta.pop(key, None)
    meta.update(method=method, run=f"fitted_critic/{out.parent.name}/{out.name}", start=str(start),
                final_eval=summary.get("validation_after", {}))
    export_policy(policy, out / "policy", meta)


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


def gated_picks(critic, w: float, folder: Path) -> dict:
    """On the held-out rows: the labelled gains (x 10^3) of the fitted ``A_obs + w A_expl``'s pick
    when the UAVs a gate marks as tracking keep the policy's own action. The gates read the UAV's
    sensing disc: the largest ``P``, the largest average of ``P`` (factor 0.8), the largest
    ``min(P_t, P_t-1)`` (two detections in a row), each above its 50th, 70th and 85th percentile;
    and, as the oracle, a true target in the disc. Whether any gate a UAV could compute keeps the
    observation the step gives up."""
    r = critic.rows
    masks, target, sigma = r.masks, r.target, r.sigma
    idx = np.flatnonzero(r.held)
    f = critic.gains(idx)
    files = sorted((folder / "chunks").glob("extra_*[0-9].npz"))
    extra = np.concatenate([np.load(x)["extra"] for x in files])
    extra = extra.reshape(-1, *extra.shape[2:])[idx].astype(np.float32)
    window = r.obs[idx, 0]
    disc = sensing_disc(window.shape[-1])

    def largest(v):
        return np.where(disc, v, 0.0).reshape(len(idx), -1).max(axis=1)

    features = {"P": largest(window), "average of P (0.8)": largest(extra[:, 9]),
                "min(P_t, P_t-1)": largest(np.minimum(window, extra[:, 4]))}
    y, base, rows = target[idx], r.base[idx], np.arange(len(idx))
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
    lab.add_argument("--seed-base", type=int, default=improve.IMPROVE_SEED_BASE)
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
