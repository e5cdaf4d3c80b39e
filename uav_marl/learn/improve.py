"""One step of policy iteration on a critic fitted on branched worlds (beyond the paper).

At a DAgger policy the part of PPO's advantage that depends on a UAV's own action is a small
fraction of its spread (``results/kickstart/README.md``, "Why PPO does not move from here"), so
this step fits that part directly, on simulated returns with the world's future noise taken out:

1. ``label``: the policy plays fresh seeds (``spread``), ``batch`` episodes in lockstep. At every
   ``every``-th step each episode is branched (``World.load_copies``) into one copy per (UAV,
   available action) and ``futures`` fresh random futures, the same for all branches of a state.
   The UAV takes that action and the others the policy's, then all follow the policy for
   ``horizon`` steps. Per branch the exact partial sums of the observation rate (7) and of the
   exploration rate (9) over those steps are recorded, minus the policy's own action's (paired by
   future). Chunks of ``batch`` episodes are written atomically and skipped when present, so an
   interrupted labelling resumes.
2. ``fit_critic``: regresses those privileged gains on the window, which estimates each action's
   expected gain given what the UAV sees. The model is a copy of the policy's window extractor
   and a linear head of 2 x 9 (the two gains, each standardised), with a masked squared error.
   A tenth of the episodes is held out for R^2 and the labelled gains of the critic's pick.
3. ``merge``: the improved policy ``pi(a | o) exp(A(o, a) / tau)``, with ``A = A_obs + w A_expl``
   in units of its labels' standard deviation, written *exactly* as one policy of the same family
   with twice the channels and width. Each layer is block-diagonal (the policy's extractor in one
   half, the critic's in the other) and the action layer reads both; ``A``'s offset at the policy's
   own action is the same for every action of a row, so it cancels in the softmax.

``uav-marl train`` runs the three after the rest of a run when ``improve_episodes`` > 0
(``improve_run``; the registered variant ``mappo-fpi-aco``). The pilot
``research/kickstart/pilots/fitted_critic/fitted.py`` adds the diagnostics (other critic inputs,
gates, distillation) on the same functions.
"""
from __future__ import annotations

import copy
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from uav_marl.common.seeds import IMPROVE_SEED_BASE, IMPROVE_SEED_STRIDE  # noqa: F401  (re-exported)
from uav_marl.sim.config import ScenarioConfig
from uav_marl.sim.rollout import policy_actions
from uav_marl.sim.world import World

#: Where a run's labelling seeds start: ``IMPROVE_SEED_BASE + IMPROVE_SEED_STRIDE x seed + k`` (the pilot's;
#: every seed range: ``uav_marl.common.seeds``).
RATE_KEYS = ("obs", "expl")


# ---------------------------------------------------------------------------------- labels
def rate_parts(world: World) -> tuple[np.ndarray, np.ndarray]:
    """The observation rate (7) and the exploration rate (9) accrued so far, per copy: each target's
    observed steps over ``V T``, each cell's last covered step over ``T L^2`` (exact partial sums)."""
    c = world.config
    T = c.max_steps
    return (world.target_observed_steps.sum(axis=1) / (c.n_targets * T),
            world.coverage.reshape(world.batch, -1).sum(axis=1) / (T * c.n_cells))


def _policy_step(pred, world: World) -> np.ndarray:
    """The policy's ``spread`` actions on ``world``'s observations (its own channels of them)."""
    obs = world.observations()
    return policy_actions(pred, world, obs[:, :, :pred.channels], "spread")[0]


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
    o0, e0 = rate_parts(w)
    w.step(np.tile(first, (futures, 1)), check=False)
    for _ in range(min(horizon, world.config.max_steps - world.t) - 1):
        w.step(_policy_step(pred, w), check=False)
    o1, e1 = rate_parts(w)
    out = []
    for d in (o1 - o0, e1 - e0):
        per = np.full((futures, B, n, 9), np.nan)
        per[:, bb, uu, aa] = d.reshape(futures, K)
        own = np.take_along_axis(per, np.broadcast_to(base[None, :, :, None], (futures, B, n, 1)), axis=3)
        out.append((per - own).mean(axis=0))
    return tuple(out)


def label_chunk(pred, config: ScenarioConfig, seeds: Sequence[int], horizon: int, every: int, futures: int) -> dict:
    """The labels of one chunk of episodes (``seeds``, played in lockstep): per labelled step the
    windows (the ``config``'s channels), masks, the policy's probabilities and action, both gains."""
    world = World(config, len(seeds))
    world.reset(list(seeds))
    rec = {k: [] for k in ("obs", "masks", "probs", "base", "gain_obs", "gain_expl", "seed", "t")}
    for t in range(config.max_steps):
        obs = world.observations()
        actions, probs, _ = policy_actions(pred, world, obs[:, :, :pred.channels], "spread")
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


