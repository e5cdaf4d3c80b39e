"""The one team-level rollout: the harness, ``render``, the learning curves and the tests run it.

A *team predictor* (every heuristic) answers SB3's
``predict(knowledge, state=None, episode_start=None, deterministic=False) -> (actions, state)``
with the team's ``TeamKnowledge`` as the observation and one action per UAV back, and is reset
per episode with ``reset(config, seed)``. A *policy predictor* (a trained network,
``uav_marl.policies.PolicyPredictor``) answers ``action_probabilities(observations, masks, state,
episode_start) -> (probs, state)`` for any number of UAV rows at once; the rollout then picks the
actions by the **action mode**, so K episodes of one learned method run in lockstep with one
forward pass per step, and each episode's results equal its one-by-one run:

- ``argmax``: the most probable available action (SB3's ``deterministic=True``);
- ``sample``: a draw from the policy's distribution, from the episode's own generator
  (``controller_seed(method, seed)``), so a sampled episode is reproducible and independent of
  which episodes share its batch;
- ``spread``: argmax with a tie-break for co-located UAVs: the ``r``-th UAV (by index) in a cell
  takes its ``r``-th most probable available action. Two UAVs in one cell see the same window
  (their fused maps are equal from the next step on), so a shared argmax policy would move them
  together for the rest of the episode ("lockstep"); the rule is deterministic and works for any
  UAV count.

Heuristics decide by their own rule (mode ``native``). Episodes are identified by their seed:
``World`` is reset from ``episode_seed_sequence(seed)`` exactly as ``env.reset(seed=seed)`` does.
"""

from __future__ import annotations

import time
import zlib
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from uav_marl.config import ScenarioConfig
from uav_marl.env import UavSearchTrackEnv
from uav_marl.world import check_team_actions, pairwise_distance

ACTION_MODES = ("argmax", "sample", "spread")
#: The mode recorded for heuristics: they decide by their own rule.
NATIVE_MODE = "native"
#: Episodes of one learned method stepped together (one forward pass per step for all of them).
DEFAULT_BATCH = 16


def controller_seed(method: str, seed: int) -> np.random.SeedSequence:
    """The seed of a method's own randomness in the episode ``seed`` (a controller's generator,
    a learned policy's sampling): fixed by (method, seed), apart from the world's streams."""
    return np.random.SeedSequence([int(seed), zlib.crc32(method.encode())])


def check_action_mode(mode: str) -> str:
    if mode not in ACTION_MODES:
        raise ValueError(f"action mode must be one of {', '.join(ACTION_MODES)}, got {mode!r}")
    return mode


def is_policy(predictor) -> bool:
    """A policy predictor (probabilities for UAV rows) rather than a team predictor."""
    return callable(getattr(predictor, "action_probabilities", None))


# ---------------------------------------------------------------------------------- action modes
def select_actions(probs: np.ndarray, masks: np.ndarray, mode: str, rng: np.random.Generator | None = None,
                   cells: np.ndarray | None = None) -> np.ndarray:
    """Actions ``(n,)`` from probabilities ``(n, 9)`` and masks ``(n, 9)`` by ``mode``.

    Unavailable actions are never chosen (their probability is set to 0 first). ``sample`` draws
    one uniform per UAV from ``rng``; ``spread`` needs the UAVs' ``cells (n, 2)``.
    """
    p = np.where(masks.astype(bool), probs, 0.0)
    if mode == "argmax":
        return np.argmax(p, axis=1)
    if mode == "sample":
        if rng is None:
            raise ValueError("sample mode needs a generator")
        cum = np.cumsum(p, axis=1)
        u = rng.random(len(p)) * cum[:, -1]
        return np.minimum((u[:, None] >= cum).sum(axis=1), p.shape[1] - 1)
    if mode == "spread":
        if cells is None:
            raise ValueError("spread mode needs the UAVs' cells")
        rank = colocated_rank(cells)
        key = np.where(masks.astype(bool), probs, -1.0)  # unavailable actions last, even below p = 0
        order = np.argsort(-key, axis=1, kind="stable")  # most probable first, ties to lower index
        available = masks.astype(bool).sum(axis=1)
        pick = rank % np.maximum(available, 1)
        return order[np.arange(len(p)), pick]
    raise ValueError(f"action mode must be one of {', '.join(ACTION_MODES)}, got {mode!r}")


