"""Max-coverage planner: each UAV moves where its sensing disc will hold the most expected targets,
with the slack spent on refreshing stale cells (beyond the paper).

One planning step for the whole team (``plan_moves``), used by the heuristic ``planner-filter``
(each UAV on its own filtered belief, ``uav_marl.sim.belief.filter_step``) and by the privileged
references (``baselines.references``: the same planner on the true targets, or on what the discs
see). UAVs decide in index order; UAV ``i`` sees the cells that the earlier UAVs it knows of have
claimed (their discs' mass and staleness are taken off its maps), so one UAV may hold several
targets while the others go elsewhere. For each of its 9 moves to cell ``c`` the score is::

    V(c) + w_future * max_z gamma^{d(c, z)} V(z),    V = disc sums of (mass + w * staleness / |disc|)

with ``d`` the number of moves (Chebyshev distance), ``mass`` the expected number of targets per
cell at the next step (the belief pushed through the targets' one-step motion) and ``staleness``
``(t + 1 - E) / (t + 1)`` (1 for a cell never sensed). The staleness weight
``w = w_explore + w_finish ((t + 1) / T)^finish_power`` grows towards the episode's end: the exploration rate (9)
counts each cell's *last* sensing only, so a refresh late in the episode is the one that stays.
Array code over the grid; the loop is over UAVs (their claims are sequential), as in
``baselines.greedy``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from baselines.base import Controller
from baselines.perception import known_uavs
from uav_marl.sim.belief import motion_kernel, predict_probability
from uav_marl.sim.grid import MOVES, disc_offsets
from uav_marl.sim.world import TeamKnowledge


@dataclass(frozen=True)
class PlannerParams:
    """Attributes:
        gamma: discount per move of the value of a disc centred farther away (0: only the 9 moves).
        w_future: weight of the best discounted disc value seen from the moved-to cell.
        w_explore: weight of a disc's mean staleness, in expected targets (1: a whole stale disc is
            worth one target).
        w_finish: added to ``w_explore`` times ``((t + 1) / T)^finish_power``, the share of the
            episode taken (the exploration rate counts the last refresh of each cell).
        finish_power: how late in the episode ``w_finish`` comes in (1: linearly).
        belief: the target-probability map read: ``"filter"`` (the filtered belief; the scenario
            must keep one, ``belief_filter``) or ``"paper"`` (the paper's ``P_i``).
        noise: scale of the random tie-breaking added to the scores.
    """

    gamma: float = 0.8
    w_future: float = 0.5
    w_explore: float = 0.3
    w_finish: float = 0.0
    finish_power: float = 1.0
    belief: str = "filter"
    noise: float = 1e-6

    def __post_init__(self):
        if not 0 <= self.gamma < 1:
            raise ValueError(f"planner: gamma must be in [0, 1), got {self.gamma!r}")
        for name in ("w_future", "w_explore", "w_finish", "noise"):
            if getattr(self, name) < 0:
                raise ValueError(f"planner: {name} must be >= 0, got {getattr(self, name)!r}")
        if self.finish_power <= 0:
            raise ValueError(f"planner: finish_power must be > 0, got {self.finish_power!r}")
        if self.belief not in ("filter", "paper"):
            raise ValueError(f"planner: belief must be 'filter' or 'paper', got {self.belief!r}")


def disc_sums(maps: np.ndarray, radius: float) -> np.ndarray:
    """``(..., W, H)``: the sum of ``maps`` over the sensing disc centred at each cell (cells off
    the grid count 0). One shifted add per disc offset."""
    offsets = disc_offsets(radius)
    r = int(np.abs(offsets).max())
    w, h = maps.shape[-2:]
    padded = np.zeros((*maps.shape[:-2], w + 2 * r, h + 2 * r))
    padded[..., r : r + w, r : r + h] = maps
    out = np.zeros(maps.shape)
    for dx, dy in offsets:
        out += padded[..., r + dx : r + dx + w, r + dy : r + dy + h]
    return out


def disc_cover(cells: np.ndarray, radius: float, shape: tuple[int, int]) -> np.ndarray:
    """bool ``(W, H)``: the cells within ``radius`` of any of ``cells`` ``(M, 2)``."""
    out = np.zeros(shape, dtype=bool)
    if len(cells):
        pts = np.asarray(cells, dtype=np.int64)[:, None, :] + disc_offsets(radius)[None]
        pts = pts.reshape(-1, 2)
        ok = (pts[:, 0] >= 0) & (pts[:, 0] < shape[0]) & (pts[:, 1] >= 0) & (pts[:, 1] < shape[1])
        out[pts[ok, 0], pts[ok, 1]] = True
    return out


def plan_moves(mass: np.ndarray, staleness: np.ndarray, own_cells: np.ndarray, masks: np.ndarray,
               shares: np.ndarray, fixed: list[np.ndarray], radius: float, params: PlannerParams,
               rng: np.random.Generator, clock: float = 0.0, given: np.ndarray | None = None) -> np.ndarray:
    """One action per UAV.

    Args:
        mass: ``(n, W, H)`` each UAV's expected targets per cell at the next step.
        staleness: ``(n, W, H)`` each UAV's staleness in [0, 1].
        own_cells: ``(n, 2)``; masks: ``(n, 9)`` int8 action masks.
        shares: ``(n, n)`` bool, ``shares[i, j]``: UAV ``i`` sees the claim of an earlier UAV ``j``.
        fixed: per UAV, the cells ``(M, 2)`` of UAVs it knows of but does not coordinate with (their
            discs are taken as covered where they are).
        clock: ``(t + 1) / T``, the share of the episode the move completes (``w_finish``).
        given: ``(n,)`` the moves the UAVs made, claimed instead of the planner's own choices (so UAV
            ``i``'s answer reads the given moves of the UAVs before it; ``Controller.predict_given``).
    """
    n, w, h = mass.shape
    area = float(len(disc_offsets(radius)))
    xs, ys = np.meshgrid(np.arange(w), np.arange(h), indexing="ij")
    claims = np.zeros((n, 2), dtype=np.int64)
    actions = np.zeros(n, dtype=np.int64)
    on_grid = masks.astype(bool)
    weight = (params.w_explore + params.w_finish * clock ** params.finish_power) / area
    for i in range(n):
        earlier = np.flatnonzero(shares[i, :i])
        cells = np.concatenate([claims[earlier], np.asarray(fixed[i], dtype=np.int64).reshape(-1, 2)])
        free = ~disc_cover(cells, radius, (w, h))
        value = disc_sums((mass[i] + weight * staleness[i]) * free, radius)
        cand = own_cells[i][None, :] + MOVES  # (9, 2)
        safe = np.where(on_grid[i][:, None], cand, own_cells[i][None, :])
        score = value[safe[:, 0], safe[:, 1]]
        if params.w_future > 0 and params.gamma > 0:
            d = np.maximum(np.abs(xs[None] - safe[:, 0, None, None]), np.abs(ys[None] - safe[:, 1, None, None]))
            score = score + params.w_future * (params.gamma ** d * value[None]).reshape(9, -1).max(axis=1)
        score = score + params.noise * rng.random(9)
        score = np.where(on_grid[i], score, -np.inf)
        actions[i] = int(np.argmax(score))
        claims[i] = safe[actions[i] if given is None else given[i]]
    return actions


def next_step_mass(prob: np.ndarray, speed: float) -> np.ndarray:
    """A belief ``(..., W, H)`` pushed through the targets' one-step motion (``motion_kernel``): the
    expected targets per cell when the UAVs' next move is scored."""
    return predict_probability(prob, motion_kernel(speed))


class PlannerController(Controller):
    """The max-coverage planner on each UAV's own belief (decentralised): a UAV sees the claims of
    the lower-index UAVs it exchanged maps with this step, and takes the other UAVs its location map
    shows as staying where they are."""

    name = "planner"
    Params = PlannerParams
    decides_in_order = True

    def act(self, knowledge: TeamKnowledge, deterministic: bool, given: np.ndarray | None = None) -> np.ndarray:
        k, c = knowledge, knowledge.config
        mass = next_step_mass(k.probability, c.target_speed)  # the belief chosen (Controller.predict)
        staleness = (k.t + 1 - k.search_status) / float(k.t + 1)
        others, known = known_uavs(k)
        fixed = []
        for i in range(k.n_uavs):
            cells = others[i][known[i]].astype(np.int64)
            linked = k.own_cells[:i][k.neighbours[i, :i]]  # earlier linked UAVs: their claims replace their cells
            keep = ~(cells[:, None, :] == linked[None]).all(-1).any(-1) if len(linked) else np.ones(len(cells), bool)
            fixed.append(cells[keep])
        return plan_moves(mass, staleness, k.own_cells, k.action_masks, k.neighbours, fixed, c.sensing_radius,
                          self.params, self.rng, clock=(k.t + 1) / c.max_steps, given=given)