def label(pred, config: ScenarioConfig, folder: Path, seeds: Sequence[int], batch: int = 8, horizon: int = 10,
          every: int = 4, futures: int = 2, worker: int = 0, workers: int = 1,
          log: Callable[[dict], None] | None = None) -> None:
    """Labels ``seeds`` in chunks of ``batch`` episodes into ``folder/chunk_<first seed>.npz``, each
    written atomically and skipped when present (a rerun resumes); ``worker`` of ``workers`` takes
    every ``workers``-th chunk. ``log`` gets one dict per chunk written."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    chunks = [list(seeds[i:i + batch]) for i in range(0, len(seeds), batch)]
    for i, chunk in enumerate(chunks):
        path = folder / f"chunk_{chunk[0]}.npz"
        if i % workers != worker or path.exists():
            continue
        started = time.perf_counter()
        data = label_chunk(pred, config, chunk, horizon, every, futures)
        tmp = path.with_suffix(".tmp.npz")
        np.savez_compressed(tmp, **data)
        os.replace(tmp, path)
        if log is not None:
            log({"chunk": chunk[0], "episodes": len(chunk), "seconds": round(time.perf_counter() - started, 1),
                 "observation_rate": round(float(data["episode_obs"].mean()), 4),
                 "exploration_rate": round(float(data["episode_expl"].mean()), 4)})


def load_chunks(folder: Path) -> dict:
    """All labelled chunks of ``folder`` (``chunk_*.npz``), concatenated in seed order."""
    files = sorted(Path(folder).glob("chunk_*[0-9].npz"), key=lambda f: int(f.stem.split("_")[1]))
    if not files:
        raise FileNotFoundError(f"no labelled chunks in {folder}: label first")
    parts = []
    for f in files:
        try:
            with np.load(f) as data:  # allow_pickle stays False: arrays only
                parts.append(dict(data))
        except Exception as exc:  # a damaged or truncated chunk (written atomically, so not by us)
            raise ValueError(f"labelled chunk {f} does not load ({type(exc).__name__}); delete it and rerun to "
                             "label it again") from None
    keys = set(parts[0])
    for f, part in zip(files, parts):
        if set(part) != keys:
            raise ValueError(f"labelled chunk {f} holds {sorted(part)}, not {sorted(keys)}; delete it and rerun")
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


# ---------------------------------------------------------------------------------- the critic
def widened(extractor, channels: int):
    """``extractor`` (a copy of the policy's window CNN) reading ``channels`` input channels: the
    first convolution's weights for the window's own channels kept, zeros for the new ones, so a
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


@dataclass
class LabelledRows:
    """The labels as UAV-state rows: windows ``(N, C, L, L)``, masks, the policy's probabilities and
    action, the gains standardised per rate (``target``: ``(N, 2, 9)``, 0 where unavailable), the
    raw gains, their standard deviations, and which rows are in the held-out tenth of episodes."""

    obs: np.ndarray
    masks: np.ndarray
    probs: np.ndarray
    base: np.ndarray
    target: np.ndarray
    raw: dict
    sigma: dict
    held: np.ndarray

    @classmethod
    def from_chunks(cls, data: dict, seed: int = 0) -> LabelledRows:
        n_rows, n = data["base"].shape
        masks = data["masks"].reshape(n_rows * n, 9)
        raw = {k: data[f"gain_{k}"].reshape(n_rows * n, 9) for k in RATE_KEYS}
        sigma = {k: float(np.nanstd(v[masks])) for k, v in raw.items()}
        seed_of_row = np.repeat(data["seed"], n)
        episodes = np.unique(seed_of_row)
        rng = np.random.default_rng(seed)
        held = np.isin(seed_of_row, rng.choice(episodes, max(1, len(episodes) // 10), replace=False))
        target = np.stack([np.nan_to_num(raw[k] / sigma[k], nan=0.0) for k in RATE_KEYS], axis=1)
        return cls(obs=data["obs"].reshape(n_rows * n, *data["obs"].shape[2:]).astype(np.float32), masks=masks,
                   probs=data["probs"].reshape(n_rows * n, 9), base=data["base"].reshape(-1).astype(np.int64),
                   target=target, raw=raw, sigma=sigma, held=held)

    def scale(self, w: float) -> float:
        """The standard deviation of the labels ``observation + w x exploration``: the unit of ``tau``."""
        return float(np.nanstd((self.raw["obs"] + w * self.raw["expl"])[self.masks]))

    def combine(self, two, w: float):
        """``(A_obs + w A_expl) / scale(w)`` from the two standardised gains (arrays or tensors,
        ``(rows, 2, ...)``)."""
        return (self.sigma["obs"] * two[:, 0] + w * self.sigma["expl"] * two[:, 1]) / self.scale(w)


class Critic:
    """The fitted gains of each action over the policy's own: a window extractor and a 2 x 9 head."""

    def __init__(self, extractor, rows: LabelledRows):
        import torch as th

        self.extractor, self.rows = extractor, rows
        self.head = th.nn.Linear(extractor.features_dim, 18)
        th.nn.init.zeros_(self.head.weight), th.nn.init.zeros_(self.head.bias)  # starts at "no action gains"

    def parameters(self):
        return [*self.extractor.parameters(), *self.head.parameters()]

    def predict2(self, x, m, b):
        """The fitted gains in observation and exploration (standardised) of each action over the
        policy's own action ``b`` (0 there): ``(rows, 2, 9)`` tensors."""
        f = self.head(self.extractor({"obs": x, "action_mask": m})).view(-1, 2, 9)
        return f - f.gather(2, b[:, None, None].expand(-1, 2, 1))

    def gains(self, index: np.ndarray | None = None) -> np.ndarray:
        """``predict2`` on the labelled rows ``index`` (default all), in blocks of 4096: ``(rows, 2, 9)``."""
        import torch as th

        r = self.rows
        index = np.arange(len(r.obs)) if index is None else index
        with th.no_grad():
            return np.concatenate([self.predict2(th.as_tensor(r.obs[i]), th.as_tensor(r.masks[i], dtype=th.float32),
                                                 th.as_tensor(r.base[i])).numpy()
                                   for i in np.array_split(index, max(1, len(index) // 4096))])

    def advantage(self, w: float) -> Callable:
        """``(x, m, b) -> A``: the combined gain in units of its labels' standard deviation."""
        return lambda x, m, b: self.rows.combine(self.predict2(x, m, b), w)

    def held_out(self, ws: Sequence[float]) -> dict:
        """On the held-out rows: R^2 of each head (the available actions other than the policy's
        own), and for each weight ``w`` the labelled gains (x 10^3, raw units) of the action the
        fitted ``A_obs + w A_expl`` picks (the own action at 0 included), against the oracle's pick on
        the labels themselves."""
        r = self.rows
        idx = np.flatnonzero(r.held)
        f = self.gains(idx)
        y, avail, rows_ = r.target[idx], r.masks[idx], np.arange(len(idx))
        own = np.zeros_like(avail)
        own[rows_, r.base[idx]] = True
        m = avail & ~own
        out = {"heldout_rows": int(len(idx))}
        for h, name in enumerate(RATE_KEYS):
            err = np.where(m, (f[:, h] - y[:, h]) ** 2, 0.0).sum()
            out[f"r2_{name}"] = round(float(1 - err / np.where(m, (y[:, h] - y[:, h][m].mean()) ** 2, 0.0).sum()), 4)
        for w in ws:
            def pick(v):
                return np.where(avail, np.where(own, 0.0, v), -np.inf).argmax(1)
            mine = pick(r.sigma["obs"] * f[:, 0] + w * r.sigma["expl"] * f[:, 1])
            best = pick(r.sigma["obs"] * y[:, 0] + w * r.sigma["expl"] * y[:, 1])
            for who, a_ in (("fitted", mine), ("oracle", best)):
                out[f"w{w}_{who}_pick_gain_obs_e3"] = round(float(y[rows_, 0, a_].mean() * r.sigma["obs"] * 1e3), 4)
                out[f"w{w}_{who}_pick_gain_expl_e3"] = round(float(y[rows_, 1, a_].mean() * r.sigma["expl"] * 1e3), 4)
            out[f"w{w}_changed"] = round(float((mine != r.base[idx]).mean()), 4)
        return out


def fit_critic(policy, rows: LabelledRows, epochs: int = 8, lr: float = 3e-4, seed: int | None = 0,
               report_ws: Sequence[float] = (0.6,), log: Callable[[int, dict], None] | None = None) -> tuple:
    """A ``Critic`` fitted on ``rows`` (a copy of ``policy``'s window extractor, widened to the rows'
    channels), ``epochs`` of Adam over minibatches of 512; returns it and the held-out statistics
    after each epoch (``Critic.held_out`` at ``report_ws``)."""
    import torch as th

    if seed is not None:  # None: the caller has seeded torch (the pilot seeds before loading its policy)
        th.manual_seed(seed)
    critic = Critic(widened(copy.deepcopy(policy.pi_features_extractor), rows.obs.shape[1]), rows)
    X, M = th.as_tensor(rows.obs), th.as_tensor(rows.masks, dtype=th.float32)
    Y, B = th.as_tensor(rows.target, dtype=th.float32), th.as_tensor(rows.base)
    train_idx = th.as_tensor(np.flatnonzero(~rows.held))
    optimizer = th.optim.Adam(critic.parameters(), lr=lr)
    history = []
    for epoch in range(epochs):
        for idx in train_idx[th.randperm(len(train_idx))].split(512):
            err = (critic.predict2(X[idx], M[idx], B[idx]) - Y[idx]) * M[idx][:, None, :]
            loss = (err ** 2).sum() / (2 * M[idx].sum())
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        history.append(critic.held_out(report_ws))
        if log is not None:
            log(epoch, history[-1])
    return critic, history


# ---------------------------------------------------------------------------------- the step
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
    """The improved policy ``pi exp(A / tau)`` as a policy predictor for ``uav_marl.sim.rollout`` (the
    policy and the fitted critic, both evaluated per step); ``merge`` writes it as one network."""

    def __init__(self, pred, predict: Callable, tau: float):
        self.pred, self.predict, self.tau = pred, predict, tau  # the policy reads its own channels of the critic's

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


def merged_state(policy, critic: Critic, w: float, tau: float, big) -> None:
    """Loads into ``big`` (a policy of the same family, twice the channels and width, reading the
    critic's channels) ``softmax(logits_pi(o) + weight . phi_c(o) + bias)``, which is ``pi exp(A /
    tau)``: ``A``'s offset at the policy's own action is the same for every action of a row, so it
    cancels. Each layer is block-diagonal, the policy's extractor in the first half and the critic's
    in the second, the action layer reading both; the policy's half of the first convolution reads
    only its own channels (zero weights on the others)."""
    import torch as th

    rows = critic.rows
    with th.no_grad():  # the head's two halves combined as the critic's predictions are
        weight = rows.combine(critic.head.weight.view(2, 9, -1).transpose(0, 1), w) / tau
        bias = rows.combine(critic.head.bias.view(2, 9).T, w) / tau
    halves = (policy.pi_features_extractor, critic.extractor)
    state = big.state_dict()
    with th.no_grad():
        for name in [k for k in state if k.startswith("features_extractor.")]:
            key = name[len("features_extractor."):]
            parts = [h.state_dict()[key] for h in halves]
            if parts[0].dim() == 1:  # biases: stacked
                state[name] = th.cat(parts)
            elif key == "cnn.0.weight":  # the first convolution: both halves read the same window
                own = th.zeros((parts[0].shape[0], *parts[1].shape[1:]))
                own[:, :parts[0].shape[1]] = parts[0]
                state[name] = th.cat([own, parts[1]], dim=0)
            else:  # block-diagonal: each half reads only its own half of the layer below
                (o0, i0), (o1, i1) = parts[0].shape[:2], parts[1].shape[:2]
                block = th.zeros((o0 + o1, i0 + i1, *parts[0].shape[2:]))
                block[:o0, :i0], block[o0:, i0:] = parts
                state[name] = block
        state["action_net.weight"] = th.cat([policy.action_net.weight, weight], dim=1)
        state["action_net.bias"] = policy.action_net.bias + bias
    big.load_state_dict(state, strict=False)


def merge(policy, critic: Critic, w: float, tau: float, meta: dict, path: Path, method: str | None = None) -> Path:
    """Writes the improved policy as a shipped policy file ``path.{json,pt}`` (``merged_state``):
    ``meta`` is the start policy's JSON metadata, its ``params`` widened (``hidden`` and
    ``channels`` doubled) and ``obs_channels`` the critic's; ``method`` renames it. Returns the JSON."""
    from gymnasium import spaces

    from uav_marl.methods import registry
    from uav_marl.methods.registry import build_dataclass
    from uav_marl.policy.networks import policy_kwargs
    from uav_marl.policy.predictors import actor_observation_space, export_policy

    meta = copy.deepcopy(meta)
    for key in ("format", "parameters", "sha256"):
        meta.pop(key, None)
    spec = registry.get(meta["algo"])
    meta["params"].update(hidden=2 * meta["params"]["hidden"], channels=2 * meta["params"]["channels"])
    meta["obs_channels"] = int(critic.rows.obs.shape[1])
    if method is not None:
        meta["method"] = method
    params = build_dataclass(spec.params_class(), meta["params"], owner="merged params")
    big = spec.policy_class()(actor_observation_space(meta["obs_size"], meta["obs_channels"]), spaces.Discrete(9),
                              lambda _: 0.0, **policy_kwargs(params, spec.centralised, spec.recurrent, inference=True))
    merged_state(policy, critic, w, tau, big)
    _, js = export_policy(big, Path(path), meta)
    return js


# ---------------------------------------------------------------------------------- in a run
def improve_run(start_json: Path, config: ScenarioConfig, params, seed: int, folder: Path,
                evaluate: Callable[[Any], dict], progress: bool = False) -> dict:
    """The step inside ``uav-marl train`` (``params.improve_*``): labels ``params.improve_episodes``
    episodes of the run's exported policy ``start_json`` into ``folder/chunks`` (resuming), fits
    the critic, merges the improved policy over ``start_json`` (the start is kept as
    ``folder/start.{json,pt}``) and returns ``evaluate(merged predictor)``; ``folder/summary.json``
    records the labelling, the critic's held-out statistics and the step's size. A ``folder`` whose
    start is another policy (the run was extended since) is renamed ``folder_<its hash>``."""
    import shutil

    from tqdm import tqdm

    from uav_marl.policy.predictors import load_policy

    start_json = Path(start_json)
    keep = folder / "start.json"
    own = json.loads(start_json.read_text())["sha256"]
    if keep.exists() and json.loads(keep.read_text())["sha256"] != own:
        # the run's policy changed since (a run extended by --resume): those labels are another
        # policy's, so they are set aside, not reused or deleted
        folder.rename(folder.with_name(f"{folder.name}_{json.loads(keep.read_text())['sha256'][:8]}"))
    folder.mkdir(parents=True, exist_ok=True)
    if not keep.exists():  # the run's own policy, before the step (a rerun starts from it again)
        shutil.copyfile(start_json.with_suffix(".pt"), folder / "start.pt")
        shutil.copyfile(start_json, keep)
    pred = load_policy(keep)
    seeds = [IMPROVE_SEED_BASE + IMPROVE_SEED_STRIDE * seed + k for k in range(params.improve_episodes)]
    started = time.perf_counter()
    todo = sum(not (folder / "chunks" / f"chunk_{first}.npz").exists() for first in seeds[::8])  # a rerun resumes
    bar = tqdm(total=todo, desc="label branched worlds", unit="chunk", disable=not progress)
    label(pred, config, folder / "chunks", seeds, horizon=params.improve_horizon, every=params.improve_every,
          futures=params.improve_futures, log=lambda _: bar.update())
    bar.close()
    label_s = time.perf_counter() - started
    rows = LabelledRows.from_chunks(load_chunks(folder / "chunks"))
    started = time.perf_counter()
    critic, history = fit_critic(pred.policy, rows, epochs=params.improve_epochs, seed=seed,
                                 report_ws=(params.improve_w,))
    critic_s = time.perf_counter() - started
    adv = critic.advantage(params.improve_w)
    fitted = rows.combine(critic.gains(), params.improve_w)
    q = improved_distribution(rows.probs, rows.masks, fitted, params.improve_tau)
    merged_js = merge(pred.policy, critic, params.improve_w, params.improve_tau, json.loads(keep.read_text()),
                      start_json.with_suffix(""))
    merged = load_policy(merged_js)
    check = Improved(pred, adv, params.improve_tau)
    x, m = rows.obs[:4096], rows.masks[:4096]
    diff = float(np.abs(merged.action_probabilities(x, m)[0] - check.action_probabilities(x, m)[0]).max())
    summary = {"label_seeds": [seeds[0], seeds[-1]], "label_seconds_this_call": round(label_s, 1),
               "rows": int(len(rows.obs)), "gain_sigma": rows.sigma, "critic_seconds": round(critic_s, 1),
               "critic_history": history,
               "step": {"w": params.improve_w, "tau": params.improve_tau,
                        "mean_kl_to_start": float((q * (np.log(np.maximum(q, 1e-12))
                                                        - np.log(np.maximum(rows.probs, 1e-12)))).sum(axis=1).mean()),
                        "share_argmax_changed": float((q.argmax(1) != rows.probs.argmax(1)).mean())},
               "merged": {"parameters": merged.info["parameters"], "max_abs_probability_difference": diff}}
    (folder / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return evaluate(merged)
