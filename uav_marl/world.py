"""The search-and-track world as plain array code (no PettingZoo here).

One ``World`` holds the ground truth (UAV cells, continuous target positions), every UAV's
cognitive maps (log-odds ``Q``, search status ``E``, UAV locations ``L``), the global coverage
``F`` and the metric counters. ``step`` follows ``docs/model.md``'s order: move UAVs and targets, sensing
areas and neighbours, detections, ``Q``/``E``/``L`` updates (``uav_marl.belief``), metrics and
rewards. All UAVs are processed at once; no Python loop over cells, UAVs or pairs.

Randomness comes from three generators spawned from the episode seed: initial positions, target
motion and sensor noise. Target paths therefore do not depend on what the UAVs do, so every
controller run on the same episode seed meets the same targets.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass

import numpy as np

from uav_marl import belief, metrics, rewards
from uav_marl.config import ScenarioConfig

#: Action -> (dx, dy). 0 = stay, then the eight neighbours clockwise from north (+y).
ACTION_NAMES = ("stay", "N", "NE", "E", "SE", "S", "SW", "W", "NW")
MOVES = np.array(
    [(0, 0), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1)], dtype=np.int64
)
N_ACTIONS = len(MOVES)


def first_episode_entropy(seed_rng: np.random.Generator) -> int:
    """The entropy of the next episode from the env's seeded stream: ``reset(seed=s)`` fixes the
    episode and every later ``reset()`` without a seed."""
    return int(seed_rng.integers(0, 2**63 - 1))


@dataclass(frozen=True)
class TeamKnowledge:
    """Every UAV's own knowledge at one step, stacked over UAVs (index ``i`` = ``uav_i``).

    What a decentralised controller decides from: no target truth.

    Attributes:
        config: the scenario (known a priori: grid size, radii, sensor model, UAV count).
        t: steps taken.
        observations: ``(n, 3, L_o, L_o)`` local windows (the learned policies' input).
        action_masks: ``(n, 9)`` int8, 1 = the move stays on the grid.
        own_cells: ``(n, 2)`` each UAV's own cell ``(x, y)``.
        neighbours: ``(n, n)`` bool, ``N_i,t`` (the UAVs ``i`` exchanged maps with this step).
        probability: ``(n, W, H)`` fused target-probability maps ``P_i``.
        search_status: ``(n, W, H)`` fused search-status maps ``E_i`` (step last sensed, 0 = never).
        uav_locations: ``(n, W, H)`` fused UAV-location maps ``L_i``.
    """

    config: ScenarioConfig
    t: int
    observations: np.ndarray
    action_masks: np.ndarray
    own_cells: np.ndarray
    neighbours: np.ndarray
    probability: np.ndarray
    search_status: np.ndarray
    uav_locations: np.ndarray

    @property
    def n_uavs(self) -> int:
        return self.config.n_uavs


def _check_positions(value, shape: tuple[int, int], size: tuple[int, int], name: str, integer: bool) -> np.ndarray:
    array = np.asarray(value, dtype=np.float64)
    if array.shape != shape or not np.isfinite(array).all():
        raise ValueError(f"reset option {name} must be a finite array of shape {shape}, got {array.shape}")
    if integer and not (array == np.round(array)).all():
        raise ValueError(f"reset option {name} must hold integer cells")
    if (array < 0).any() or (array[:, 0] >= size[0]).any() or (array[:, 1] >= size[1]).any():
        raise ValueError(f"reset option {name} must lie in [0, {size[0]}) x [0, {size[1]})")
    return array.astype(np.int64) if integer else array.copy()


def observation_channels(config: ScenarioConfig) -> int:
    """3 (the paper's windows of P, E / t, L), 5 with ``obs_summary``."""
    return 5 if config.obs_summary else 3


def block_means(maps: np.ndarray, size: int) -> np.ndarray:
    """``(..., W, H)`` maps averaged over a ``size x size`` partition of the grid (blocks as equal as
    the grid allows): ``(..., size, size)``, the same shape on every grid."""
    w, h = maps.shape[-2:]
    ex = np.linspace(0, w, size + 1).round().astype(int)
    ey = np.linspace(0, h, size + 1).round().astype(int)
    sums = np.add.reduceat(np.add.reduceat(maps, ex[:-1], axis=-2), ey[:-1], axis=-1)
    return sums / (np.diff(ex)[:, None] * np.diff(ey)[None, :])


@functools.lru_cache(maxsize=64)
def disc_offsets(radius: float) -> np.ndarray:
    """Integer offsets ``(dx, dy)`` with ``dx^2 + dy^2 <= radius^2`` (29 for radius 3).

    Cached per radius (controllers ask for it every step); the array is read-only."""
    r = int(np.floor(radius))
    dx, dy = np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1), indexing="ij")
    inside = dx**2 + dy**2 <= radius**2 + 1e-9
    offsets = np.stack([dx[inside], dy[inside]], axis=1)
    offsets.flags.writeable = False
    return offsets


