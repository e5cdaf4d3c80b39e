"""The search-and-track world as plain array code (no PettingZoo here), batch-first.

One ``World`` holds ``B >= 1`` copies of an episode of one scenario: the ground truth (UAV cells,
continuous target positions), every UAV's cognitive maps (log-odds ``Q``, search status ``E``,
UAV locations ``L``), the global coverage ``F`` and the metric counters, each array with a leading
copy axis (maps ``(B, n, W, H)``). ``step`` follows ``docs/model.md``'s order in four named
stages: move UAVs and targets, sensing areas and neighbours with the detections, the ``Q``/``E``/``L``
updates (``uav_marl.sim.belief``), metrics and rewards. All copies and UAVs are processed at once; no
Python loop over cells, UAVs or pairs. The PettingZoo env holds a world of ``B = 1`` and reads
copy 0; the harness steps many episodes of one setting as one world (the VMAS pattern);
``World.copy(b)`` is copy ``b`` read as one episode (``WorldCopy``: what the env, the renderer,
the per-step hooks and the heuristics' ``TeamKnowledge`` read).

Randomness comes from three generators per copy spawned from its episode seed: initial positions,
target motion and sensor noise. Target paths therefore do not depend on what the UAVs do, so every
controller run on the same episode seed meets the same targets, and a copy's episode does not
depend on the other copies of its world (tested).
"""

from __future__ import annotations

import time
from typing import Sequence

import numpy as np

from uav_marl.common.memory import check_world
from uav_marl.sim import belief, metrics, rewards
from uav_marl.sim.config import ScenarioConfig
from uav_marl.sim.grid import (
    MOVES,
    N_ACTIONS,
    GridTables,
    batched_distance,
    block_means,
    check_actions,
    claims_channel,
    observation_channels,
    scatter_claims,
    state_channels,
)
from uav_marl.sim.views import COPY_ARRAYS, STATE_ARRAYS, TeamKnowledge, WorldCopy  # noqa: F401  (TeamKnowledge: plugins import it here)


def first_episode_entropy(seed_rng: np.random.Generator) -> int:
    """The entropy of the next episode from the env's seeded stream: ``reset(seed=s)`` fixes the
    episode and every later ``reset()`` without a seed."""
    return int(seed_rng.integers(0, 2**63 - 1))


def _check_positions(value, shape: tuple[int, int], size: tuple[int, int], name: str, integer: bool) -> np.ndarray:
    array = np.asarray(value, dtype=np.float64)
    if array.shape != shape or not np.isfinite(array).all():
        raise ValueError(f"reset option {name} must be a finite array of shape {shape}, got {array.shape}")
    if integer and not (array == np.round(array)).all():
        raise ValueError(f"reset option {name} must hold integer cells")
    if (array < 0).any() or (array[:, 0] >= size[0]).any() or (array[:, 1] >= size[1]).any():
        raise ValueError(f"reset option {name} must lie in [0, {size[0]}) x [0, {size[1]})")
    return array.astype(np.int64) if integer else array.copy()


def episode_seed_sequence(seed: int | np.random.SeedSequence) -> np.random.SeedSequence:
    """The seed sequence of the episode that ``env.reset(seed=seed)`` starts (a ``SeedSequence``
    passes through)."""
    if isinstance(seed, np.random.SeedSequence):
        return seed
    return np.random.SeedSequence(first_episode_entropy(np.random.default_rng(int(seed))))


def _initial_copy(config: ScenarioConfig, seed_sequence: np.random.SeedSequence, options: dict | None):
    """One copy's generators (initial state, targets, sensor) and its initial positions, drawn in a
    fixed order; ``options`` may fix ``uav_positions`` / ``target_positions`` (the draws are made
    either way, so the other streams do not change)."""
    c, shape = config, (config.width, config.height)
    init_ss, target_ss, sensor_ss = seed_sequence.spawn(3)
    init_rng = np.random.default_rng(init_ss)
    uavs = np.stack([init_rng.integers(0, c.width, c.n_uavs), init_rng.integers(0, c.height, c.n_uavs)],
                    axis=1).astype(np.int64)
    targets = init_rng.random((c.n_targets, 2)) * np.array(shape)
    waypoints = init_rng.random((c.n_targets, 2)) * np.array(shape)
    options = dict(options or {})  # other keys are ignored, as Gymnasium envs do
    if "uav_positions" in options:
        uavs = _check_positions(options["uav_positions"], (c.n_uavs, 2), shape, "uav_positions", integer=True)
    if "target_positions" in options:
        targets = _check_positions(options["target_positions"], (c.n_targets, 2), shape, "target_positions",
                                   integer=False)
    return np.random.default_rng(target_ss), np.random.default_rng(sensor_ss), uavs, targets, waypoints


