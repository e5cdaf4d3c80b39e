"""Many copies of the world as one array program: ``BatchedWorld``.

``B`` episodes of one scenario step together: every array of ``uav_marl.world.World`` gains a
leading batch dimension (maps ``(B, n, W, H)``, the fusion products batched matmuls), and each copy
keeps its own episode seed and generators (initial positions, target motion, sensor noise), drawn
exactly as ``World`` draws them, so copy ``b``'s episode equals ``World``'s for its seed (tested).
Used where many episodes run at once: the harness's chunks of episodes of one setting (learned
policies in lockstep, heuristic sweeps) and through it the tuner's evaluation. The PettingZoo env
stays the public API and SuperSuit the training path.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from uav_marl import belief, metrics, rewards
from uav_marl.config import ScenarioConfig
from uav_marl.world import (
    MOVES,
    GridTables,
    TeamKnowledge,
    World,
    block_means,
    first_episode_entropy,
    observation_channels,
)


def batched_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distances ``(B, n, m)`` between rows of ``a`` ``(B, n, 2)`` and ``b`` ``(B, m, 2)``
    (the same operations as ``world.pairwise_distance``, copy by copy)."""
    diff = a[:, :, None, :].astype(np.float64) - b[:, None, :, :]
    return np.sqrt((diff**2).sum(axis=-1))