def colocated_rank(cells: np.ndarray) -> np.ndarray:
    """For each UAV, how many lower-index UAVs share its cell (0 for the first one in a cell)."""
    same = (cells[:, None, :] == cells[None, :, :]).all(axis=-1)
    return np.tril(same, k=-1).sum(axis=1)


# ---------------------------------------------------------------------------------- episodes
@dataclass
class EpisodeStats:
    """Per-episode accumulators beyond the paper's metrics (lockstep and stacking diagnostics)."""

    config: ScenarioConfig
    returns: np.ndarray
    colocated_steps: int = 0  # steps with at least two UAVs in one cell
    distinct_cells: float = 0.0  # sum over steps of the number of distinct UAV cells
    watchers: float = 0.0  # sum over (step, observed target) of UAVs within R_s of it
    observed: int = 0  # number of (step, observed target) pairs
    start: float = field(default_factory=time.perf_counter)

    def update(self, cells: np.ndarray, target_cells: np.ndarray, rewards: np.ndarray) -> None:
        self.returns += rewards
        n_distinct = len(np.unique(cells[:, 0] * self.config.height + cells[:, 1]))
        self.distinct_cells += n_distinct
        self.colocated_steps += n_distinct < len(cells)
        in_range = pairwise_distance(cells, target_cells) <= self.config.sensing_radius + 1e-9
        count = in_range.sum(axis=0)
        self.watchers += float(count.sum())
        self.observed += int((count > 0).sum())

    def result(self, m: dict, t: int) -> dict[str, Any]:
        steps = max(t, 1)
        return {
            "observation_rate": m["observation_rate"],
            "exploration_rate": m["exploration_rate"],
            "observation_rate_std": m["observation_rate_std"],
            "mean_uav_return": float(self.returns.mean()),
            "team_return": float(self.returns.sum()),
            "colocated_fraction": self.colocated_steps / steps,
            "distinct_cells": self.distinct_cells / steps,
            "uavs_per_observed_target": self.watchers / self.observed if self.observed else float("nan"),
            "steps": t,
            "wall_seconds": time.perf_counter() - self.start,
        }


def run_episodes(
    predictor,
    config: ScenarioConfig,
    seeds: Sequence[int],
    method: str,
    action_mode: str = NATIVE_MODE,
    batch: int = DEFAULT_BATCH,
    steps: int | None = None,
    on_step: Callable[[int, UavSearchTrackEnv], None] | None = None,
    render_mode: str | None = None,
    render_agent: str | None = None,
    options: dict | None = None,
    on_batch_step: Callable[[Any, np.ndarray, np.ndarray], None] | None = None,
) -> list[dict[str, Any]]:
    """Run the episodes of ``seeds`` with ``predictor``; one result dict per seed, in order.

    Up to ``batch`` episodes step together as one ``BatchedWorld``: a policy predictor answers all
    their UAVs in one forward pass; a team predictor decides copy by copy (a deep copy of it per
    episode, each reset with that episode's seed). ``steps`` stops early
    (default: the whole episode); ``options`` go to every episode's reset (fixed initial
    positions, Gymnasium's convention). With ``on_step(k, env)`` (called after reset and after
    every step of episode ``k``) or a ``render_mode``, episodes run through the PettingZoo env one
    by one instead; both paths give the same episodes (tested). ``on_batch_step(world, obs, actions)``
    is called on the batched path before every step, with the ``BatchedWorld``, its observations
    ``(B, n, C, L_o, L_o)`` and the actions ``(B, n)`` about to be taken (e.g. recording
    demonstrations, ``uav_marl.imitation``).
    """
    seeds = [int(s) for s in seeds]
    policy = is_policy(predictor)
    if policy:
        check_action_mode(action_mode)
    elif action_mode != NATIVE_MODE:
        raise ValueError(f"{method} decides by its own rule: action mode must be {NATIVE_MODE!r}, "
                         f"got {action_mode!r}")
    if batch < 1:
        raise ValueError(f"batch must be >= 1, got {batch}")
    horizon = config.max_steps if steps is None else max(0, min(int(steps), config.max_steps))
    results: list[dict[str, Any]] = []
    if on_step is not None or render_mode is not None:
        for k, seed in enumerate(seeds):
            env = UavSearchTrackEnv(config, render_mode=render_mode, render_agent=render_agent)
            results.append(_env_episode(predictor, env, seed, method, action_mode, horizon, k, on_step, options))
        return results
    for first in range(0, len(seeds), batch):
        chunk = seeds[first : first + batch]
        results += _batched_episodes(predictor, config, chunk, method, action_mode, horizon, options, on_batch_step)
    return results


