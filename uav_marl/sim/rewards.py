"""Section 5.3's reward, one pure function per term, all UAVs at once (``docs/model.md``).

``r_i,t = r1 + r2 - r3``; distances are Euclidean in cells, compared with a tolerance of 1e-9.
Arrays may carry leading batch dimensions (many worlds at once): UAVs and targets are the last axes.
"""

from __future__ import annotations

import functools

import numpy as np

#: Tolerance of the distance comparisons (cells).
EPS = 1e-9


def tracking_reward(uav_target: np.ndarray, sensing_radius: float, weight: float, shared: bool = False) -> np.ndarray:
    """(35) ``r1_i = w1 * sum_{k: d_ik <= R_s} (1 + (R_s - d_ik) / R_s)``; ``uav_target`` is ``(n, V)``.

    ``shared`` (beyond the paper): each target's term is divided by the number of UAVs within
    ``R_s`` of it, so k UAVs stacked on one target share what one would earn."""
    rs = sensing_radius
    in_range = uav_target <= rs + EPS
    terms = np.where(in_range, 1.0 + (rs - uav_target) / rs, 0.0)
    if shared:
        terms = terms / np.maximum(in_range.sum(axis=-2, keepdims=True), 1)
    return weight * terms.sum(axis=-1)


def refresh_reward(search_status_before: np.ndarray, sensed: np.ndarray, t: int, disc_size: int,
                   weight: float) -> np.ndarray:
    """Beyond the paper: ``w2 * sum_{(x,y) in S_i,t} (t - E_i,t-1(x,y)) / t / |S|``, the mean
    staleness of the cells the UAV refreshes this step (its own map before the update; cells off the
    grid count 0). 1 per step for a disc never seen, 0 for one seen at the last step."""
    stale = np.where(sensed, (t - search_status_before) / float(t), 0.0)
    return weight * stale.sum(axis=(-2, -1)) / float(disc_size)


def coverage_reward(coverage_before: np.ndarray, sensed: np.ndarray, t: int, horizon: int, disc_size: int,
                    weight: float) -> np.ndarray:
    """Beyond the paper: the exploration rate (9) paid as it accrues. Each cell the team senses at
    step ``t`` raises ``sum F`` by ``t - F`` (``coverage_before``, the global last-covered step, ``(..., W,
    H)``); that gain, over ``T |S|``, is shared equally among the UAVs whose disc holds the cell
    (``sensed``, ``(..., n, W, H)``). Summed over UAVs and the episode it is ``w2 L_x L_y / |S|``
    times the final exploration rate, whatever the order of the visits."""
    count = sensed.sum(axis=-3)
    share = np.where(count > 0, (t - coverage_before) / np.maximum(count, 1), 0.0)
    return weight * (sensed * share[..., None, :, :]).sum(axis=(-2, -1)) / float(horizon * disc_size)


def local_exploration(search_status: np.ndarray, t: int) -> np.ndarray:
    """(37) ``beta_i,t = sum E_i,t / (t * L_x * L_y)`` for each UAV; ``search_status`` is ``(n, W, H)``."""
    *lead, w, h = search_status.shape
    return search_status.reshape(*lead, -1).sum(axis=-1) / float(t * w * h)


def exploration_reward(beta: np.ndarray, beta_before: np.ndarray, weight: float) -> np.ndarray:
    """(36) ``r2_i = w2 * (beta_i,t - beta_i,t-1)``."""
    return weight * (beta - beta_before)


@functools.lru_cache(maxsize=64)
def _off_diagonal(n: int) -> np.ndarray:
    mask = ~np.eye(n, dtype=bool)
    mask.flags.writeable = False
    return mask


def overlap_penalty(uav_uav: np.ndarray, sensing_radius: float, weight: float) -> np.ndarray:
    """(38) ``r3_i = w3 * sum_{j != i: d_ij <= 2 R_s} exp((2 R_s - d_ij) / (2 R_s))`` (a penalty);
    ``uav_uav`` is the ``(n, n)`` distance matrix. A UAV in the same cell counts with ``e^1``."""
    two_rs = 2 * sensing_radius
    close = (uav_uav <= two_rs + EPS) & _off_diagonal(uav_uav.shape[-1])
    return weight * np.where(close, np.exp((two_rs - uav_uav) / two_rs), 0.0).sum(axis=-1)