def _call(_name: str, part, *args):
    return part(*args)


class World:
    """Ground truth, cognitive maps and metrics of ``batch`` episodes of one ``config``, stepped
    together: ``reset(seeds)`` starts copy ``b`` on the episode ``env.reset(seed=seeds[b])``
    starts, ``step(actions (B, n))`` advances all copies."""

    def __init__(self, config: ScenarioConfig, batch: int = 1):
        if isinstance(batch, bool) or not isinstance(batch, (int, np.integer)) or batch < 1:
            raise ValueError(f"batch must be an integer >= 1, got {batch!r}")
        self.config, self.batch = config, int(batch)
        # before anything is allocated: what does not fit the memory budget is refused, naming the field
        check_world(config.n_uavs, config.width, config.height, config.belief_filter != "none", self.batch)
        self.tables = t = GridTables(config)
        self.shape, self.offsets = t.shape, t.offsets
        n, k = config.n_uavs, len(self.offsets)
        wp, hp = t.padded_shape
        self._copies = np.arange(self.batch)[:, None]  # (B, 1)
        self._uavs = np.arange(n)[None, :]  # (1, n)
        # Flat index of (copy, UAV) into padded (B, n, Wp, Hp) maps, of a copy into (B, Wp, Hp), and
        # of (copy, UAV) into unpadded (B, n, W, H) maps.
        self._row_base = ((self._copies * n + self._uavs) * (wp * hp))[..., None]  # (B, n, 1)
        self._copy_base = (np.arange(self.batch) * (wp * hp))[:, None, None]  # (B, 1, 1)
        self._map_base = (self._copies * n + self._uavs) * config.n_cells  # (B, n)
        self._mask_base = (self._copies * n + self._uavs) * N_ACTIONS  # (B, n): into (B, n, 9) masks
        self._heading = np.empty((self.batch, config.n_targets))
        self._fresh = np.empty((self.batch, config.n_targets, 2))
        self._noise = np.empty((self.batch, n, k))
        self._actions_shape = (self.batch, n)
        self._eye = np.broadcast_to(np.eye(n, dtype=bool), (self.batch, n, n))
        self.t = 0
        #: Set to a dict to accumulate seconds per stage of ``step`` (benchmarks/bench_env.py).
        self.timings: dict[str, float] | None = None

    # ------------------------------------------------------------------ episode
    def reset(self, seeds: Sequence[int | np.random.SeedSequence], options: dict | None = None) -> None:
        """Start copy ``b`` on episode ``seeds[b]`` (an episode seed, or the ``SeedSequence`` the
        env draws from its own stream); ``options`` go to every copy: ``uav_positions``
        (``(n_uavs, 2)`` integer cells) and ``target_positions`` (``(n_targets, 2)`` in ``[0, L)``),
        checked; other keys are ignored (Gymnasium's convention)."""
        if len(seeds) != self.batch:
            raise ValueError(f"reset needs {self.batch} seeds (one per copy), got {len(seeds)}")
        c, b, n = self.config, self.batch, self.config.n_uavs
        copies = [_initial_copy(c, episode_seed_sequence(s), options) for s in seeds]
        self.target_rngs = [copy[0] for copy in copies]
        self.sensor_rngs = [copy[1] for copy in copies]
        self.uav_positions, self.target_positions, self.waypoints = (np.stack([copy[i] for copy in copies])
                                                                     for i in (2, 3, 4))
        self.t = 0
        sizes = {"uav": n, "target": c.n_targets, "x": self.shape[0], "y": self.shape[1]}
        for array in STATE_ARRAYS:
            if array.zeros is not None:
                setattr(self, array.name, np.zeros((b, *(sizes.get(a, a) for a in array.axes)), dtype=array.zeros))
        self._hood = None
        self._relink()
        self.uav_locations = belief.fuse_uav_locations(self.uav_positions, self._hood, self.shape)
        self.reward_parts = (np.zeros((b, n)), np.zeros((b, n)), np.zeros((b, n)))  # r1, r2, r3 of the last step
        self.masks = self.tables.mask_table[self.uav_positions[..., 0], self.uav_positions[..., 1]]
        self.target_cells = np.floor(self.target_positions).astype(np.int64)  # the cells targets occupy
        if c.belief_filter != "none":  # beyond the paper: a Bayes filter of the same readings
            m = n if c.belief_filter == "local" else 1
            prior = float(belief.logit(np.array(min(c.n_targets / c.n_cells, 0.5))))
            self.filter_log_odds = np.full((b, m, *self.shape), prior, dtype=belief.FILTER_DTYPE)

    def _relink(self, adjacency: np.ndarray | None = None) -> None:
        """The UAVs' distances and their links ``N_i,t`` (a bool adjacency ``(B, n, n)`` with a true
        diagonal; ``R_c = 0``: only it) from the current positions, or ``adjacency`` where given,
        and the neighbourhood the fusion derives from them (kept while the links hold)."""
        self._uav_uav = batched_distance(self.uav_positions, self.uav_positions)
        if adjacency is None:
            if self.config.comm_radius == 0:
                adjacency = self._eye.copy()
            else:
                adjacency = self._uav_uav <= self.config.comm_radius + 1e-9
        adjacency.setflags(write=False)  # the world's own: the neighbourhood need not copy it
        if self._hood is None or not self._hood.same(adjacency):
            self._hood = belief.Neighbourhood(adjacency, check=False)
        self.adjacency = self._hood.adjacency

    # ------------------------------------------------------------------ dynamics
    def step(self, actions: np.ndarray, check: bool = True) -> None:
        """Advance every copy one step with ``actions`` ``(B, n)`` (ints in 0..8), in
        ``docs/model.md``'s order; ``check=False`` skips the test of the actions' shape and range
        (for callers that made it already, as the env does). The stages hand their products on as
        arguments: nothing of one step outlives it but the world's state."""
        if check:
            actions = self.check_actions(actions)
        stage = self._stage if self.timings is not None else _call
        stage("motion+clock", self._move_and_tick, actions)
        sensed, detections = stage("links+sensing+detections", self._link_and_sense)
        paid, increments = stage("belief update+fusion+exploration price", self._update_maps_and_price, sensed,
                                 detections)
        if self.config.belief_filter != "none":
            stage("belief filter", self._filter, increments)
        stage("metrics+rewards+masks", self._score_and_mask, paid)

    def check_actions(self, actions: np.ndarray) -> np.ndarray:
        """``actions`` as int64 ``(B, n)``, or a ``ValueError`` unless every value is a whole number
        in 0..8 (``grid.check_actions``)."""
        return check_actions(actions, self._actions_shape, "actions (copies, UAVs)")

    def _stage(self, name: str, part, *args):
        """``part(*args)``, its seconds added to ``timings[name]`` (benchmarks/bench_env.py's split)."""
        start = time.perf_counter()
        out = part(*args)
        self.timings[name] = self.timings.get(name, 0.0) + time.perf_counter() - start
        return out

    def _move_and_tick(self, actions: np.ndarray) -> None:
        """1. UAVs (an unavailable, off-grid action leaves the UAV where it is) and targets, then
        the clock ``t`` advances."""
        allowed = self.masks.reshape(-1)[self._mask_base + actions].astype(bool)
        self.uav_positions = self.uav_positions + MOVES[actions] * allowed[..., None]
        self._move_targets()
        self.t += 1

    def _move_targets(self) -> None:
        """Targets: a random walk or random waypoints at ``target_speed`` (each copy's own draws),
        reflected at the borders, kept strictly inside ``[0, L)``."""
        c = self.config
        if c.target_speed == 0:
            return
        size = self.tables.size
        if c.target_motion == "random_walk":
            heading = self._heading  # uniform in [0, 2 pi): the same doubles as rng.uniform(0, 2 pi)
            for rng, row in zip(self.target_rngs, heading):
                rng.random(out=row)
            heading *= 2.0 * np.pi
            step = np.empty((*heading.shape, 2))
            np.cos(heading, out=step[..., 0])
            np.sin(heading, out=step[..., 1])
            new = self.target_positions + c.target_speed * step
        else:  # random_waypoint
            delta = self.waypoints - self.target_positions
            dist = np.sqrt((delta**2).sum(axis=-1))
            arrive = dist <= c.target_speed
            scale = np.where(arrive, 1.0, c.target_speed / np.maximum(dist, 1e-12))
            new = self.target_positions + delta * scale[..., None]
            for rng, row in zip(self.target_rngs, self._fresh):
                rng.random(out=row)
            fresh = self._fresh * size
            self.waypoints = np.where(arrive[..., None], fresh, self.waypoints)
        np.abs(new, out=new)
        np.subtract(2.0 * size, new, out=new, where=new >= size)  # reflect at the far borders
        self.target_positions = np.minimum(new, self.tables.upper, out=new)
        self.target_cells = np.floor(self.target_positions).astype(np.int64)

    def _link_and_sense(self) -> tuple[np.ndarray, np.ndarray]:
        """2-3. Links ``N_i,t`` and sensing areas ``S_i,t`` from the new positions, then the
        detections: ``Z ~ Bernoulli(P_D)`` on target cells, ``Bernoulli(P_F)`` elsewhere, drawn for
        every disc cell on or off the grid (so the sensor stream does not depend on positions).
        Discs are written into maps padded by the disc radius by flat index (one scatter per array,
        no bounds test)."""
        c, tb = self.config, self.tables
        pad, (wp, hp), (w, h) = tb.pad, tb.padded_shape, self.shape
        cells = (self.uav_positions + pad)[:, :, None, :] + self.offsets[None, None]  # (B, n, K, 2)
        within = cells[..., 0] * hp + cells[..., 1]  # (B, n, K): index inside one padded map
        sensed = np.zeros((self.batch, c.n_uavs, wp, hp), dtype=bool)
        sensed.reshape(-1)[self._row_base + within] = True
        sensed = sensed[:, :, pad : pad + w, pad : pad + h]
        self._relink()
        target_cells = self.target_cells
        occupied = np.zeros((self.batch, wp, hp), dtype=bool)
        occupied[self._copies, target_cells[..., 0] + pad, target_cells[..., 1] + pad] = True
        for rng, out in zip(self.sensor_rngs, self._noise):
            rng.random(out=out)
        hit = self._noise < np.where(occupied.reshape(-1)[self._copy_base + within], c.p_detect, c.p_false_alarm)
        detections = np.zeros((self.batch, c.n_uavs, wp, hp), dtype=bool)
        detections.reshape(-1)[(self._row_base + within)[hit]] = True
        return sensed, detections[:, :, pad : pad + w, pad : pad + h]

    def _update_maps_and_price(self, sensed: np.ndarray, detections: np.ndarray
                               ) -> tuple[np.ndarray | None, np.ndarray]:
        """4. Section 4's update and fusion (``uav_marl.sim.belief``), and the global coverage ``F``;
        returns the refresh or coverage exploration reward where the scenario pays it (priced on the
        maps before this step's update, else ``None``) and this step's increments (14)."""
        c, t = self.config, self.t
        paid = None
        if c.exploration_reward == "refresh":
            paid = rewards.refresh_reward(self.search_status, sensed, t, len(self.offsets), c.w_explore)
        elif c.exploration_reward == "coverage":
            paid = rewards.coverage_reward(self.coverage, sensed, t, c.max_steps, len(self.offsets), c.w_explore)
        increments = belief.log_odds_increment(detections, sensed, c.p_detect, c.p_false_alarm)
        fused = belief.fuse_log_odds(self.log_odds, increments, self._hood, c.decay)
        self.log_odds = np.minimum(np.maximum(fused, -belief.Q_MAX, out=fused), belief.Q_MAX, out=fused)
        self.search_status = belief.fuse_search_status(self.search_status, sensed, self._hood, t)
        self.uav_locations = belief.fuse_uav_locations(self.uav_positions, self._hood, self.shape)
        self.coverage[sensed.any(axis=1)] = t
        return paid, increments

    def _filter(self, increments: np.ndarray) -> None:
        """4b. Beyond the paper: the Bayes filter of the same readings (``belief.filter_step``)."""
        c = self.config
        self.filter_log_odds = belief.filter_step(self.filter_log_odds, belief.reading_log_likelihood(increments),
                                                  self._hood, belief.motion_kernel(c.target_speed), c.belief_filter)

    def _score_and_mask(self, paid: np.ndarray | None) -> None:
        """5. Metrics (7) (``uav_marl.sim.metrics``) and rewards (35)-(38) (``uav_marl.sim.rewards``),
        then the action masks of the new cells."""
        c = self.config
        uav_target = batched_distance(self.uav_positions, self.target_cells)  # (B, n, V)
        self.target_observed_steps += metrics.observed_targets(uav_target, c.sensing_radius)
        track = rewards.tracking_reward(uav_target, c.sensing_radius, c.w_track, c.tracking_reward == "shared")
        exploration = rewards.local_exploration(self.search_status, self.t)
        if paid is not None:  # priced in _update_maps_and_price (refresh, coverage)
            explore = paid
        else:
            explore = rewards.exploration_reward(exploration, self.local_exploration, c.w_explore)
        self.local_exploration = exploration
        overlap = rewards.overlap_penalty(self._uav_uav, c.sensing_radius, c.w_overlap)
        self.reward_parts = (track, explore, overlap)
        self.rewards = track + explore - overlap
        self.masks = self.tables.mask_table[self.uav_positions[..., 0], self.uav_positions[..., 1]]

    # ------------------------------------------------------------------ views
    def observations(self) -> np.ndarray:
        """float32 ``(B, n, C, L_o, L_o)``: windows of ``P``, ``E / max(t, 1)`` and ``L`` (and with
        ``obs_summary`` block means of the whole ``P`` (the filtered belief with ``obs_filter``) and
        ``E / t``, then the variants' channels in ``grid.observation_channels``'s order)."""
        c = self.config
        index, inside = self._window_cells()
        obs = np.empty((self.batch, c.n_uavs, observation_channels(c), c.obs_size, c.obs_size), dtype=np.float32)
        q = self.log_odds.reshape(-1)[index]
        obs[:, :, 0] = np.where(inside, 1.0 / (1.0 + np.exp(q)), 0.0)
        obs[:, :, 1] = np.where(inside, self.search_status.reshape(-1)[index] / float(max(self.t, 1)), 1.0)
        obs[:, :, 2] = np.where(inside, self.uav_locations.reshape(-1)[index], 0.0)
        filtered = self.filtered_probability() if c.obs_filter else None  # once, for the window and the summary
        if c.obs_summary:  # the belief the window's filter channel reads, where there is one
            obs[:, :, 3] = block_means(self.probability() if filtered is None else filtered, c.obs_size)
            obs[:, :, 4] = block_means(self.search_status / float(max(self.t, 1)), c.obs_size)
        if c.obs_filter:
            obs[:, :, 3 + 2 * c.obs_summary] = self.windows(filtered)
        if c.obs_order:
            obs[:, :, 3 + 2 * c.obs_summary + c.obs_filter] = self.windows(self.earlier_linked_cells())
        if c.obs_claims:  # filled by the one who decides (claims_windows), in index order
            obs[:, :, claims_channel(c)] = 0.0
        if c.obs_clock:
            obs[:, :, -1] = self.clock()
        return obs

    def earlier_linked_cells(self, cells: np.ndarray | None = None) -> np.ndarray:
        """float32 ``(B, n, W, H)``: per UAV ``i``, 1 at the cells of the UAVs ``j < i`` it is linked
        with this step (``obs_order``'s map; several UAVs in one cell still make 1). ``cells`` ``(B, n,
        2)``: other cells of the UAVs to mark (default: where they are)."""
        cells = self.uav_positions if cells is None else cells
        maps = np.zeros((self.batch, self.config.n_uavs, *self.shape), dtype=np.float32)
        b, i, j = np.nonzero(np.tril(self.adjacency, k=-1))
        marked = cells[b, j]
        maps[b, i, marked[:, 0], marked[:, 1]] = 1.0
        return maps

    def claims_windows(self, actions: np.ndarray) -> np.ndarray:
        """float32 ``(B, n, L_o, L_o)``: ``obs_claims``'s channel for the team actions ``actions`` ``(B,
        n)``: per UAV ``i``, the window of the cells the UAVs ``j < i`` it is linked with move to (an
        unavailable action stays, as in ``step``), so row ``i`` reads only the actions of the UAVs
        before it."""
        size, b, n = self.config.obs_size, self.batch, self.config.n_uavs
        chosen = self.claim_index(self.claimed_cells(actions)[:, :, None, :])  # the table of the chosen moves only
        return scatter_claims(chosen, np.zeros((b, n, n), dtype=np.int64), size * size).reshape(b, n, size, size)

    def claim_index(self, cells: np.ndarray | None = None) -> np.ndarray:
        """int64 ``(B, n, n, 9)``: ``obs_claims``'s lookup table (``grid.scatter_claims``): ``[b, i, j,
        a]`` is the flat index (row-major) in UAV ``i``'s ``L_o x L_o`` window of the cell UAV ``j``
        moves to with action ``a`` (an unavailable move stays), for the UAVs ``j < i`` linked with
        ``i``; -1 for the other UAVs and for cells outside ``i``'s window. The vector envs hand it
        to the policy beside the window, so a policy fills the channel as it decodes. ``cells``
        ``(B, n, K, 2)``: other candidate cells per UAV ``j`` (default: where its 9 moves lead), giving
        ``(B, n, n, K)``."""
        size, half = self.config.obs_size, self.config.obs_size // 2
        if cells is None:
            cells = self.uav_positions[:, :, None, :] + MOVES[None, None] * self.masks[..., None]  # (B, j, 9, 2)
        rel = cells[:, None] - self.uav_positions[:, :, None, None, :] + half  # (B, i, j, K, 2)
        inside = ((rel >= 0) & (rel < size)).all(axis=-1)
        earlier = np.tril(self.adjacency, k=-1)[..., None]  # (B, i, j, 1)
        return np.where(inside & earlier, rel[..., 0] * size + rel[..., 1], -1)

    def claimed_cells(self, actions: np.ndarray) -> np.ndarray:
        """int ``(B, n, 2)``: the cells the team actions ``actions`` ``(B, n)`` lead to (an unavailable
        move stays, as in ``step``)."""
        actions = np.asarray(actions, dtype=np.int64)
        allowed = np.take_along_axis(self.masks, actions[..., None], axis=-1).astype(bool)
        return self.uav_positions + MOVES[actions] * allowed

    def _window_cells(self) -> tuple[np.ndarray, np.ndarray]:
        """Each UAV's window as flat indices into its own ``(B, n, W, H)`` maps, and whether each
        window cell is on the grid: ``(B, n, L_o, L_o)`` each."""
        c, tb = self.config, self.tables
        cell = self.uav_positions[..., 0] * c.height + self.uav_positions[..., 1]  # (B, n)
        return tb.window_index[cell] + self._map_base[..., None, None], tb.window_inside[cell]

    def windows(self, maps: np.ndarray, outside: float = 0.0) -> np.ndarray:
        """Each UAV's ``L_o x L_o`` window, centred on its cell, of its own map (``maps``: ``(B, n, W,
        H)``, or ``(B, W, H)`` for one map of the whole copy such as the true targets): ``(B, n, L_o,
        L_o)``, ``outside`` off the grid. ``observations`` reads its channels this way."""
        index, inside = self._window_cells()
        maps = np.broadcast_to(maps[:, None] if maps.ndim == 3 else maps, (self.batch, self.config.n_uavs, *self.shape))
        return np.where(inside, np.ascontiguousarray(maps).reshape(-1)[index], outside)

    def clock(self) -> float:
        """``t / T``: the share of the episode taken (``obs_clock``'s channel)."""
        return self.t / float(self.config.max_steps)

    def global_state(self) -> np.ndarray:
        """float32 ``(B, 3, W, H)``: true target occupancy, ``F / max(t, 1)``, all-UAV locations (and
        the clock ``t / T`` with ``obs_clock``: ``(B, 4, W, H)``)."""
        state = np.zeros((self.batch, state_channels(self.config), *self.shape), dtype=np.float32)
        cells, uavs = self.target_cells, self.uav_positions
        state[self._copies, 0, cells[..., 0], cells[..., 1]] = 1.0
        state[:, 1] = self.coverage / float(max(self.t, 1))
        state[self._copies, 2, uavs[..., 0], uavs[..., 1]] = 1.0
        if self.config.obs_clock:
            state[:, 3] = self.clock()
        return state

    def agent_states(self) -> np.ndarray:
        """float32 ``(B, n, C + 1, W, H)``: the global state plus a one-hot of each UAV's own cell (last)."""
        c = state_channels(self.config)
        out = np.empty((self.batch, self.config.n_uavs, c + 1, *self.shape), dtype=np.float32)
        out[:, :, :c] = self.global_state()[:, None]
        out[:, :, c] = 0.0
        out[self._copies, self._uavs, c, self.uav_positions[..., 0], self.uav_positions[..., 1]] = 1.0
        return out

    def probability(self) -> np.ndarray:
        """``(B, n, W, H)``: every UAV's target-probability map ``P_i``."""
        return belief.probability_from_log_odds(self.log_odds)

    def filtered_probability(self, b: int | None = None) -> np.ndarray | None:
        """``(B, n, W, H)`` (copy ``b`` only: ``(n, W, H)``): every UAV's filtered belief, the
        probability of a target per cell, float32 (the ``team`` belief is one map all UAVs share,
        a read-only view); ``None`` without ``belief_filter``."""
        if self.config.belief_filter == "none":
            return None
        log_odds = self.filter_log_odds if b is None else self.filter_log_odds[b]
        prob = 1.0 / (1.0 + np.exp(-log_odds))
        return np.broadcast_to(prob, (*log_odds.shape[:-3], self.config.n_uavs, *self.shape))

    def replicate(self, b: int, k: int) -> World:
        """A new world of ``k`` copies of copy ``b`` now: its state and its random streams (each
        copy's target and sensor generators are copies of ``b``'s), nothing shared with this world.
        Stepped with the same actions, every copy goes on exactly as ``b`` would; with different
        actions, the copies differ by those alone (common random numbers: branching an episode to
        compare actions in the same future). Replace a copy's ``target_rngs`` / ``sensor_rngs`` to
        draw another future."""
        if not 0 <= b < self.batch:
            raise IndexError(f"copy must be in 0..{self.batch - 1}, got {b}")
        out = World(self.config, k)
        out.load_copies(self, [b] * k)
        return out

    def load_copies(self, source: World, copies: Sequence[int]) -> None:
        """Make copy ``j`` of this world the state of copy ``copies[j]`` of ``source`` (a world of the
        same scenario), arrays and generators copied (``replicate``)."""
        import copy as _copy

        if len(copies) != self.batch:
            raise ValueError(f"load_copies needs {self.batch} copies (one per copy), got {len(copies)}")
        if source.config != self.config:
            raise ValueError("load_copies: the source world has another scenario")
        index = np.asarray(copies, dtype=np.int64)
        for array in STATE_ARRAYS:
            if array.name != "adjacency":  # a neighbourhood's, rebuilt below
                setattr(self, array.name, getattr(source, array.name)[index])  # fancy indexing copies
        if self.config.belief_filter != "none":
            self.filter_log_odds = source.filter_log_odds[index]
        self.reward_parts = tuple(p[index] for p in source.reward_parts)
        self.t = source.t
        self.target_rngs = [_copy.deepcopy(source.target_rngs[i]) for i in index]
        self.sensor_rngs = [_copy.deepcopy(source.sensor_rngs[i]) for i in index]
        self._hood = None
        self._relink(source.adjacency[index])

    def copy(self, b: int = 0) -> WorldCopy:
        """Copy ``b`` read as one episode (no data is copied)."""
        if not 0 <= b < self.batch:
            raise IndexError(f"copy must be in 0..{self.batch - 1}, got {b}")
        return WorldCopy(self, b)

    def knowledge(self, b: int, observations: np.ndarray | None = None) -> TeamKnowledge:
        """What copy ``b``'s UAVs know now (copies of the arrays); ``observations`` ``(n, C, L, L)``
        if already built."""
        return TeamKnowledge(
            config=self.config, t=self.t,
            observations=self.observations()[b] if observations is None else observations,
            action_masks=self.masks[b].copy(), own_cells=self.uav_positions[b].copy(),
            neighbours=self.adjacency[b].copy(), probability=belief.probability_from_log_odds(self.log_odds[b]),
            search_status=self.search_status[b].copy(), uav_locations=self.uav_locations[b].copy(),
            filtered=None if self.config.belief_filter == "none" else self.filtered_probability(b).copy(),
        )

    def metrics(self, b: int) -> dict:
        """Copy ``b``'s observation rate, exploration rate, per-target rates and their std, over
        the steps taken (``uav_marl.sim.metrics``: (7)-(9) with ``t`` in place of ``T``)."""
        return metrics.episode_metrics(self.target_observed_steps[b], self.coverage[b], self.t)
