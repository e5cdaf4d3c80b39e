"""Privileged references: what is possible on a scenario, not contenders (beyond the paper).

A reference reads the simulator's ground truth, which no heuristic or learned method may: the one
rollout (``uav_marl.sim.rollout``) hands a predictor whose class says ``privileged = True`` the episode's
``WorldCopy`` instead of the team's ``TeamKnowledge``, and only methods of the registry's kind
``reference`` may be such a class (``uav_marl.methods.registry``). References are never teachers
(``TrainParams.teacher`` takes heuristics only). Four of them:

- ``ref-truth``: the max-coverage planner (``baselines.planner``) on the true targets (each one's
  next-cell distribution from its exact position), all UAVs coordinated, staleness from the global
  coverage ``F``;
- ``ref-indisc``: the same planner knowing only the targets inside the UAVs' discs, read with
  perfect detection, remembered for ``memory`` steps (10 as registered; pushed through the targets'
  motion and cleared where a disc looks again);
- ``ref-indisc-m0``: the same with no memory (only what the discs hold now);
- ``ref-bound``: the per-step upper bound of the observation rate (``coverage_bound``). Its UAVs
  stay; its row's observation rate is the bound, its other metrics are not defined (empty).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from baselines.base import Controller
from baselines.planner import PlannerParams, next_step_mass, plan_moves
from uav_marl.sim.belief import motion_kernel, predict_probability
from uav_marl.sim.grid import disc_offsets
from uav_marl.sim.metrics import DIAGNOSTICS, EXPLORATION_RATE, OBSERVATION_RATE, OBSERVATION_RATE_STD, RETURNS
from uav_marl.sim.world import WorldCopy


class Reference(Controller):
    """Base class of the privileged references: ``predict(world_copy)`` answers one action per UAV
    (SB3's signature, the truth as its observation; ``act(world, deterministic)``); ``after_step``
    and ``result`` let a reference keep its own per-episode account (``ref-bound``)."""

    privileged: ClassVar[bool] = True
    name: ClassVar[str] = "reference"

    def predict(self, observation: WorldCopy, state=None, episode_start=None, deterministic: bool = False):
        if not isinstance(observation, WorldCopy):
            raise TypeError(f"{self.name} is a privileged reference: its observation is the episode's WorldCopy "
                            f"(the rollout hands it), got {type(observation).__name__}")
        if self.config is None or observation.config != self.config:
            self.reset(observation.config)
        return self.safe_actions(self.act(observation, deterministic), observation.masks), state

    def after_step(self, world: WorldCopy) -> None:
        """Called by the rollout after every step with the episode's copy."""

    def result(self, row: dict[str, Any]) -> dict[str, Any]:
        """The episode's row as this reference reports it (default: as the rollout measured it)."""
        return row


def true_next_mass(world: WorldCopy, samples: int = 64) -> np.ndarray:
    """``(W, H)`` the expected number of targets per cell after the targets' next move, from their
    exact positions: a random walk's headings sampled evenly (reflected at the borders as the world
    does), a waypoint target's one deterministic move."""
    c = world.config
    size = np.array([c.width, c.height], dtype=np.float64)
    pos = world.target_positions
    if c.target_speed == 0:
        nxt = pos[:, None, :]
    elif c.target_motion == "random_walk":
        heading = (np.arange(samples) + 0.5) * (2 * np.pi / samples)
        nxt = pos[:, None, :] + c.target_speed * np.stack([np.cos(heading), np.sin(heading)], -1)[None]
    else:
        delta = world.waypoints - pos
        dist = np.sqrt((delta ** 2).sum(-1))
        scale = np.where(dist <= c.target_speed, 1.0, c.target_speed / np.maximum(dist, 1e-12))
        nxt = (pos + delta * scale[:, None])[:, None, :]
    nxt = np.abs(nxt)
    nxt = np.where(nxt >= size, 2 * size - nxt, nxt)
    cells = np.minimum(np.floor(nxt).astype(np.int64), (size - 1).astype(np.int64))
    mass = np.zeros((c.width, c.height))
    np.add.at(mass, (cells[..., 0].ravel(), cells[..., 1].ravel()), 1.0 / cells.shape[1])
    return mass


def team_sensed(world: WorldCopy) -> np.ndarray:
    """bool ``(W, H)``: the cells inside some UAV's disc now."""
    c = world.config
    pts = (world.uav_positions[:, None, :] + disc_offsets(c.sensing_radius)[None]).reshape(-1, 2)
    ok = (pts[:, 0] >= 0) & (pts[:, 0] < c.width) & (pts[:, 1] >= 0) & (pts[:, 1] < c.height)
    out = np.zeros((c.width, c.height), dtype=bool)
    out[pts[ok, 0], pts[ok, 1]] = True
    return out


class _TeamPlanner(Reference):
    """The planner with every UAV coordinated (each sees every earlier claim) on one team mass map."""

    Params = PlannerParams

    def mass(self, world: WorldCopy) -> np.ndarray:
        raise NotImplementedError

    def act(self, world: WorldCopy, deterministic: bool = True) -> np.ndarray:
        c, n = world.config, world.config.n_uavs
        mass = np.broadcast_to(self.mass(world), (n, c.width, c.height))
        staleness = np.broadcast_to((world.t + 1 - world.coverage) / float(world.t + 1), mass.shape)
        shares = np.ones((n, n), dtype=bool)
        fixed = [np.zeros((0, 2), dtype=np.int64)] * n
        return plan_moves(mass, staleness, world.uav_positions, world.masks, shares, fixed, c.sensing_radius,
                          self.params, self.rng, clock=(world.t + 1) / c.max_steps)


class TruthPlanner(_TeamPlanner):
    """``ref-truth``: the planner on the true targets."""

    name = "ref-truth"

    def mass(self, world: WorldCopy) -> np.ndarray:
        return true_next_mass(world)


@dataclass(frozen=True)
class InDiscParams(PlannerParams):
    """``PlannerParams`` and ``memory``: steps a target seen in a disc is remembered (0: only what
    the discs hold now)."""

    memory: int = 0

    def __post_init__(self):
        super().__post_init__()
        if self.memory < 0:
            raise ValueError(f"ref-indisc: memory must be >= 0, got {self.memory!r}")


class InDiscPlanner(_TeamPlanner):
    """``ref-indisc``: the planner knowing the targets inside the UAVs' discs (perfect detection),
    each sighting remembered for ``memory`` steps."""

    name = "ref-indisc"
    Params = InDiscParams

    def reset(self, config, seed=None):
        super().reset(config, seed)
        self.sightings: list[np.ndarray] = []  # newest last, each pushed through the motion since

    def mass(self, world: WorldCopy) -> np.ndarray:
        c = world.config
        seen = team_sensed(world)
        if world.t == 0:
            self.sightings = []
        kernel = motion_kernel(c.target_speed)
        self.sightings = [predict_probability(m, kernel) * ~seen for m in self.sightings]
        now = np.zeros((c.width, c.height))
        cells = world.target_cells
        inside = seen[cells[:, 0], cells[:, 1]]
        np.add.at(now, (cells[inside, 0], cells[inside, 1]), 1.0)
        self.sightings = (self.sightings + [now])[-(self.params.memory + 1):]
        belief = np.minimum(np.sum(self.sightings, axis=0), 1.0)
        return next_step_mass(belief, c.target_speed)


# ---------------------------------------------------------------------------------- the bound
def reachable(start: np.ndarray, t: int, shape: tuple[int, int]) -> np.ndarray:
    """bool ``(n, W, H)``: the cells each UAV can be in after ``t`` moves from ``start`` (``(n, 2)``;
    8-connected moves, so Chebyshev distance at most ``t``)."""
    xs, ys = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
    d = np.maximum(np.abs(xs[None] - start[:, 0, None, None]), np.abs(ys[None] - start[:, 1, None, None]))
    return d <= t


def coverage_bound(reach: np.ndarray, target_cells: np.ndarray, radius: float) -> int:
    """The most targets that ``n`` discs of ``radius`` can hold at once, disc ``u`` centred on a cell
    of ``reach[u]`` (``(n, W, H)`` bool), a target held when a centre is within ``radius`` of its cell
    (the metrics' rule). Exact: UAVs with the same reachable cells are one group; each group's
    distinct maximal target sets; a greedy lower bound against an upper bound; when they differ, an
    integer programme (HiGHS through ``scipy.optimize.milp``)."""
    n, w, h = reach.shape
    v = len(target_cells)
    if v == 0 or n == 0:
        return 0
    xs, ys = np.meshgrid(np.arange(w), np.arange(h), indexing="ij")
    d2 = (xs[..., None] - target_cells[:, 0]) ** 2 + (ys[..., None] - target_cells[:, 1]) ** 2  # (W, H, V)
    covers = (d2 <= radius * radius + 1e-9).reshape(-1, v)  # (cells, V)
    useful = covers.any(axis=1)
    by_reach: dict[bytes, list] = {}  # UAVs with the same reachable cells: one group
    for row in reach.reshape(n, -1) & useful:
        by_reach.setdefault(np.packbits(row).tobytes(), [row, 0])[1] += 1
    counts = np.array([k for _, k in by_reach.values()])
    families = []
    for cells, _ in by_reach.values():
        rows = _distinct_rows(covers[cells])
        size = rows.sum(1)
        # drop a set contained in a larger one (the maximal sets are enough for a maximum)
        sub = (rows[:, None, :] <= rows[None, :, :]).all(-1) & (size[:, None] < size[None, :])
        families.append(rows[~sub.any(axis=1)])
    reachable_targets = np.zeros(v, dtype=bool)
    for f in families:
        reachable_targets |= f.any(axis=0)
    upper = min(int(reachable_targets.sum()),
                sum(int(k) * (int(f.sum(1).max()) if len(f) else 0) for f, k in zip(families, counts)))
    covered = np.zeros(v, dtype=bool)  # greedy: each UAV in turn takes the set adding most
    for f, k in zip(families, counts):
        for _ in range(int(k) if len(f) else 0):
            covered |= f[int(np.argmax((f & ~covered).sum(1)))]
    lower = int(covered.sum())
    if lower >= upper:
        return lower
    return _milp_cover(families, counts, v, lower)


def _distinct_rows(rows: np.ndarray) -> np.ndarray:
    """The distinct rows of a bool matrix (``np.unique(axis=0)``, through one integer key per row
    when they fit in 64 bits)."""
    if rows.shape[1] > 64 or len(rows) == 0:
        return np.unique(rows, axis=0) if len(rows) else rows
    keys = rows.astype(np.uint64) @ (np.uint64(1) << np.arange(rows.shape[1], dtype=np.uint64))
    _, first = np.unique(keys, return_index=True)
    return rows[first]


def _milp_cover(families: list[np.ndarray], counts: np.ndarray, v: int, lower: int) -> int:
    """The maximum coverage programme: ``z`` (how many UAVs of a group take each of its sets, an
    integer) and ``y`` (target held, in [0, 1]); maximise ``sum y`` with ``y_v <= sum of the z whose
    set holds v`` and each group's ``z`` summing to at most its UAVs."""
    from scipy.optimize import Bounds, LinearConstraint, milp

    sizes = [len(f) for f in families]
    nz = sum(sizes)
    cost = np.concatenate([np.zeros(nz), -np.ones(v)])
    per_group = np.zeros((len(families), nz + v))
    start = 0
    for g, size in enumerate(sizes):
        per_group[g, start:start + size] = 1.0
        start += size
    sets = np.concatenate([f for f in families if len(f)]).astype(np.float64)  # (nz, V)
    link = np.concatenate([-sets.T, np.eye(v)], axis=1)  # y_v - sum_{sets holding v} z <= 0
    constraints = [LinearConstraint(per_group, 0, np.asarray(counts, dtype=np.float64)),
                   LinearConstraint(link, -np.inf, 0)]
    upper = np.concatenate([np.repeat(np.asarray(counts, dtype=np.float64), sizes), np.ones(v)])
    integrality = np.concatenate([np.ones(nz), np.zeros(v)])
    res = milp(cost, constraints=constraints, integrality=integrality, bounds=Bounds(0, upper))
    if res.status != 0:
        raise RuntimeError(f"ref-bound: the coverage programme did not solve: {res.message}")
    return max(lower, int(round(-res.fun)))


class CoverageBound(Reference):
    """``ref-bound``: at each step the best placement of the discs, each UAV anywhere within ``t``
    moves of its start, on the true targets; the row's observation rate is its mean over steps and
    targets. It assumes the UAVs may jump between placements from one step to the next (only the
    distance from the start binds), so no controller can reach it. Its UAVs stay where they start."""

    name = "ref-bound"

    def reset(self, config, seed=None):
        super().reset(config, seed)
        self.start: np.ndarray | None = None
        self.held = 0

    def act(self, world: WorldCopy, deterministic: bool = True) -> np.ndarray:
        if self.start is None or world.t == 0:
            self.start, self.held = world.uav_positions.copy(), 0
        return np.zeros(world.config.n_uavs, dtype=np.int64)

    def after_step(self, world: WorldCopy) -> None:
        c = world.config
        reach = reachable(self.start, world.t, (c.width, c.height))
        self.held += coverage_bound(reach, world.target_cells, c.sensing_radius)

    def result(self, row: dict[str, Any]) -> dict[str, Any]:
        steps, v = max(row["steps"], 1), self.config.n_targets
        undefined = dict.fromkeys((EXPLORATION_RATE, OBSERVATION_RATE_STD, *RETURNS, *DIAGNOSTICS), float("nan"))
        return {**row, **undefined, OBSERVATION_RATE: self.held / (steps * v)}
