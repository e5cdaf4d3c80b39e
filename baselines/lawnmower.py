"""Lawnmower: one strip per UAV, swept boustrophedon; believed targets tracked by A-CMOMMT.

The grid is cut along x into one strip per UAV (UAV ``i`` takes the ``i``-th; a priori knowledge,
no communication needed). Lanes run along y, ``lane_spacing * (2 R_s + 1)`` cells apart, the first
``R_s`` cells in from the strip's edge; the UAV walks its lanes' end points in order, cyclically.
With a believed target in view it follows it by the A-CMOMMT rule and resumes the sweep (toward its
current waypoint) when the target is lost, or after ``track_steps`` steps of tracking: targets are
slower than UAVs, so a target once found is never lost and a follow-until-lost sweeper stops
sweeping (measured: exploration rate below Random's). After such a break the UAV tracks again only
once it has reached its next waypoint.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from baselines.acmommt import ACMOMMTParams, acmommt_force
from baselines.base import Controller, best_available_direction
from baselines.perception import believed_targets


@dataclass(frozen=True)
class LawnmowerParams:
    """Attributes:
        lane_spacing: distance between lanes in units of ``2 R_s + 1`` (1 = discs just touch).
        track: follow believed targets (False: a pure sweep).
        p_min: believed-target threshold.
        track_steps: longest run of consecutive tracking steps; then the UAV goes on to its next
            waypoint before it tracks again (0 = follow until lost).
    """

    lane_spacing: float = 1.0
    track: bool = True
    p_min: float = 0.7
    track_steps: int = 10

    def __post_init__(self):
        if self.lane_spacing <= 0:
            raise ValueError("lawnmower: lane_spacing must be > 0")
        if self.track_steps < 0:
            raise ValueError("lawnmower: track_steps must be >= 0")
        if not 0 <= self.p_min <= 1:
            raise ValueError("lawnmower: p_min must be in [0, 1]")


def sweep_waypoints(x0: int, x1: int, height: int, rs: float, spacing: float) -> np.ndarray:
    """Boustrophedon end points over columns ``[x0, x1)``: lanes along y, ``(P, 2)`` int."""
    inset = int(np.floor(rs))
    step = max(1, int(round(spacing * (2 * rs + 1))))
    lo, hi = min(x0 + inset, x1 - 1), max(x1 - 1 - inset, x0)
    lanes = list(range(lo, hi + 1, step)) if hi >= lo else [(x0 + x1 - 1) // 2]
    if lanes[-1] < hi:
        lanes.append(hi)
    y_lo, y_hi = min(inset, height - 1), max(height - 1 - inset, 0)
    points = []
    for j, x in enumerate(lanes):
        ends = (y_lo, y_hi) if j % 2 == 0 else (y_hi, y_lo)
        points += [(x, ends[0]), (x, ends[1])]
    return np.array(points, dtype=np.int64)


class LawnmowerController(Controller):
    name = "lawnmower"
    Params = LawnmowerParams

    def reset(self, config, seed=None):
        super().reset(config, seed)
        n, w = config.n_uavs, config.width
        bounds = [(int(i * w // n), max(int((i + 1) * w // n), int(i * w // n) + 1)) for i in range(n)]
        self.routes = [
            sweep_waypoints(min(x0, w - 1), min(x1, w), config.height, config.sensing_radius, self.params.lane_spacing)
            for x0, x1 in bounds
        ]
        self.longest = max(len(r) for r in self.routes)
        # Routes padded to one array (n, P, 2) by repeating them cyclically.
        self.route_array = np.stack([np.resize(r, (self.longest, 2)) for r in self.routes])
        self.route_len = np.array([len(r) for r in self.routes])
        self.index = np.zeros(n, dtype=np.int64)
        self.tracked_for = np.zeros(n, dtype=np.int64)  # consecutive tracking steps
        self.sweep_only = np.zeros(n, dtype=bool)  # tracked long enough: sweep to next waypoint
        self.track = ACMOMMTParams(p_min=self.params.p_min)

    def act(self, knowledge, deterministic):
        k = knowledge
        own = k.own_cells
        rows = np.arange(k.n_uavs)
        target = self.route_array[rows, self.index]
        arrived = (target == own).all(axis=1)
        self.sweep_only &= ~arrived
        self.index = np.where(arrived, (self.index + 1) % self.route_len, self.index)
        target = self.route_array[rows, self.index]
        actions = best_available_direction((target - own).astype(np.float64), k.action_masks)
        if self.params.track:
            _, in_view = believed_targets(k, k.config.sensing_radius, self.params.p_min)
            tracking = in_view.any(axis=1) & ~self.sweep_only
            if tracking.any():
                force, _ = acmommt_force(k, self.track)
                actions = np.where(tracking, best_available_direction(force, k.action_masks), actions)
            self.tracked_for = np.where(tracking, self.tracked_for + 1, 0)
            if self.params.track_steps > 0:
                tired = self.tracked_for >= self.params.track_steps
                self.sweep_only |= tired
                self.tracked_for[tired] = 0
        return actions