class BatchedWorld:
    """``B`` worlds of one ``config``; ``reset(seeds)`` starts copy ``b`` on episode ``seeds[b]``
    (the episode ``env.reset(seed=seeds[b])`` starts), ``step(actions (B, n))`` advances all."""

    def __init__(self, config: ScenarioConfig, batch: int):
        if batch < 1:
            raise ValueError(f"batch must be >= 1, got {batch}")
        self.config, self.batch = config, batch
        self.tables = GridTables(config)  # the precomputed tables (disc, windows, masks), shared with World
        t = self.tables
        self.shape, self.offsets, self._pad, self._padded_shape = t.shape, t.offsets, t.pad, t.padded_shape
        self._batch_index = np.arange(batch)
        n, k = config.n_uavs, len(self.offsets)
        wp, hp = self._padded_shape
        # Flat index of (copy, UAV) into the padded (B, n, Wp, Hp) maps, and of the copy into (B, Wp, Hp).
        self._row_base = ((self._batch_index[:, None] * n + np.arange(n)[None, :]) * (wp * hp))[..., None]  # (B, n, 1)
        self._copy_base = (self._batch_index * (wp * hp))[:, None, None]  # (B, 1, 1)
        self._noise = np.empty((batch, n, k))
        self._heading = np.empty((batch, config.n_targets))
        self.t = 0

    # ------------------------------------------------------------------ episode
    def reset(self, seeds: Sequence[int], options: dict | None = None) -> None:
        if len(seeds) != self.batch:
            raise ValueError(f"reset needs {self.batch} seeds, got {len(seeds)}")
        worlds = []
        for seed in seeds:  # one World per copy draws the initial state exactly as the env does
            w = World(self.config)
            w.reset(np.random.SeedSequence(first_episode_entropy(np.random.default_rng(int(seed)))), options)
            worlds.append(w)
        self.target_rngs = [w.target_rng for w in worlds]
        self.sensor_rngs = [w.sensor_rng for w in worlds]
        stack = lambda name: np.stack([getattr(w, name) for w in worlds])  # noqa: E731
        for name in ("uav_positions", "target_positions", "waypoints", "log_odds", "search_status", "coverage",
                     "target_observed_steps", "local_exploration", "adjacency", "uav_locations", "rewards", "masks"):
            setattr(self, name, stack(name))
        self.t = 0

    @property
    def target_cells(self) -> np.ndarray:
        return np.floor(self.target_positions).astype(np.int64)

    # ------------------------------------------------------------------ dynamics
    def step(self, actions: np.ndarray) -> None:
        """Advance every copy one step with ``actions`` ``(B, n)`` (ints in 0..8), ``docs/model.md``'s order."""
        c = self.config
        b = self._batch_index[:, None]
        n = c.n_uavs
        # 1. Motion.
        allowed = self.masks[b, np.arange(n)[None, :], actions].astype(bool)
        self.uav_positions = self.uav_positions + MOVES[actions] * allowed[..., None]
        self._move_targets()
        self.t += 1
        t = self.t
        # 2-3. Sensing areas, neighbours, detections (each copy's own sensor stream). Cells are
        # addressed by flat indices into the padded maps (one gather / scatter per array).
        pad, (wp, hp), (w, h) = self._pad, self._padded_shape, self.shape
        cells = (self.uav_positions + pad)[:, :, None, :] + self.offsets[None, None]  # (B, n, K, 2)
        within = cells[..., 0] * hp + cells[..., 1]  # (B, n, K): index inside one padded map
        sensed_padded = np.zeros((self.batch, n, wp, hp), dtype=bool)
        sensed_padded.reshape(-1)[self._row_base + within] = True
        sensed = sensed_padded[:, :, pad : pad + w, pad : pad + h]
        uav_uav = batched_distance(self.uav_positions, self.uav_positions)
        if c.comm_radius == 0:
            self.adjacency = np.broadcast_to(np.eye(n, dtype=bool), (self.batch, n, n)).copy()
        else:
            self.adjacency = uav_uav <= c.comm_radius + 1e-9
        target_cells = self.target_cells
        occupied = np.zeros((self.batch, wp, hp), dtype=bool)
        occupied[self._batch_index[:, None], target_cells[..., 0] + pad, target_cells[..., 1] + pad] = True
        for rng, out in zip(self.sensor_rngs, self._noise):
            rng.random(out=out)
        hit = self._noise < np.where(occupied.reshape(-1)[self._copy_base + within], c.p_detect, c.p_false_alarm)
        detections_padded = np.zeros((self.batch, n, wp, hp), dtype=bool)
        detections_padded.reshape(-1)[(self._row_base + within)[hit]] = True
        detections = detections_padded[:, :, pad : pad + w, pad : pad + h]
        # 4. Information update and fusion.
        if c.exploration_reward == "refresh":
            refresh = rewards.refresh_reward(self.search_status, sensed, t, len(self.offsets), c.w_explore)
        increments = belief.log_odds_increment(detections, sensed, c.p_detect, c.p_false_alarm)
        fused = belief.fuse_log_odds(self.log_odds, increments, self.adjacency, c.decay)
        self.log_odds = np.minimum(np.maximum(fused, -belief.Q_MAX, out=fused), belief.Q_MAX, out=fused)
        self.search_status = belief.fuse_search_status(self.search_status, sensed, self.adjacency, t)
        self.uav_locations = belief.fuse_uav_locations(self.uav_positions, self.adjacency, self.shape)
        self.coverage[sensed.any(axis=1)] = t
        # 5. Metrics and rewards.
        uav_target = batched_distance(self.uav_positions, target_cells)
        self.target_observed_steps += metrics.observed_targets(uav_target, c.sensing_radius)
        track = rewards.tracking_reward(uav_target, c.sensing_radius, c.w_track, c.tracking_reward == "shared")
        exploration = rewards.local_exploration(self.search_status, t)
        if c.exploration_reward == "refresh":
            explore = refresh
        else:
            explore = rewards.exploration_reward(exploration, self.local_exploration, c.w_explore)
        self.local_exploration = exploration
        overlap = rewards.overlap_penalty(uav_uav, c.sensing_radius, c.w_overlap)
        self.rewards = track + explore - overlap
        self.masks = self.tables.mask_table[self.uav_positions[..., 0], self.uav_positions[..., 1]]

    def _move_targets(self) -> None:
        """``World._move_targets`` for every copy: draws per copy, arithmetic batched."""
        c = self.config
        if c.target_speed == 0:
            return
        size = self.tables.size
        if c.target_motion == "random_walk":
            heading = np.stack([rng.uniform(0.0, 2.0 * np.pi, c.n_targets) for rng in self.target_rngs])
            step = np.empty((*heading.shape, 2))  # (uniform has no out=; the draws are small)
            np.cos(heading, out=step[..., 0])
            np.sin(heading, out=step[..., 1])
            new = self.target_positions + c.target_speed * step
        else:
            delta = self.waypoints - self.target_positions
            dist = np.sqrt((delta**2).sum(axis=-1))
            arrive = dist <= c.target_speed
            scale = np.where(arrive, 1.0, c.target_speed / np.maximum(dist, 1e-12))
            new = self.target_positions + delta * scale[..., None]
            fresh = np.stack([rng.random((c.n_targets, 2)) for rng in self.target_rngs]) * size
            self.waypoints = np.where(arrive[..., None], fresh, self.waypoints)
        new = np.abs(new)
        new = np.where(new >= size, 2.0 * size - new, new)
        self.target_positions = np.minimum(new, np.nextafter(size, 0.0))

    # ------------------------------------------------------------------ views
    def observations(self) -> np.ndarray:
        """float32 ``(B, n, 3, L_o, L_o)``: every copy's windows (``World.observations``)."""
        c, tpl = self.config, self.tables
        cell = self.uav_positions[..., 0] * c.height + self.uav_positions[..., 1]  # (B, n)
        offset = (self._batch_index[:, None] * c.n_uavs + np.arange(c.n_uavs)[None, :]) * c.n_cells
        index = tpl.window_index[cell] + offset[..., None, None]
        inside = tpl.window_inside[cell]
        obs = np.empty((self.batch, c.n_uavs, observation_channels(c), c.obs_size, c.obs_size), dtype=np.float32)
        q = self.log_odds.reshape(-1)[index]
        obs[:, :, 0] = np.where(inside, 1.0 / (1.0 + np.exp(q)), 0.0)
        obs[:, :, 1] = np.where(inside, self.search_status.reshape(-1)[index] / float(max(self.t, 1)), 1.0)
        obs[:, :, 2] = np.where(inside, self.uav_locations.reshape(-1)[index], 0.0)
        if c.obs_summary:
            obs[:, :, 3] = block_means(belief.probability_from_log_odds(self.log_odds), c.obs_size)
            obs[:, :, 4] = block_means(self.search_status / float(max(self.t, 1)), c.obs_size)
        return obs

    def knowledge(self, b: int, observations: np.ndarray | None = None) -> TeamKnowledge:
        """What copy ``b``'s UAVs know (``World.knowledge``)."""
        return TeamKnowledge(
            config=self.config, t=self.t,
            observations=self.observations()[b] if observations is None else observations,
            action_masks=self.masks[b].copy(), own_cells=self.uav_positions[b].copy(),
            neighbours=self.adjacency[b].copy(), probability=belief.probability_from_log_odds(self.log_odds[b]),
            search_status=self.search_status[b].copy(), uav_locations=self.uav_locations[b].copy(),
        )

    def metrics(self, b: int) -> dict:
        return metrics.episode_metrics(self.target_observed_steps[b], self.coverage[b], self.t)