def _team_predictors(predictor, n: int) -> list:
    """One team predictor per episode of a batch: copies of ``predictor`` (they keep per-episode
    state such as pheromone maps or waypoints; each is reset with its episode's seed)."""
    import copy

    return [predictor] + [copy.deepcopy(predictor) for _ in range(n - 1)]


def _batched_episodes(predictor, config: ScenarioConfig, seeds: list[int], method: str, mode: str, horizon: int,
                      options, on_batch_step=None) -> list[dict[str, Any]]:
    from uav_marl.batch import BatchedWorld

    world = BatchedWorld(config, len(seeds))
    world.reset(seeds, options)
    n = config.n_uavs
    stats = [EpisodeStats(config, np.zeros(n)) for _ in seeds]
    rngs = [np.random.default_rng(controller_seed(method, s)) for s in seeds]
    policy = is_policy(predictor)
    if policy:
        state = predictor.initial_state(n * len(seeds))
    else:
        team = _team_predictors(predictor, len(seeds))
        for p, seed in zip(team, seeds):
            p.reset(config, seed=controller_seed(method, seed))
        states = [None] * len(seeds)
    episode_start = np.ones(n * len(seeds), dtype=bool)
    for _ in range(horizon):
        obs = world.observations()
        if policy:
            masks = world.masks.reshape(-1, world.masks.shape[-1])
            probs, state = predictor.action_probabilities(obs.reshape(-1, *obs.shape[2:]), masks, state,
                                                          episode_start)
            probs = probs.reshape(len(seeds), n, -1)
            actions = np.stack([select_actions(probs[k], world.masks[k], mode, rngs[k], world.uav_positions[k])
                                for k in range(len(seeds))])
        else:
            actions = np.empty((len(seeds), n), dtype=np.int64)
            for k, p in enumerate(team):
                a, states[k] = p.predict(world.knowledge(k, obs[k]), state=states[k],
                                         episode_start=episode_start[k * n:(k + 1) * n], deterministic=True)
                actions[k] = check_team_actions(a, n, f"{method}'s predict() output")
        episode_start[:] = False
        if on_batch_step is not None:
            on_batch_step(world, obs, actions)
        world.step(actions)
        cells, targets = world.uav_positions, world.target_cells
        for k in range(len(seeds)):
            stats[k].update(cells[k], targets[k], world.rewards[k])
    out = [s.result(world.metrics(k), world.t) for k, s in enumerate(stats)]
    for row in out:  # the batch's time, shared among its episodes
        row["wall_seconds"] /= len(out)
    return out


def _env_episode(predictor, env: UavSearchTrackEnv, seed: int, method: str, mode: str, horizon: int, k: int,
                 on_step, options) -> dict[str, Any]:
    """One episode through the PettingZoo env (rendering, per-step hooks)."""
    n = env.config.n_uavs
    stats = EpisodeStats(env.config, np.zeros(n))
    env.reset(seed=seed, options=options)
    policy = is_policy(predictor)
    rng = np.random.default_rng(controller_seed(method, seed))
    state = predictor.initial_state(n) if policy else None
    if not policy:
        predictor.reset(env.config, seed=controller_seed(method, seed))
    if on_step is not None:
        on_step(k, env)
    episode_start = np.ones(n, dtype=bool)
    for _ in range(horizon):
        if policy:
            world = env.world
            probs, state = predictor.action_probabilities(world.observations(), world.masks, state, episode_start)
            actions = select_actions(probs, world.masks, mode, rng, world.uav_positions)
        else:
            actions, state = predictor.predict(env.knowledge(), state=state, episode_start=episode_start,
                                               deterministic=True)
            actions = check_team_actions(actions, n, f"{method}'s predict() output")
        episode_start[:] = False
        rewards = env.step_team(actions)
        stats.update(env.world.uav_positions, env.world.target_cells, rewards)
        if on_step is not None:
            on_step(k, env)
    return stats.result(env.metrics(), env.t)
