"""The one team-level rollout: the harness, ``render``, the learning curves and the tests run it.

A *team predictor* (every heuristic) answers SB3's
``predict(knowledge, state=None, episode_start=None, deterministic=False) -> (actions, state)``
with the team's ``TeamKnowledge`` as the observation and one action per UAV back, and is reset
per episode with ``reset(config, seed)``. A *policy predictor* (a trained network,
``uav_marl.policy.predictors.PolicyPredictor``) answers ``action_probabilities(observations, masks, state,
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

Heuristics decide by their own rule (mode ``native``). A team predictor whose class says
``privileged = True`` (a reference, ``baselines.references``; the registry allows it only for kind
``reference``) is handed the episode's ``WorldCopy``, the truth, instead of ``TeamKnowledge``; its
``after_step(copy)`` is called after every step and its ``result(row)`` gives the episode's row.
Episodes are identified by their seed: copy ``b`` of the ``World`` is reset from
``episode_seed_sequence(seed)`` exactly as ``env.reset(seed=seed)`` does, so an episode is the same
alone, in any batch and through the env.
Rendering and per-step hooks are options of the one loop (``run_episodes``).
"""

from __future__ import annotations

import time
import zlib
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from uav_marl.common.memory import copies_that_fit
from uav_marl.sim.config import ScenarioConfig
from uav_marl.sim.grid import N_ACTIONS, check_team_actions, claims_channel, pairwise_distance
from uav_marl.sim.world import World, WorldCopy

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
                   cells: np.ndarray | None = None, rank: np.ndarray | None = None) -> np.ndarray:
    """Actions ``(n,)`` from probabilities ``(n, 9)`` and masks ``(n, 9)`` by ``mode``.

    Unavailable actions are never chosen (their probability is set to 0 first). ``sample`` draws
    one uniform per UAV from ``rng``; ``spread`` needs the UAVs' ``cells (n, 2)``, or their
    ``colocated_rank`` in the team when the rows are part of it.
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
        if cells is None and rank is None:
            raise ValueError("spread mode needs the UAVs' cells")
        rank = colocated_rank(cells) if rank is None else rank
        key = np.where(masks.astype(bool), probs, -1.0)  # unavailable actions last, even below p = 0
        order = np.argsort(-key, axis=1, kind="stable")  # most probable first, ties to lower index
        available = masks.astype(bool).sum(axis=1)
        pick = rank % np.maximum(available, 1)
        return order[np.arange(len(p)), pick]
    raise ValueError(f"action mode must be one of {', '.join(ACTION_MODES)}, got {mode!r}")


def policy_actions(predictor, world: World, obs: np.ndarray, mode: str,
                   rngs: Sequence[np.random.Generator] | None = None, state=None,
                   episode_start: np.ndarray | None = None):
    """A policy predictor's actions ``(B, n)`` for every copy of ``world`` (``obs``, its
    ``observations()``), picked by ``mode`` (``rngs``: one generator per copy, for ``sample``); also
    the probabilities ``(B, n, 9)`` and the next recurrent state.

    With ``obs_claims`` the UAVs decide in index order, one forward pass per index over every copy:
    UAV ``i``'s claims channel is filled (in ``obs``, in place) from the actions just taken by the
    UAVs before it, as ``planner-filter``'s UAVs yield to their earlier neighbours' claims."""
    if world.config.obs_claims:
        return _decode_in_order(predictor, world, obs, mode, rngs, state)
    b, n = world.masks.shape[:2]
    probs, state = predictor.action_probabilities(obs.reshape(-1, *obs.shape[2:]),
                                                  world.masks.reshape(-1, world.masks.shape[-1]), state, episode_start)
    probs = probs.reshape(b, n, -1)
    actions = np.stack([select_actions(probs[k], world.masks[k], mode, None if rngs is None else rngs[k],
                                       world.uav_positions[k]) for k in range(b)])
    return actions, probs, state


def _decode_in_order(predictor, world: World, obs: np.ndarray, mode: str,
                     rngs: Sequence[np.random.Generator] | None, state):
    """``policy_actions`` for ``obs_claims``: UAV by UAV in index order (feed-forward policies)."""
    if state is not None or getattr(predictor, "recurrent", False):
        raise ValueError(f"obs_claims: {getattr(predictor, 'method', 'the policy')} is recurrent; the claims "
                         "are decoded in index order for feed-forward policies only")
    b, n = world.masks.shape[:2]
    channel = claims_channel(world.config)
    rank = np.stack([colocated_rank(world.uav_positions[k]) for k in range(b)])
    actions = np.zeros((b, n), dtype=np.int64)  # "stay" until decided: row i reads only rows j < i
    probs = np.zeros((b, n, N_ACTIONS))
    for i in range(n):
        if i:
            obs[:, i, channel] = world.claims_windows(actions)[:, i]
        probs[:, i], _ = predictor.action_probabilities(obs[:, i], world.masks[:, i], None, None)
        if mode == "sample":  # one draw per copy, from the copy's own generator
            for k in range(b):
                actions[k, i] = select_actions(probs[k, i : i + 1], world.masks[k, i : i + 1], mode,
                                               None if rngs is None else rngs[k])[0]
        else:  # row by row: UAV i of every copy at once
            actions[:, i] = select_actions(probs[:, i], world.masks[:, i], mode, rank=rank[:, i])
    return actions, probs, None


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
    on_step: Callable[[int, WorldCopy], None] | None = None,
    options: dict | None = None,
    on_batch_step: Callable[[World, np.ndarray, np.ndarray], None] | None = None,
    on_frame: Callable[[int, np.ndarray], None] | None = None,
    render_agent: str | None = None,
    render_caption: str | None = None,
) -> list[dict[str, Any]]:
    """Run the episodes of ``seeds`` with ``predictor``; one result dict per seed, in order.

    Up to ``batch`` episodes step together as the copies of one ``World``: a policy predictor
    answers all their UAVs in one forward pass; a team predictor decides copy by copy (a deep copy
    of it per episode, each reset with that episode's seed). ``steps`` stops early (default: the
    whole episode); ``options`` go to every episode's reset (fixed initial positions, Gymnasium's
    convention). Hooks, all on this one loop:

    - ``on_step(k, copy)``: after the reset and after every step of episode ``k`` (its index in
      ``seeds``), with its ``WorldCopy`` (positions, maps, ``metrics()``, ``knowledge()``, ...);
    - ``on_batch_step(world, obs, actions)``: before every step, with the ``World``, its
      observations ``(B, n, C, L_o, L_o)`` and the actions ``(B, n)`` about to be taken (e.g.
      recording demonstrations, ``uav_marl.learn.imitation``);
    - ``on_frame(k, frame)``: the rendered RGB frame of episode ``k`` after its reset and every
      step (``uav_marl.sim.render.Renderer`` on its copy; ``render_agent`` ``"uav_i"`` draws that UAV's
      own maps, ``render_caption`` a line above the frame).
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
    # as many copies of one world as a quarter of the memory budget holds (uav_marl.common.memory)
    batch = min(batch, copies_that_fit(config.n_uavs, config.width, config.height, config.belief_filter != "none"))
    if render_agent is not None and render_agent not in {f"uav_{i}" for i in range(config.n_uavs)}:
        raise ValueError(f"render_agent must be one of uav_0..uav_{config.n_uavs - 1} or None, got {render_agent!r}")
    horizon = config.max_steps if steps is None else max(0, min(int(steps), config.max_steps))
    hooks = _Hooks(on_step, on_batch_step, on_frame, render_agent, render_caption)
    results: list[dict[str, Any]] = []
    for first in range(0, len(seeds), batch):
        chunk = seeds[first : first + batch]
        results += _batched_episodes(predictor, config, chunk, method, action_mode, horizon, options, hooks, first)
    return results


