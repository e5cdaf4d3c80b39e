"""What a UAV can read off its own maps, for all UAVs at once.

Every function takes ``TeamKnowledge`` (row ``i`` = UAV ``i``'s own knowledge) and returns arrays
with the UAV first; nothing here reads the simulator's ground truth.
"""

from __future__ import annotations

import numpy as np

from uav_marl.sim.grid import MOVES, disc_offsets
from uav_marl.sim.world import TeamKnowledge


def known_uavs(k: TeamKnowledge) -> tuple[np.ndarray, np.ndarray]:
    """Other UAVs each UAV knows of, from its location map ``L_i`` (its own cell excluded).

    Returns ``cells (n, M, 2)`` float and ``valid (n, M)`` bool, ``M`` the largest count.
    """
    n = k.n_uavs
    marks = k.uav_locations.astype(bool)
    marks[np.arange(n), k.own_cells[:, 0], k.own_cells[:, 1]] = False
    rows, xs, ys = np.nonzero(marks)
    counts = np.bincount(rows, minlength=n)
    m = max(int(counts.max()) if len(rows) else 0, 1)
    starts = np.cumsum(counts) - counts
    slot = np.arange(len(rows)) - starts[rows]
    cells = np.zeros((n, m, 2))
    valid = np.zeros((n, m), dtype=bool)
    cells[rows, slot, 0] = xs
    cells[rows, slot, 1] = ys
    valid[rows, slot] = True
    return cells, valid


def disc_around(centres: np.ndarray, radius: float, shape: tuple[int, int]):
    """Cells within ``radius`` of each centre: ``cells (..., K, 2)`` int (clipped) and ``inside``."""
    offsets = disc_offsets(radius)
    cells = centres[..., None, :] + offsets
    inside = (cells[..., 0] >= 0) & (cells[..., 0] < shape[0]) & (cells[..., 1] >= 0) & (cells[..., 1] < shape[1])
    clipped = np.stack([np.clip(cells[..., 0], 0, shape[0] - 1), np.clip(cells[..., 1], 0, shape[1] - 1)], -1)
    return clipped, inside


def gather(maps: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """``maps[i, cells[i, ..., 0], cells[i, ..., 1]]`` for every UAV ``i``."""
    n = maps.shape[0]
    rows = np.arange(n).reshape((n,) + (1,) * (cells.ndim - 2))
    return maps[rows, cells[..., 0], cells[..., 1]]


def believed_targets(k: TeamKnowledge, radius: float, p_min: float):
    """Cells within ``radius`` of each UAV that it believes hold a target (``P_i >= p_min``).

    Returns ``cells (n, K, 2)`` int and ``believed (n, K)`` bool.
    """
    cells, inside = disc_around(k.own_cells, radius, (k.config.width, k.config.height))
    believed = inside & (gather(k.probability, cells) >= p_min)
    return cells, believed


def candidate_cells(k: TeamKnowledge) -> np.ndarray:
    """The 9 cells each UAV can move to, ``(n, 9, 2)`` (off-grid ones masked by the action mask)."""
    return k.own_cells[:, None, :] + MOVES[None]


def unit_vectors(delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors along ``delta (..., 2)`` (zero where ``delta`` is zero) and the lengths."""
    dist = np.sqrt((delta**2).sum(axis=-1))
    return delta / np.maximum(dist, 1e-12)[..., None], dist
