"""Greedy information: move to the cell whose sensing disc promises the most information.

Per candidate cell ``c`` (the 9 moves): the expected entropy reduction of ``P_i`` from one look at
every cell of the disc at ``c`` (binary sensor ``P_D``, ``P_F``), plus ``w_track * sum P_i`` over the
disc (stay with likely targets), minus ``w_overlap`` times the information that the part of the disc
within ``R_s`` of another UAV would hold if unexplored (``P = 0.5``). UAVs decide in index order:
a UAV replaces the current cells of lower-index neighbours (those it exchanged maps with this step)
by the cells they just claimed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from baselines.base import Controller
from baselines.perception import candidate_cells, disc_around, gather, known_uavs


@dataclass(frozen=True)
class GreedyParams:
    """Attributes:
        w_track: weight of the summed target probability over the disc.
        w_overlap: weight of the overlap with other UAVs' discs (in unexplored-cell information).
        noise: scale of the random tie-breaking added to the scores.
    """

    w_track: float = 0.5
    w_overlap: float = 1.0
    noise: float = 1e-6

    def __post_init__(self):
        if self.w_track < 0 or self.w_overlap < 0 or self.noise < 0:
            raise ValueError("greedy: w_track, w_overlap and noise must be >= 0")


def _entropy(p: np.ndarray) -> np.ndarray:
    p = np.clip(p, 1e-12, 1 - 1e-12)
    return -(p * np.log(p) + (1 - p) * np.log1p(-p))


def expected_information_gain(p: np.ndarray, p_detect: float, p_false_alarm: float) -> np.ndarray:
    """``H(p) - E_z[H(p | z)]`` for one look with a binary sensor."""
    p_z1 = p * p_detect + (1 - p) * p_false_alarm
    post1 = p * p_detect / np.maximum(p_z1, 1e-12)
    post0 = p * (1 - p_detect) / np.maximum(1 - p_z1, 1e-12)
    return _entropy(p) - (p_z1 * _entropy(post1) + (1 - p_z1) * _entropy(post0))


class GreedyController(Controller):
    name = "greedy"
    Params = GreedyParams
    decides_in_order = True

    def act(self, knowledge, deterministic, given=None):
        k, p, c = knowledge, self.params, knowledge.config
        n, rs = k.n_uavs, c.sensing_radius
        shape = (c.width, c.height)
        gain = expected_information_gain(k.probability, c.p_detect, c.p_false_alarm)
        cand = candidate_cells(k)
        on_grid = k.action_masks.astype(bool)
        safe = np.where(on_grid[..., None], cand, k.own_cells[:, None, :])
        disc, inside = disc_around(safe, rs, shape)  # (n, 9, K, 2)
        flat = disc.reshape(n, -1, 2)
        info = (gather(gain, flat).reshape(inside.shape) * inside).sum(-1)
        prob = (gather(k.probability, flat).reshape(inside.shape) * inside).sum(-1)
        # Overlap is priced in information units: what a covered cell would hold unexplored.
        unit = float(expected_information_gain(np.array(0.5), c.p_detect, c.p_false_alarm))
        base = info + p.w_track * prob + p.noise * self.rng.random((n, 9))
        others, known = known_uavs(k)  # current cells of the UAVs each one knows of
        claims = k.own_cells.copy()
        actions = np.zeros(n, dtype=np.int64)
        for i in range(n):  # index order: later UAVs see earlier claims
            cells = others[i][known[i]]
            earlier = np.flatnonzero(k.neighbours[i, :i])
            if len(earlier):
                now = k.own_cells[earlier]
                keep = ~(cells[:, None, :] == now[None]).all(-1).any(-1)
                cells = np.concatenate([cells[keep], claims[earlier].astype(np.float64)])
            score = base[i]
            if len(cells):
                d2 = ((disc[i][:, :, None, :] - cells[None, None]) ** 2).sum(-1)  # (9, K, M)
                covered = ((d2 <= rs * rs + 1e-9).any(-1) & inside[i]).sum(-1)  # disc cells, (9,)
                score = score - p.w_overlap * unit * covered
            score = np.where(on_grid[i], score, -np.inf)
            actions[i] = int(np.argmax(score))
            claims[i] = safe[i, actions[i] if given is None else given[i]]
        return actions
