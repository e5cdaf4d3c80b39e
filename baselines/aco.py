"""ACO pheromone search with an A-CMOMMT tracking override (after HAPF-ACO / ACO-APF).

A reconstruction (``docs/baselines.md``): each UAV is an ant with its own pheromone map ``tau``.
Cells just sensed by the UAV or its neighbours (``E_i == t``) evaporate, the rest regrow toward
``tau_max``; maps are fused by an element-wise min over neighbours. A move is chosen by Ant Colony
System's rule over ``tau^a * eta^b * psi`` (``eta``: expected new information around the cell,
``psi``: spreading away from known UAVs). With a believed target in view the A-CMOMMT resultant
decides instead (ACO-APF's deterministic rule).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from baselines.acmommt import ACMOMMTParams, acmommt_force
from baselines.base import Controller, best_available_direction
from baselines.perception import believed_targets, candidate_cells, disc_around, gather, known_uavs
from uav_marl.sim.belief import neighbour_table
from uav_marl.sim.world import TeamKnowledge


@dataclass(frozen=True)
class ACOParams:
    """Attributes:
        rho: evaporation rate on freshly sensed cells.
        rho_regrow: regrowth rate toward ``tau_max`` elsewhere.
        tau_min: lower bound of the pheromone (``tau_max = 1``).
        alpha: pheromone exponent ``a``.
        beta: heuristic exponent ``b``.
        q0: probability of the greedy (argmax) transition.
        info_timescale: ``lambda`` in units of ``R_s / v_max`` (information regrows as
            ``1 - exp(-(t - E)/lambda)``).
        epsilon: floor of the heuristic value.
        p_min: believed-target threshold of the tracking override.
        belief: the target-probability map read: ``"paper"`` (``P_i``) or ``"filter"`` (the filtered
            belief, ``belief_filter``; the variant ``aco-filter``).
    """

    rho: float = 0.5
    rho_regrow: float = 0.02
    tau_min: float = 0.01
    alpha: float = 1.0
    beta: float = 2.0
    q0: float = 0.9
    info_timescale: float = 1.0
    epsilon: float = 1e-3
    p_min: float = 0.7
    belief: str = "paper"

    def __post_init__(self):
        for name in ("rho", "rho_regrow", "q0", "p_min"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"aco: {name} must be in [0, 1]")
        if not 0 < self.tau_min < 1:
            raise ValueError("aco: tau_min must be in (0, 1)")
        if self.alpha < 0 or self.beta < 0 or self.info_timescale <= 0 or self.epsilon <= 0:
            raise ValueError("aco: alpha, beta >= 0 and info_timescale, epsilon > 0")
        if self.belief not in ("paper", "filter"):
            raise ValueError(f"aco: belief must be 'paper' or 'filter', got {self.belief!r}")


TAU_MAX = 1.0


class ACOController(Controller):
    name = "aco"
    Params = ACOParams

    def reset(self, config, seed=None):
        super().reset(config, seed)
        self.tau = np.full((config.n_uavs, config.width, config.height), TAU_MAX)
        self.track = ACMOMMTParams(p_min=self.params.p_min)

    def _update_pheromone(self, k: TeamKnowledge) -> None:
        p = self.params
        if k.t > 0:
            fresh = k.search_status == k.t  # sensed by the UAV or a neighbour this step
            self.tau = np.where(fresh, (1 - p.rho) * self.tau, self.tau + p.rho_regrow * (TAU_MAX - self.tau))
            np.clip(self.tau, p.tau_min, TAU_MAX, out=self.tau)
        self.tau = self.tau[neighbour_table(k.neighbours)].min(axis=1)  # "visited by anyone" wins

    def act(self, knowledge: TeamKnowledge, deterministic: bool) -> np.ndarray:
        k, p, c = knowledge, self.params, knowledge.config
        self._update_pheromone(k)
        shape = (c.width, c.height)
        rs = c.sensing_radius
        lam = p.info_timescale * rs / max(c.target_speed, 0.05)
        info = k.probability * (1.0 - np.exp(-(k.t - k.search_status) / lam))  # (n, W, H)

        cand = candidate_cells(k)  # (n, 9, 2)
        on_grid = k.action_masks.astype(bool)
        safe = np.where(on_grid[..., None], cand, k.own_cells[:, None, :])
        disc, inside = disc_around(safe, rs, shape)  # (n, 9, K, 2)
        values = gather(info, disc.reshape(k.n_uavs, -1, 2)).reshape(inside.shape)
        eta = p.epsilon + (values * inside).sum(-1) / np.maximum(inside.sum(-1), 1)
        others, known = known_uavs(k)
        d2 = ((safe[:, :, None, :] - others[:, None, :, :]) ** 2).sum(-1)  # (n, 9, M)
        psi = np.where(known[:, None, :], 1.0 - np.exp(-d2 / (2 * rs * rs)), 1.0).prod(-1)
        tau = gather(self.tau, safe)
        score = (tau**p.alpha) * (eta**p.beta) * psi * on_grid

        greedy = np.argmax(score, axis=1)
        total = score.sum(axis=1, keepdims=True)
        probs = np.where(total > 0, score / np.where(total > 0, total, 1.0), on_grid / on_grid.sum(1, keepdims=True))
        sampled = (probs.cumsum(axis=1) < self.rng.random((k.n_uavs, 1))).sum(axis=1).clip(0, 8)
        explore = self.rng.random(k.n_uavs) >= p.q0
        actions = np.where(explore, sampled, greedy)

        # Tracking override: a believed target in view -> A-CMOMMT resultant.
        _, in_view = believed_targets(k, rs, p.p_min)
        tracking = in_view.any(axis=1)
        if tracking.any():
            force, _ = acmommt_force(k, self.track)
            actions = np.where(tracking, best_available_direction(force, k.action_masks), actions)
        return actions