@dataclass
class _Hooks:
    """The per-step hooks of one ``run_episodes`` call (``None``: not asked for)."""

    on_step: Callable | None
    on_batch_step: Callable | None
    on_frame: Callable | None
    render_agent: str | None
    render_caption: str | None
    renderers: dict = field(default_factory=dict)  # copy -> its Renderer (one figure each), while a batch runs

    def after_step(self, world: World, first: int) -> None:
        """``on_step`` and ``on_frame`` for every copy of ``world`` (episodes ``first + b``)."""
        if self.on_step is None and self.on_frame is None:
            return
        for b in range(world.batch):
            if self.on_step is not None:
                self.on_step(first + b, world.copy(b))
            if self.on_frame is not None:
                if b not in self.renderers:
                    from uav_marl.sim.render import Renderer

                    self.renderers[b] = Renderer(world.copy(b), self.render_agent)
                self.on_frame(first + b, self.renderers[b].draw(self.render_caption))

    def close(self) -> None:
        self.renderers = {}


def _team_predictors(predictor, n: int) -> list:
    """One team predictor per episode of a batch: copies of ``predictor`` (they keep per-episode
    state such as pheromone maps or waypoints; each is reset with its episode's seed)."""
    import copy

    return [predictor] + [copy.deepcopy(predictor) for _ in range(n - 1)]


