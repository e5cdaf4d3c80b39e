"""Learned policies that start where a heuristic stops: demonstrations, behaviour cloning, and the
safeguards that let reinforcement learning improve on the clone instead of forgetting it.

- ``collect_demonstrations``: any registered heuristic (the *teacher*) plays episodes through the
  one rollout (``uav_marl.sim.rollout.run_episodes`` on the batched world); per UAV and step the window
  the learner sees, its action mask and the teacher's action are recorded.
- ``clone``: behaviour cloning of the learner's own SB3 policy object (the masked policies,
  recurrent ones on whole UAV episodes), the shape of the ``imitation`` library's
  ``bc.BC(policy=model.policy, ...)``: cross-entropy of the teacher's action under the policy's
  own distribution (``policy.get_distribution(...).log_prob``, the actor half of
  ``evaluate_actions``: the critic is not run, so demonstrations need no global state), with an
  Adam optimizer of its own. ``imitation`` itself (1.0.1, the latest release) pins
  ``gymnasium~=0.29`` and ``stable-baselines3~=2.2.1`` and cannot install beside this stack.
- ``CriticWarmupCallback``: the first ``critic_warmup`` environment steps of reinforcement
  learning update the critic only (the actor's parameters are frozen), so PPO's first policy
  updates use a critic fitted on the cloned policy's own rollouts.
- ``DistillationCallback``: after each rollout and before PPO's update, ``distill_epochs`` passes of
  cross-entropy towards the teacher's action in the learner's own states (the env labels every
  step, ``vec_env.TrainingEnv(teacher=...)``), weighted by ``distill_coef`` decaying linearly to
  ``distill_floor`` (default 0) at ``distill_until`` environment steps: kickstarting (Schmitt et al.
  2018) with the distillation as an auxiliary phase (as in PPG) on the model's own optimizer, so
  SB3's ``train`` is used as it is. A floor above 0 keeps the learner tied to its teacher for the
  whole run (a regularised fine-tuning, as the KL-to-prior terms of the literature). It starts
  after the critic warm-up (``start``).
- DAgger (Ross et al. 2011, ``TrainParams.dagger_until``): the warm-up's freeze is held past the
  warm-up up to ``dagger_until``, while the distillation passes (which thaw the actor for
  themselves) go on: the actor learns the teacher's actions in its own states, PPO fits the critic
  (with IPPO's shared window extractor, the value head over an extractor the distillation moves).

``uav_marl.learn.train.train`` runs all of it when ``TrainParams.teacher`` is set.
"""

from __future__ import annotations

import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from uav_marl.common.memory import check_fits, copies_that_fit, gib
from uav_marl.common.seeds import DEMO_SEED_BASE, DEMO_SEED_STRIDE
from uav_marl.methods import registry
from uav_marl.policy.networks import CRITIC_PREFIXES
from uav_marl.sim.config import ScenarioConfig
from uav_marl.sim.grid import observation_channels
from uav_marl.sim.rollout import DEFAULT_BATCH, run_episodes

#: Demonstration episodes of run seed ``s`` use seeds ``DEMO_SEED_BASE + DEMO_SEED_STRIDE * s + k``
#: (every seed range: ``uav_marl.common.seeds``).


def demo_seeds(run_seed: int, episodes: int) -> list[int]:
    if episodes > DEMO_SEED_STRIDE:
        raise ValueError(f"bc_episodes must be <= {DEMO_SEED_STRIDE}, got {episodes}")
    if int(run_seed) < 0:
        raise ValueError(f"a run with demonstrations needs a non-negative seed, got {run_seed}")
    return [DEMO_SEED_BASE + DEMO_SEED_STRIDE * int(run_seed) + k for k in range(episodes)]


@dataclass
class Demonstrations:
    """A teacher's episodes: ``observations (E, T, n, C, L_o, L_o)`` float32, ``masks (E, T, n, 9)``
    int8, ``actions (E, T, n)`` int64, and the teacher's own per-episode results (``run_episodes``
    rows: rates and the return on the scenario's reward)."""

    teacher: str
    seeds: list[int]
    observations: np.ndarray
    masks: np.ndarray
    actions: np.ndarray
    episodes: list[dict[str, Any]] = field(default_factory=list)
    seconds: float = 0.0

    def __len__(self) -> int:
        return len(self.seeds)

    def summary(self) -> dict[str, float]:
        keys = ("mean_uav_return", "observation_rate", "exploration_rate")
        return {key: float(np.mean([e[key] for e in self.episodes])) for key in keys}


