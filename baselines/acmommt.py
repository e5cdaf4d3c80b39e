"""A-CMOMMT (Parker 2002): attraction to believed targets, repulsion from known UAVs.

Reconstruction after ``docs/baselines.md``: the shapes of ``f`` and ``g`` and the low weight of
targets already watched by another UAV are Parker's; the grid distances are this suite's defaults.
Without a believed target and with a negligible resultant, a UAV heads for a random waypoint drawn
from its own generator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from baselines.base import Controller, best_available_direction
from baselines.perception import believed_targets, known_uavs, unit_vectors
from uav_marl.sim.world import TeamKnowledge


@dataclass(frozen=True)
class ACMOMMTParams:
    """Distances are in units of the sensing radius ``R_s`` (``do4 = R_s + do4_extra``).

    Attributes:
        p_min: a cell with ``P_i >= p_min`` is a believed target.
        do1: ``f`` pushes away closer than ``do1 * R_s`` (0: no push off a target's own cell).
        do2: ``f`` rises from 0 to 1 between ``do1 * R_s`` and ``do2 * R_s``.
        do3: ``f = 1`` up to ``do3 * R_s`` (the preferred band ends at the sensing radius).
        do4_extra: ``f`` falls to 0 at ``do3 * R_s + do4_extra`` cells.
        dr1: ``g = -1`` closer than ``dr1 * R_s``.
        dr2: ``g`` rises to 0 at ``min(dr2 * R_s, R_c)`` (``R_c = 0``: ``dr2 * R_s``).
        w_low: weight of a target another known UAV already sees.
        epsilon: a resultant shorter than this counts as none (waypoint mode).
        patience: steps without getting closer before a waypoint is redrawn.
        belief: the target-probability map read: ``"paper"`` (``P_i``) or ``"filter"`` (the filtered
            belief, ``belief_filter``; the variant ``acmommt-filter``).
    """

    p_min: float = 0.7
    do1: float = 0.0
    do2: float = 0.5
    do3: float = 1.0
    do4_extra: float = 1.5
    dr1: float = 1.0
    dr2: float = 2.0
    w_low: float = 0.25
    epsilon: float = 1e-3
    patience: int = 5
    belief: str = "paper"

    def __post_init__(self):
        if not 0 <= self.do1 <= self.do2 <= self.do3:
            raise ValueError("acmommt: need 0 <= do1 <= do2 <= do3")
        if self.do4_extra <= 0 or self.dr1 < 0 or self.dr2 <= self.dr1:
            raise ValueError("acmommt: need do4_extra > 0 and 0 <= dr1 < dr2")
        if not 0 <= self.p_min <= 1 or not 0 <= self.w_low <= 1:
            raise ValueError("acmommt: p_min and w_low must be in [0, 1]")
        if self.patience < 1:
            raise ValueError("acmommt: patience must be >= 1")
        if self.belief not in ("paper", "filter"):
            raise ValueError(f"acmommt: belief must be 'paper' or 'filter', got {self.belief!r}")


def target_attraction(d: np.ndarray, do1: float, do2: float, do3: float, do4: float) -> np.ndarray:
    """Parker's ``f(d)``: negative (away) below ``do1``, rising to 1 at ``do2``, 1 to ``do3``, 0 at ``do4``."""
    f = np.zeros_like(d, dtype=np.float64)
    if do1 > 0:
        f = np.where(d <= do1, -1.0 + d / do1, f)
    rising = (d > do1) & (d <= do2)
    f = np.where(rising, (d - do1) / max(do2 - do1, 1e-12), f)
    f = np.where((d > do2) & (d <= do3), 1.0, f)
    f = np.where((d > do3) & (d <= do4), 1.0 - (d - do3) / (do4 - do3), f)
    return f


def uav_repulsion(d: np.ndarray, dr1: float, dr2: float) -> np.ndarray:
    """Parker's ``g(d)``: -1 below ``dr1``, rising to 0 at ``dr2``, 0 beyond."""
    g = np.where(d <= dr1, -1.0, 0.0)
    return np.where((d > dr1) & (d <= dr2), -1.0 + (d - dr1) / (dr2 - dr1), g)


def acmommt_force(k: TeamKnowledge, p: ACMOMMTParams) -> tuple[np.ndarray, np.ndarray]:
    """The resultant ``F (n, 2)`` of every UAV, and whether it believes any target in range."""
    rs, rc = k.config.sensing_radius, k.config.comm_radius
    do1, do2, do3 = p.do1 * rs, p.do2 * rs, p.do3 * rs
    do4 = do3 + p.do4_extra
    dr1 = p.dr1 * rs
    dr2 = p.dr2 * rs if rc == 0 else min(p.dr2 * rs, rc)
    dr2 = max(dr2, dr1 + 1e-6)
    own = k.own_cells.astype(np.float64)

    cells, believed = believed_targets(k, do4, p.p_min)  # (n, K, 2), (n, K)
    to_target, d_target = unit_vectors(cells - own[:, None, :])
    others, known = known_uavs(k)  # (n, M, 2), (n, M)
    # Low weight for a target that another known UAV is within R_s of.
    d_other = np.sqrt(((cells[:, :, None, :] - others[:, None, :, :]) ** 2).sum(-1))  # (n, K, M)
    watched = ((d_other <= rs + 1e-9) & known[:, None, :]).any(axis=2)
    weight = np.where(watched, p.w_low, 1.0) * believed
    f = target_attraction(d_target, do1, do2, do3, do4) * weight
    force = (f[..., None] * to_target).sum(axis=1)

    to_uav, d_uav = unit_vectors(others - own[:, None, :])
    g = uav_repulsion(d_uav, dr1, dr2) * known
    force += (g[..., None] * to_uav).sum(axis=1)
    return force, believed.any(axis=1)


class WaypointWalker:
    """Random waypoints per UAV from the controller's generator (redrawn on arrival or stall)."""

    def __init__(self, rng: np.random.Generator, n: int, shape: tuple[int, int], patience: int):
        self.rng, self.shape, self.patience = rng, shape, patience
        self.points = self._draw(n)
        self.best = np.full(n, np.inf)
        self.stalled = np.zeros(n, dtype=np.int64)

    def _draw(self, n: int) -> np.ndarray:
        return np.stack([self.rng.integers(0, self.shape[0], n), self.rng.integers(0, self.shape[1], n)], 1)

    def force(self, own: np.ndarray, active: np.ndarray) -> np.ndarray:
        """Unit vectors toward the waypoints of the ``active`` UAVs (zero for the others)."""
        dist = np.abs(self.points - own).max(axis=1)
        progress = dist < self.best
        self.stalled = np.where(progress, 0, self.stalled + 1)
        self.best = np.minimum(self.best, dist)
        redraw = active & ((dist == 0) | (self.stalled >= self.patience))
        if redraw.any():
            self.points[redraw] = self._draw(int(redraw.sum()))
            self.best[redraw] = np.abs(self.points[redraw] - own[redraw]).max(axis=1)
            self.stalled[redraw] = 0
        unit, _ = unit_vectors((self.points - own).astype(np.float64))
        return unit * active[:, None]


class ACMOMMTController(Controller):
    name = "acmommt"
    Params = ACMOMMTParams

    def reset(self, config, seed=None):
        super().reset(config, seed)
        self.walker = WaypointWalker(self.rng, config.n_uavs, (config.width, config.height), self.params.patience)

    def act(self, knowledge: TeamKnowledge, deterministic: bool) -> np.ndarray:
        force, sees = acmommt_force(knowledge, self.params)
        idle = ~sees & (np.linalg.norm(force, axis=1) < self.params.epsilon)
        force = force + self.walker.force(knowledge.own_cells, idle)
        return best_available_direction(force, knowledge.action_masks)