def _batched_episodes(predictor, config: ScenarioConfig, seeds: list[int], method: str, mode: str, horizon: int,
                      options, hooks: _Hooks, first: int) -> list[dict[str, Any]]:
    """The one episode loop: the episodes of ``seeds`` as the copies of one ``World``."""
    world = World(config, len(seeds))
    world.reset(seeds, options)
    n = config.n_uavs
    stats = [EpisodeStats(config, np.zeros(n)) for _ in seeds]
    rngs = [np.random.default_rng(controller_seed(method, s)) for s in seeds]
    policy = is_policy(predictor)
    privileged = not policy and bool(getattr(predictor, "privileged", False))
    if policy:
        state = predictor.initial_state(n * len(seeds))
    else:
        team = _team_predictors(predictor, len(seeds))
        for p, seed in zip(team, seeds):
            p.reset(config, seed=controller_seed(method, seed))
        states = [None] * len(seeds)
    episode_start = np.ones(n * len(seeds), dtype=bool)
    hooks.after_step(world, first)
    for _ in range(horizon):
        obs = world.observations()
        if policy:
            actions, _, state = policy_actions(predictor, world, obs, mode, rngs, state, episode_start)
        else:
            actions = np.empty((len(seeds), n), dtype=np.int64)
            for k, p in enumerate(team):
                seen = world.copy(k) if privileged else world.knowledge(k, obs[k])
                a, states[k] = p.predict(seen, state=states[k], episode_start=episode_start[k * n:(k + 1) * n],
                                         deterministic=True)
                actions[k] = check_team_actions(a, n, f"{method}'s predict() output")
            if config.obs_claims:  # the team's own claims, as its demonstrations record them
                obs[:, :, claims_channel(config)] = world.claims_windows(actions)
        episode_start[:] = False
        if hooks.on_batch_step is not None:
            hooks.on_batch_step(world, obs, actions)
        world.step(actions, check=False)  # masked choices, or checked by check_team_actions above
        cells, targets = world.uav_positions, world.target_cells
        for k in range(len(seeds)):
            stats[k].update(cells[k], targets[k], world.rewards[k])
        if privileged:
            for k, p in enumerate(team):
                p.after_step(world.copy(k))
        hooks.after_step(world, first)
    hooks.close()
    out = [s.result(world.metrics(k), world.t) for k, s in enumerate(stats)]
    if privileged:
        out = [p.result(row) for p, row in zip(team, out)]
    for row in out:  # the batch's time, shared among its episodes
        row["wall_seconds"] /= len(out)
    return out