def demonstration_bytes(config: ScenarioConfig, episodes: int) -> float:
    """What ``episodes`` demonstrations hold: each UAV step's float32 window, int8 mask and int64
    action (in memory, or on disk when streamed)."""
    per_step = 4 * observation_channels(config) * config.obs_size ** 2 + 9 + 8
    return float(episodes) * config.max_steps * config.n_uavs * per_step


def check_demonstrations(config: ScenarioConfig, episodes: int, folder: Path | None = None,
                         point_episodes: int = 0) -> None:
    """Refuse demonstrations that cannot be held: in memory (``folder=None``, the memory budget) or
    on the disk of ``folder`` (its free space), naming ``bc_episodes`` (and ``bc_point_episodes``:
    that many more of each of Fig. 7's points, ``point_configs``; with ``folder`` the points are
    written twice for a while, as they are collected and in the mixed set)."""
    nbytes = demonstration_bytes(config, episodes)
    what = f"{episodes:,} demonstration episodes of {config.max_steps} steps x {config.n_uavs} UAVs"
    field_name = "bc_episodes"
    if point_episodes:
        nbytes = 2 * (nbytes + sum(demonstration_bytes(c, point_episodes) for _, c in point_configs(config)))
        what += f" and {point_episodes:,} of each of Fig. 7's points"
        field_name = "bc_episodes / bc_point_episodes"
    if folder is None:
        check_fits(nbytes, field_name, f"{what} kept in memory")
        return
    probe = Path(folder)
    while not probe.exists():
        probe = probe.parent
    free = shutil.disk_usage(probe).free
    if nbytes > 0.9 * free:
        raise ValueError(f"{field_name}: {what} need about {gib(nbytes)} on disk, more than the {gib(free)} free "
                         f"under {probe}")


def point_configs(config: ScenarioConfig) -> list[tuple[str, ScenarioConfig]]:
    """Fig. 7's twelve points (``bench.harness.PAPER_SCALES`` x ``PAPER_UAVS``), named ``"30x30/6"``,
    observed as ``config`` observes (its ``OBSERVATION_FIELDS``) over as many steps (its
    ``max_steps``: the paper's 200 for every scenario, shorter in a quick run); the rest is the
    point's scenario."""
    from uav_marl.bench.harness import PAPER_SCALES, PAPER_UAVS
    from uav_marl.sim.config import OBSERVATION_FIELDS, SCENARIOS

    same = {name: getattr(config, name) for name in (*OBSERVATION_FIELDS, "max_steps")}
    return [(f"{s}/{n}", SCENARIOS[s].replace(n_uavs=n, **same)) for s in PAPER_SCALES for n in PAPER_UAVS]


