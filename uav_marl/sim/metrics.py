"""Section 3.2's metrics, from the true positions, as pure functions; their names, defined once.

Every table, curve and objective of the suite reads these names: ``env.metrics()``, the harness's
rows, the learning curves, the tuning objectives and the plots.
"""

from __future__ import annotations

import numpy as np

#: The paper's metrics (per episode), in the order tables show them.
OBSERVATION_RATE = "observation_rate"  # alpha-bar, (7)-(8)
EXPLORATION_RATE = "exploration_rate"  # beta, (9)
OBSERVATION_RATE_STD = "observation_rate_std"  # Table 4: std over targets of alpha_k
PAPER_METRICS = (OBSERVATION_RATE, EXPLORATION_RATE, OBSERVATION_RATE_STD)
#: Beyond the paper: how a team spreads (lockstep, stacking on targets).
DIAGNOSTICS = ("colocated_fraction", "distinct_cells", "uavs_per_observed_target")
#: Mean undiscounted return per UAV and of the team.
RETURNS = ("mean_uav_return", "team_return")
LABELS = {
    OBSERVATION_RATE: "average observation rate",
    EXPLORATION_RATE: "average exploration rate",
    OBSERVATION_RATE_STD: "std of per-target observation rate",
    "mean_uav_return": "episode reward per UAV",
    "episode_reward": "episode reward per UAV",
    "colocated_fraction": "fraction of steps with UAVs sharing a cell",
    "distinct_cells": "distinct UAV cells",
    "uavs_per_observed_target": "UAVs per observed target",
}


def observed_targets(uav_target: np.ndarray, sensing_radius: float, eps: float = 1e-9) -> np.ndarray:
    """(7) ``O_k,t``: some UAV is within ``R_s`` of target ``k``; ``uav_target`` is ``(..., n, V)``."""
    return (uav_target <= sensing_radius + eps).any(axis=-2)


def target_observation_rates(observed_steps: np.ndarray, t: int) -> np.ndarray:
    """(8) ``alpha_k = (1/t) sum_t O_k,t`` over the ``t`` steps taken (0 at ``t = 0``)."""
    return observed_steps / float(max(t, 1))


def exploration_rate(coverage: np.ndarray, t: int) -> float:
    """(9) ``beta = sum F / (t * L_x * L_y)``, ``F`` the last step each cell was covered ``(W, H)``."""
    return float(coverage.sum() / (max(t, 1) * coverage.size))


def episode_metrics(observed_steps: np.ndarray, coverage: np.ndarray, t: int) -> dict:
    """The paper's metrics over the steps taken, plus the per-target rates."""
    rates = target_observation_rates(observed_steps, t)
    return {
        OBSERVATION_RATE: float(rates.mean()),
        EXPLORATION_RATE: exploration_rate(coverage, t),
        "target_observation_rates": rates.copy(),
        OBSERVATION_RATE_STD: float(rates.std()),
    }