def pairwise_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distances between rows of ``a`` (n, 2) and ``b`` (m, 2): ``(n, m)``."""
    diff = a[:, None, :].astype(np.float64) - b[None, :, :]
    return np.sqrt((diff**2).sum(axis=-1))


def check_team_actions(actions, n_uavs: int, who: str = "actions") -> np.ndarray:
    """``actions`` as an int64 array ``(n_uavs,)``: one whole number in 0..8 per UAV, or a
    ``ValueError`` naming ``who`` and what it gave (never truncated, never an index error)."""
    try:
        arr = np.asarray(actions)
    except Exception:  # ragged lists and the like
        raise ValueError(f"{who} must be {n_uavs} integers in 0..{N_ACTIONS - 1}, got {actions!r}") from None
    if arr.shape != (n_uavs,) or not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
        raise ValueError(f"{who} must be {n_uavs} integers in 0..{N_ACTIONS - 1} (one per UAV), got "
                         f"{arr.dtype} of shape {arr.shape}: {str(actions)[:80]}")
    if np.issubdtype(arr.dtype, np.floating):
        if not np.isfinite(arr).all() or (arr != np.round(arr)).any():
            raise ValueError(f"{who} must be whole numbers in 0..{N_ACTIONS - 1}, got {arr.tolist()}")
    if arr.size and (arr.min() < 0 or arr.max() >= N_ACTIONS):
        raise ValueError(f"{who} must be in 0..{N_ACTIONS - 1}, got {arr.tolist()}")
    return arr.astype(np.int64)


def action_masks(positions: np.ndarray, width: int, height: int) -> np.ndarray:
    """int8 ``(n, 9)``: 1 where the move keeps the UAV on the grid (stay is always 1)."""
    new = positions[:, None, :] + MOVES[None]
    inside = (new[..., 0] >= 0) & (new[..., 0] < width) & (new[..., 1] >= 0) & (new[..., 1] < height)
    return inside.astype(np.int8)


class GridTables:
    """The tables every world of one scenario precomputes, with public names (``World`` and
    ``uav_marl.batch.BatchedWorld`` read the same ones):

    - ``offsets``: the sensing disc's cell offsets; ``pad`` its radius in cells and
      ``padded_shape`` the grid padded by it (discs are written into padded maps, no bounds test);
    - ``window_index`` / ``window_inside`` ``(cells, L_o, L_o)``: for every grid cell, the flat
      indices of its observation window (clipped to the grid) and which of them lie inside, so an
      observation is a few gathers, cost ``n x L_o^2``;
    - ``mask_table`` ``(W, H, 9)``: the action mask of every cell; ``size``: the grid as floats.
    """

    def __init__(self, config: ScenarioConfig):
        c = config
        self.shape = (c.width, c.height)
        self.offsets = disc_offsets(c.sensing_radius)
        half = c.obs_size // 2
        o = np.arange(-half, half + 1)
        gx = np.arange(c.width)[:, None, None, None] + o[None, None, :, None]  # (W, 1, L, 1)
        gy = np.arange(c.height)[None, :, None, None] + o[None, None, None, :]  # (1, H, 1, L)
        inside = ((gx >= 0) & (gx < c.width)) & ((gy >= 0) & (gy < c.height))
        flat = np.clip(gx, 0, c.width - 1) * c.height + np.clip(gy, 0, c.height - 1)
        self.window_index = flat.reshape(c.n_cells, c.obs_size, c.obs_size)
        self.window_inside = inside.reshape(c.n_cells, c.obs_size, c.obs_size)
        self.pad = int(np.abs(self.offsets).max())
        self.padded_shape = (c.width + 2 * self.pad, c.height + 2 * self.pad)
        xs, ys = np.meshgrid(np.arange(c.width), np.arange(c.height), indexing="ij")
        masks = action_masks(np.stack([xs.ravel(), ys.ravel()], 1), c.width, c.height)
        self.mask_table = masks.reshape(c.width, c.height, N_ACTIONS)
        self.size = np.array(self.shape, dtype=np.float64)


class World:
    """Ground truth, cognitive maps and metrics of one episode."""

    def __init__(self, config: ScenarioConfig):
        self.config = config
        c = config
        self.tables = GridTables(config)
        self.shape, self.offsets = self.tables.shape, self.tables.offsets
        self._uav_index = np.arange(c.n_uavs)
        self._eye = np.eye(c.n_uavs, dtype=bool)
        self._disc_rows = np.repeat(self._uav_index[:, None], len(self.offsets), axis=1)
        self.t = 0
        #: Set to a dict to accumulate seconds per part of ``step`` (benchmarks/bench_env.py).
        self.timings: dict[str, float] | None = None

    # ------------------------------------------------------------------ episode
    def reset(self, seed_sequence: np.random.SeedSequence, options: dict | None = None) -> None:
        """Start an episode from ``seed_sequence``; ``options`` may fix ``uav_positions``
        (``(n_uavs, 2)`` integer cells) and ``target_positions`` (``(n_targets, 2)`` continuous
        positions in ``[0, L)``), the rest still drawn from the seed (the draws are made either way,
        so the other streams do not change). Other keys are ignored (Gymnasium's convention; the
        PettingZoo API test passes one)."""
        c = self.config
        init_ss, target_ss, sensor_ss = seed_sequence.spawn(3)
        init_rng = np.random.default_rng(init_ss)
        self.target_rng = np.random.default_rng(target_ss)
        self.sensor_rng = np.random.default_rng(sensor_ss)

        self.t = 0
        self.uav_positions = np.stack(
            [init_rng.integers(0, c.width, c.n_uavs), init_rng.integers(0, c.height, c.n_uavs)],
            axis=1,
        ).astype(np.int64)
        self.target_positions = init_rng.random((c.n_targets, 2)) * np.array(self.shape)
        self.waypoints = init_rng.random((c.n_targets, 2)) * np.array(self.shape)
        options = dict(options or {})  # other keys are ignored, as Gymnasium envs do
        if "uav_positions" in options:
            self.uav_positions = _check_positions(options["uav_positions"], (c.n_uavs, 2), self.shape,
                                                  "uav_positions", integer=True)
        if "target_positions" in options:
            self.target_positions = _check_positions(options["target_positions"], (c.n_targets, 2), self.shape,
                                                     "target_positions", integer=False)

        n, w, h = c.n_uavs, c.width, c.height
        self.log_odds = np.zeros((n, w, h), dtype=np.float64)
        self.search_status = np.zeros((n, w, h), dtype=np.int32)
        self.coverage = np.zeros((w, h), dtype=np.int64)  # F(x, y): last step covered
        self.target_observed_steps = np.zeros(c.n_targets, dtype=np.int64)
        self.local_exploration = np.zeros(n, dtype=np.float64)  # beta_i,t of eq. (37)
        self.adjacency = self._neighbours()
        self.uav_locations = belief.fuse_uav_locations(self.uav_positions, self.adjacency, self.shape)
        self.rewards = np.zeros(n, dtype=np.float64)
        self.reward_parts = (np.zeros(n), np.zeros(n), np.zeros(n))  # r1, r2, r3 of the last step
        self.masks = self.tables.mask_table[self.uav_positions[:, 0], self.uav_positions[:, 1]]

    @property
    def target_cells(self) -> np.ndarray:
        return np.floor(self.target_positions).astype(np.int64)

    def _neighbours(self, uav_distance: np.ndarray | None = None) -> np.ndarray:
        """``N_i,t`` as a bool adjacency with a true diagonal (``R_c = 0``: only the diagonal)."""
        if self.config.comm_radius == 0:
            return self._eye.copy()
        if uav_distance is None:
            uav_distance = pairwise_distance(self.uav_positions, self.uav_positions)
        return uav_distance <= self.config.comm_radius + 1e-9

    # ------------------------------------------------------------------ dynamics
    def _move_targets(self) -> None:
        c = self.config
        if c.target_speed == 0:
            return
        size = self.tables.size
        if c.target_motion == "random_walk":
            heading = self.target_rng.uniform(0.0, 2.0 * np.pi, c.n_targets)
            step = np.empty((c.n_targets, 2))
            np.cos(heading, out=step[:, 0])
            np.sin(heading, out=step[:, 1])
            new = self.target_positions + c.target_speed * step
        else:  # random_waypoint
            delta = self.waypoints - self.target_positions
            dist = np.sqrt((delta**2).sum(axis=1))
            arrive = dist <= c.target_speed
            scale = np.where(arrive, 1.0, c.target_speed / np.maximum(dist, 1e-12))
            new = self.target_positions + delta * scale[:, None]
            fresh = self.target_rng.random((c.n_targets, 2)) * size
            self.waypoints = np.where(arrive[:, None], fresh, self.waypoints)
        # Reflect at the borders, then keep strictly inside [0, L).
        new = np.abs(new)
        new = np.where(new >= size, 2.0 * size - new, new)
        self.target_positions = np.minimum(new, np.nextafter(size, 0.0))

    def step(self, actions: np.ndarray) -> None:
        """Advance one step with ``actions`` (int array ``(n_uavs,)`` in 0..8), in ``docs/model.md``'s order."""
        if self.timings is None:
            self._move(actions)
            self._sense()
            self._update_maps()
            self._score()
            return
        parts = (("motion", self._move, (actions,)), ("sensing+detections", self._sense, ()),
                 ("belief update+fusion", self._update_maps, ()), ("metrics+rewards", self._score, ()))
        for name, part, args in parts:  # benchmarks/bench_env.py asks for the split
            start = time.perf_counter()
            part(*args)
            self.timings[name] = self.timings.get(name, 0.0) + time.perf_counter() - start

    def _move(self, actions: np.ndarray) -> None:
        """1. UAVs (an unavailable, off-grid action leaves the UAV where it is) and targets."""
        allowed = self.masks[self._uav_index, actions].astype(bool)
        self.uav_positions = self.uav_positions + MOVES[actions] * allowed[:, None]
        self._move_targets()
        self.t += 1

    def _sense(self) -> None:
        """2-3. Sensing areas ``S_i,t`` and neighbours ``N_i,t`` from the new positions, then the
        detections: ``Z ~ Bernoulli(P_D)`` on target cells, ``Bernoulli(P_F)`` elsewhere, drawn for
        every disc cell on or off the grid (so the sensor stream does not depend on positions).
        Discs are written into maps padded by the disc radius: no bounds test is needed."""
        c = self.config
        n, w, h = c.n_uavs, c.width, c.height
        pad, (wp, hp) = self.tables.pad, self.tables.padded_shape
        cells = (self.uav_positions + pad)[:, None, :] + self.offsets[None]  # (n, K, 2), padded
        cx, cy = cells[..., 0], cells[..., 1]
        sensed_padded = np.zeros((n, wp, hp), dtype=bool)
        sensed_padded[self._disc_rows, cx, cy] = True
        self._sensed = sensed_padded[:, pad : pad + w, pad : pad + h]
        self._uav_uav = pairwise_distance(self.uav_positions, self.uav_positions)
        self.adjacency = self._neighbours(self._uav_uav)
        target_cells = self.target_cells
        occupied = np.zeros((wp, hp), dtype=bool)
        occupied[target_cells[:, 0] + pad, target_cells[:, 1] + pad] = True
        noise = self.sensor_rng.random(cx.shape)
        hit = noise < np.where(occupied[cx, cy], c.p_detect, c.p_false_alarm)
        detections_padded = np.zeros((n, wp, hp), dtype=bool)
        detections_padded[self._disc_rows[hit], cx[hit], cy[hit]] = True
        self._detections = detections_padded[:, pad : pad + w, pad : pad + h]

    def _update_maps(self) -> None:
        """4. Section 4's update and fusion (``uav_marl.belief``), and the global coverage ``F``."""
        c, t, sensed = self.config, self.t, self._sensed
        if c.exploration_reward == "refresh":  # priced on the UAV's own map before this step's update
            self._refresh = rewards.refresh_reward(self.search_status, sensed, t, len(self.offsets), c.w_explore)
        increments = belief.log_odds_increment(self._detections, sensed, c.p_detect, c.p_false_alarm)
        fused = belief.fuse_log_odds(self.log_odds, increments, self.adjacency, c.decay)
        self.log_odds = np.minimum(np.maximum(fused, -belief.Q_MAX, out=fused), belief.Q_MAX, out=fused)
        self.search_status = belief.fuse_search_status(self.search_status, sensed, self.adjacency, t)
        self.uav_locations = belief.fuse_uav_locations(self.uav_positions, self.adjacency, self.shape)
        self.coverage[sensed.any(axis=0)] = t

    def _score(self) -> None:
        """5. Metrics (7) (``uav_marl.metrics``) and rewards (35)-(38) (``uav_marl.rewards``)."""
        c = self.config
        uav_target = pairwise_distance(self.uav_positions, self.target_cells)  # (n, V)
        self.target_observed_steps += metrics.observed_targets(uav_target, c.sensing_radius)
        track = rewards.tracking_reward(uav_target, c.sensing_radius, c.w_track, c.tracking_reward == "shared")
        exploration = rewards.local_exploration(self.search_status, self.t)
        if c.exploration_reward == "refresh":
            explore = self._refresh
        else:
            explore = rewards.exploration_reward(exploration, self.local_exploration, c.w_explore)
        self.local_exploration = exploration
        overlap = rewards.overlap_penalty(self._uav_uav, c.sensing_radius, c.w_overlap)
        self.reward_parts = (track, explore, overlap)
        self.rewards = track + explore - overlap
        self.masks = self.tables.mask_table[self.uav_positions[:, 0], self.uav_positions[:, 1]]

    # ------------------------------------------------------------------ views
    def observations(self) -> np.ndarray:
        """float32 ``(n_uavs, 3, L_o, L_o)``: windows of ``P``, ``E / max(t, 1)`` and ``L``."""
        c = self.config
        cell = self.uav_positions[:, 0] * c.height + self.uav_positions[:, 1]
        index = self.tables.window_index[cell] + (self._uav_index * c.n_cells)[:, None, None]
        inside = self.tables.window_inside[cell]
        obs = np.empty((c.n_uavs, observation_channels(c), c.obs_size, c.obs_size), dtype=np.float32)
        q = self.log_odds.reshape(-1)[index]
        obs[:, 0] = np.where(inside, 1.0 / (1.0 + np.exp(q)), 0.0)
        obs[:, 1] = np.where(inside, self.search_status.reshape(-1)[index] / float(max(self.t, 1)), 1.0)
        obs[:, 2] = np.where(inside, self.uav_locations.reshape(-1)[index], 0.0)
        if c.obs_summary:
            obs[:, 3] = block_means(self.probability(), c.obs_size)
            obs[:, 4] = block_means(self.search_status / float(max(self.t, 1)), c.obs_size)
        return obs

    def global_state(self) -> np.ndarray:
        """float32 ``(3, W, H)``: true target occupancy, ``F / max(t, 1)``, all-UAV locations."""
        c = self.config
        state = np.zeros((3, c.width, c.height), dtype=np.float32)
        cells = self.target_cells
        state[0, cells[:, 0], cells[:, 1]] = 1.0
        state[1] = self.coverage / float(max(self.t, 1))
        state[2, self.uav_positions[:, 0], self.uav_positions[:, 1]] = 1.0
        return state

    def agent_states(self) -> np.ndarray:
        """float32 ``(n_uavs, 4, W, H)``: the global state plus a one-hot of each UAV's own cell."""
        c = self.config
        out = np.empty((c.n_uavs, 4, c.width, c.height), dtype=np.float32)
        out[:, :3] = self.global_state()[None]
        out[:, 3] = 0.0
        out[self._uav_index, 3, self.uav_positions[:, 0], self.uav_positions[:, 1]] = 1.0
        return out

    def probability(self) -> np.ndarray:
        return belief.probability_from_log_odds(self.log_odds)

    def knowledge(self, observations: np.ndarray | None = None) -> TeamKnowledge:
        """What each UAV knows now (copies), stacked over UAVs; ``observations`` if already built."""
        return TeamKnowledge(
            config=self.config,
            t=self.t,
            observations=self.observations() if observations is None else observations,
            action_masks=self.masks.copy(),
            own_cells=self.uav_positions.copy(),
            neighbours=self.adjacency.copy(),
            probability=self.probability(),
            search_status=self.search_status.copy(),
            uav_locations=self.uav_locations.copy(),
        )

    # ------------------------------------------------------------------ metrics
    def target_observation_rates(self) -> np.ndarray:
        return metrics.target_observation_rates(self.target_observed_steps, self.t)

    def observation_rate(self) -> float:
        """``alpha-bar`` (7)-(8) over the ``t`` steps taken."""
        return float(self.target_observation_rates().mean())

    def exploration_rate(self) -> float:
        """``beta`` (9) with ``t`` in place of ``T``."""
        return metrics.exploration_rate(self.coverage, self.t)

    def metrics(self) -> dict:
        """Observation rate, exploration rate, per-target rates and their std, over the steps taken."""
        return metrics.episode_metrics(self.target_observed_steps, self.coverage, self.t)