def uav_episodes(demos: Demonstrations) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``demos``' observations, masks and actions as UAV episodes: ``(E, T, n, ...)`` to
    ``(E n, T, 1, ...)``, episode-major (each UAV's whole episode in turn)."""
    e, t, n = demos.actions.shape
    return tuple(np.swapaxes(x, 1, 2).reshape(e * n, t, 1, *x.shape[3:])
                 for x in (demos.observations, demos.masks, demos.actions))


def mixed_demonstrations(teacher: str, settings: Sequence[tuple[str, ScenarioConfig]], counts: Sequence[int],
                         seeds: Sequence[int], shuffle_seed: int, progress: bool = False,
                         folder: Path | None = None) -> tuple[Demonstrations, dict[str, dict]]:
    """The ``teacher`` on ``counts[j]`` episodes of each ``settings[j]`` (``(name, config)``; the
    seeds in turn from ``seeds``), as one set of UAV episodes (``uav_episodes``) whose order is
    shuffled by ``shuffle_seed`` (the j-th UAV episode of the concatenation is put where that
    permutation names it, so ``clone``'s held-out tenth mixes the settings). The settings may differ
    in their UAV counts and grids, not in their windows or episode lengths. With ``folder`` the arrays
    are memory-mapped files there (one setting's episodes at a time are also written there while they
    are collected). Returns the set and, per setting, the teacher's rates, episodes and seeds."""
    c0 = settings[0][1]
    if len(settings) != len(counts) or min(counts, default=0) < 1:
        raise ValueError("mixed_demonstrations: one episode count >= 1 per setting")
    if sum(counts) > len(seeds):
        raise ValueError(f"mixed_demonstrations: {sum(counts)} episodes need as many seeds, got {len(seeds)}")
    shape = (observation_channels(c0), c0.obs_size, c0.max_steps)
    for name, c in settings:
        if (observation_channels(c), c.obs_size, c.max_steps) != shape:
            raise ValueError(f"mixed_demonstrations: setting {name} has other windows or episode length than "
                             f"{settings[0][0]} (channels, obs_size, max_steps {shape})")
    started = time.perf_counter()
    total = sum(k * c.n_uavs for (_, c), k in zip(settings, counts))
    place = np.argsort(np.random.default_rng(int(shuffle_seed)).permutation(total))
    arrays = _demonstration_arrays((total, c0.max_steps, 1), c0, folder)
    record, first, row = {}, 0, 0
    for (name, c), k in zip(settings, counts):
        part = None if folder is None else Path(folder) / "part"
        demos = collect_demonstrations(teacher, c, seeds[first : first + k], progress=progress, folder=part)
        record[name] = {**demos.summary(), "episodes": k, "seeds": [int(seeds[first]), int(seeds[first + k - 1])]}
        where = place[row : row + k * c.n_uavs]
        for key, x in zip(("observations", "masks", "actions"), uav_episodes(demos)):
            arrays[key][where] = x
        first, row = first + k, row + k * c.n_uavs
        del demos
        if part is not None:
            shutil.rmtree(part, ignore_errors=True)
    if folder is not None:
        for a in arrays.values():
            a.flush()
    mixed = Demonstrations(teacher, list(range(total)), arrays["observations"], arrays["masks"], arrays["actions"],
                           seconds=time.perf_counter() - started)
    return mixed, record


def _demonstration_arrays(lead: tuple[int, int, int], config: ScenarioConfig, folder: Path | None) -> dict:
    """Empty ``observations``, ``masks`` and ``actions`` of ``lead = (episodes, steps, UAVs)`` with
    ``config``'s windows: in memory, or (``folder``) ``.npy`` files there, memory-mapped."""
    shapes = {"observations": ((*lead, observation_channels(config), config.obs_size, config.obs_size), np.float32),
              "masks": ((*lead, 9), np.int8), "actions": (lead, np.int64)}
    if folder is None:
        return {k: np.empty(shape, dtype) for k, (shape, dtype) in shapes.items()}
    Path(folder).mkdir(parents=True, exist_ok=True)
    return {k: np.lib.format.open_memmap(Path(folder) / f"{k}.npy", mode="w+", dtype=dtype, shape=shape)
            for k, (shape, dtype) in shapes.items()}


def collect_demonstrations(teacher: str, config: ScenarioConfig, seeds: Sequence[int],
                           params: dict[str, Any] | None = None, batch: int = DEFAULT_BATCH,
                           progress: bool = False, folder: Path | None = None) -> Demonstrations:
    """The heuristic ``teacher`` (its ``params``) on the episodes ``seeds`` of ``config``, recorded.

    The arrays are allocated once, whole, and filled a batch of episodes at a time; with ``folder``
    they are files there (``.npy``, memory-mapped: what is in memory is one batch), so a
    demonstration set is bounded by the disk, not the memory."""
    from tqdm import tqdm

    spec = registry.get(teacher)
    if spec.learned:
        raise ValueError(f"teacher must be a heuristic, got the learned method {teacher!r}")
    if not seeds:
        raise ValueError("collect_demonstrations needs at least one seed")
    check_demonstrations(config, len(seeds), folder)
    batch = min(batch, copies_that_fit(config.n_uavs, config.width, config.height, config.belief_filter != "none"))
    predictor = spec.make_predictor(params)
    started = time.perf_counter()
    seeds = [int(s) for s in seeds]
    c = config
    arrays = _demonstration_arrays((len(seeds), c.max_steps, c.n_uavs), c, folder)
    rows = []
    for first in tqdm(range(0, len(seeds), batch), desc=f"demonstrations ({teacher})", unit="batch",
                      disable=not progress):
        chunk = seeds[first : first + batch]
        b = slice(first, first + len(chunk))
        t = [0]

        def record(world, obs, actions, t=t, b=b):  # step t of every episode of the batch
            arrays["observations"][b, t[0]] = obs
            arrays["masks"][b, t[0]] = world.masks
            arrays["actions"][b, t[0]] = actions
            t[0] += 1

        rows += run_episodes(predictor, config, chunk, method=teacher, batch=len(chunk), on_batch_step=record)
        if t[0] != c.max_steps:
            raise RuntimeError(f"demonstrations: {t[0]} steps recorded, not max_steps = {c.max_steps}")
    if folder is not None:
        for a in arrays.values():
            a.flush()
    return Demonstrations(teacher, seeds, arrays["observations"], arrays["masks"], arrays["actions"], rows,
                          time.perf_counter() - started)


# ---------------------------------------------------------------------------------- cloning
def is_recurrent(policy) -> bool:
    return hasattr(policy, "lstm_actor")


def _log_probs(policy, obs: th.Tensor, masks: th.Tensor, actions: th.Tensor, sequences: int | None = None):
    """Log-probabilities of ``actions`` under ``policy`` (and its probabilities); recurrent
    policies get ``sequences`` whole sequences laid out sequence-major (sb3-contrib's layout)."""
    batch = {"obs": obs, "action_mask": masks}
    if sequences is None:
        dist = policy.get_distribution(batch)
    else:
        lstm = policy.lstm_actor
        shape = (lstm.num_layers, sequences, lstm.hidden_size)
        zeros = (th.zeros(shape, device=obs.device), th.zeros(shape, device=obs.device))
        # Each sequence is one whole UAV episode from the zero state: no resets inside a sequence
        # (all-zero episode starts also take sb3-contrib's one-call LSTM path).
        starts = th.zeros(len(obs), device=obs.device)
        dist, _ = policy.get_distribution(batch, zeros, starts)
    return dist.log_prob(actions), dist.distribution.probs


def clone(policy, demos: Demonstrations, epochs: int = 8, batch_size: int = 512, learning_rate: float = 1e-3,
          seed: int = 0, validation: float = 0.1, progress: bool = False) -> dict[str, Any]:
    """Fit ``policy`` (an SB3 masked policy) to ``demos`` by cross-entropy; returns the statistics.

    The last ``validation`` share of the episodes (at least one, when there are two or more) is held
    out: its loss and accuracy (the policy's most probable available action = the teacher's) are
    reported after every epoch. Recurrent policies train on whole UAV episodes from a zero state.
    """
    from tqdm import tqdm

    if epochs < 1 or batch_size < 1 or not learning_rate > 0:
        raise ValueError("clone: epochs and batch_size must be >= 1 and learning_rate > 0")
    started = time.perf_counter()
    device = policy.device
    recurrent = is_recurrent(policy)
    n_episodes = len(demos)
    held = min(max(1, int(round(n_episodes * validation))), n_episodes - 1) if n_episodes > 1 and validation > 0 else 0
    split = n_episodes - held
    o, m, a = demos.observations, demos.masks, demos.actions  # (E, T, n, ...): in memory or memory-mapped
    T, n = a.shape[1], a.shape[2]
    # Items: one transition (e, t, i) each, or (recurrent) one UAV episode (e, i), sequence-major;
    # a minibatch is gathered from the arrays as it is needed, so none is copied whole.
    per_item = T if recurrent else 1

    def gather(first_episode: int, chosen: np.ndarray):
        if recurrent:
            e, i = np.divmod(chosen, n)
            index = (first_episode + e[:, None], np.arange(T)[None, :], i[:, None])
        else:
            e, t, i = np.unravel_index(chosen, (len(o), T, n))
            index = (first_episode + e, t, i)
        x, mk, ac = o[index], m[index], a[index]
        return (th.as_tensor(x.reshape(-1, *x.shape[-3:]), dtype=th.float32, device=device),
                th.as_tensor(mk.reshape(-1, mk.shape[-1]), dtype=th.float32, device=device),
                th.as_tensor(ac.reshape(-1), dtype=th.long, device=device))

    steps = T if recurrent else 1  # transitions per item (a whole UAV episode when recurrent)
    per_batch = max(1, batch_size // steps)
    items = split * n * (1 if recurrent else T)
    val_items = held * n * (1 if recurrent else T)
    optimizer = th.optim.Adam(policy.parameters(), lr=learning_rate)
    generator = th.Generator().manual_seed(int(seed))
    history = []
    policy.set_training_mode(True)
    bar = tqdm(range(epochs), desc="behaviour cloning", unit="epoch", disable=not progress)
    for epoch in bar:
        order = th.randperm(items, generator=generator).numpy()
        total, count = 0.0, 0
        for first in range(0, items, per_batch):
            X, M, A = gather(0, order[first : first + per_batch])
            if recurrent:
                logp, _ = _log_probs(policy, X, M, A, sequences=len(X) // per_item)
            else:
                logp, _ = _log_probs(policy, X, M, A)
            loss = -logp.mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            total += float(loss.detach()) * len(logp)
            count += len(logp)
        row = {"epoch": epoch + 1, "train_loss": total / max(count, 1)}
        if held:
            row.update(_validate(policy, lambda chosen: gather(split, chosen), val_items, recurrent, T))
        history.append(row)
        bar.set_postfix({k: round(v, 3) for k, v in row.items() if k != "epoch"}, refresh=False)
    policy.set_training_mode(False)
    return {"teacher": demos.teacher, "episodes": n_episodes, "validation_episodes": held,
            "transitions": int(np.prod(demos.actions.shape)), "epochs": epochs, "batch_size": batch_size,
            "learning_rate": learning_rate, "history": history, "seconds": time.perf_counter() - started,
            **{k: v for k, v in history[-1].items() if k != "epoch"}}


def _validate(policy, gather, items: int, recurrent: bool, steps: int) -> dict[str, float]:
    """Loss and accuracy on the held-out items, gathered a chunk at a time (8,192 transitions; all
    the sequences at once for a recurrent policy where they fit in 8,192 x 64, as they always did)."""
    chunk = max(1, (8192 * 64) // steps) if recurrent else 8192
    with th.no_grad():
        parts = []
        for first in range(0, items, chunk):
            obs, masks, actions = gather(np.arange(first, min(first + chunk, items)))
            logp, probs = _log_probs(policy, obs, masks, actions, sequences=len(obs) // steps if recurrent else None)
            parts.append((logp, (probs.argmax(dim=1) == actions).float()))
        logp, right = th.cat([p[0] for p in parts]), th.cat([p[1] for p in parts])
    return {"val_loss": float(-logp.mean()), "val_accuracy": float(right.mean())}


# ---------------------------------------------------------------------------------- RL safeguards
def actor_parameters(policy):
    """The parameters that shape the action distribution (everything but the critic's)."""
    return [p for name, p in policy.named_parameters() if not name.startswith(CRITIC_PREFIXES)]


@dataclass(frozen=True)
class Phases:
    """A run's imitation phases by environment step, the one schedule its safeguards read:
    PPO's update keeps off the actor for every rollout ending at or before ``ppo_from`` (the critic
    warm-up, then DAgger); the distillation acts on the rollouts ending after ``distill_from``
    with ``distill_weight(coef, until, t, floor)``."""

    ppo_from: int = 0
    distill_from: int = 0
    coef: float = 0.0
    until: int = 1
    floor: float = 0.0

    @classmethod
    def of(cls, params) -> Phases:
        """From ``TrainParams``: the warm-up and DAgger (``max(critic_warmup, dagger_until)``), the
        distillation from the warm-up's end (``distill_*``, none without a teacher)."""
        coef = params.distill_coef if params.distills else 0.0
        return cls(max(params.critic_warmup, params.dagger_until), params.critic_warmup, coef, params.distill_until,
                   params.distill_floor)

    def ppo_moves_actor(self, env_steps: int) -> bool:
        return env_steps > self.ppo_from

    def weight(self, env_steps: int) -> float:
        return distill_weight(self.coef, self.until, env_steps, self.floor) if env_steps > self.distill_from else 0.0


class CriticWarmupCallback(BaseCallback):
    """The actor's parameters are frozen in every update whose rollout ends at or before
    ``env_steps`` environment steps: PPO's value loss fits the critic, the policy does not move.
    (With IPPO's shared window extractor only the value head is fitted then.) The freeze is PPO's
    only: a ``DistillationCallback`` past its own ``start`` still moves the actor (DAgger)."""

    def __init__(self, env_steps: int, n_uavs: int):
        super().__init__()
        self.warmup, self.n_uavs = int(env_steps), int(n_uavs)
        self.frozen = False

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        frozen = self.num_timesteps // self.n_uavs <= self.warmup
        if frozen != self.frozen:
            set_actor_trainable(self.model.policy, not frozen)
            self.frozen = frozen
        self.logger.record("imitation/actor_frozen", float(frozen))

    def _on_training_end(self) -> None:
        set_actor_trainable(self.model.policy, True)


def set_actor_trainable(policy, trainable: bool) -> None:
    """Freeze or thaw the actor; a frozen actor also drops its gradients, so no optimizer step
    (Adam's momentum included) can move it whatever the caller's ``zero_grad`` does."""
    for p in actor_parameters(policy):
        p.requires_grad_(trainable)
        if not trainable:
            p.grad = None


def distill_weight(coef: float, until: int, env_steps: int, floor: float = 0.0) -> float:
    """The distillation weight at ``env_steps``: ``coef`` decaying linearly to ``floor`` at
    ``until``, then ``floor`` (``floor <= coef``)."""
    return float(floor) + (float(coef) - float(floor)) * max(0.0, 1.0 - env_steps / float(until))


class DistillationCallback(BaseCallback):
    """After each rollout (before PPO's update on it): ``epochs`` passes over the rollout buffer
    minimising ``w(t) * CE(teacher action | learner's state)`` with the model's own optimizer and
    gradient clip, ``w(t) = distill_weight(coef, until, t, floor)``; logs the weight, the cross-entropy and
    the learner's agreement with the teacher (``imitation/*`` in SB3's logger). Nothing is distilled
    from rollouts ending at or before ``start`` environment steps (the critic warm-up holds the clone);
    after it the passes move the actor even while PPO's update is kept off it (DAgger: rollouts ending
    at or before ``ppo_from``, where the actor is frozen again after the passes). ``Phases`` is the
    schedule."""

    def __init__(self, coef: float, until: int, epochs: int, n_uavs: int, batch_size: int, floor: float = 0.0,
                 start: int = 0, ppo_from: int = 0):
        super().__init__()
        self.phases = Phases(int(ppo_from), int(start), float(coef), int(until), float(floor))
        self.epochs, self.n_uavs, self.batch_size = int(epochs), int(n_uavs), int(batch_size)

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        policy, buffer = self.model.policy, self.model.rollout_buffer
        env_steps = self.num_timesteps // self.n_uavs
        weight = self.phases.weight(env_steps)
        self.logger.record("imitation/distill_weight", weight)
        if weight <= 0:
            return
        # The actor moves here whatever PPO does; where PPO's update keeps off it, it is frozen again
        # after (the schedule says so, whichever safeguard runs first).
        frozen = not self.phases.ppo_moves_actor(env_steps)
        set_actor_trainable(policy, True)
        try:
            self._distill(policy, buffer, weight)
        finally:
            if frozen:
                set_actor_trainable(policy, False)

    def _distill(self, policy, buffer, weight: float) -> None:
        recurrent = is_recurrent(policy)
        policy.set_training_mode(True)
        losses, agreement = [], []
        for _ in range(self.epochs):
            for data in buffer.get(self.batch_size):
                obs = {"obs": data.observations["obs"], "action_mask": data.observations["action_mask"]}
                teacher = data.observations["teacher_action"].long().flatten()
                if recurrent:
                    dist, _ = policy.get_distribution(obs, data.lstm_states.pi, data.episode_starts)
                    valid = data.mask > 1e-8  # sb3-contrib pads sequences
                else:
                    dist = policy.get_distribution(obs)
                    valid = th.ones_like(teacher, dtype=th.bool)
                ce = -dist.log_prob(teacher)[valid].mean()
                policy.optimizer.zero_grad()
                (weight * ce).backward()
                th.nn.utils.clip_grad_norm_(policy.parameters(), self.model.max_grad_norm)
                policy.optimizer.step()
                losses.append(float(ce.detach()))
                agreement.append(float((dist.distribution.probs.argmax(dim=1) == teacher)[valid].float().mean()))
        self.logger.record("imitation/distill_cross_entropy", float(np.mean(losses)))
        self.logger.record("imitation/teacher_agreement", float(np.mean(agreement)))
