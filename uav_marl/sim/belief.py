"""Information update and fusion (paper Section 4), as pure functions over all UAVs at once.

Every map is an array ``(n_uavs, width, height)`` indexed ``[uav, x, y]``; ``adjacency`` is a bool
``(n_uavs, n_uavs)`` array, ``adjacency[i, j]`` true iff ``j`` is in ``N_i,t`` (true diagonal).
Every function also takes a leading batch dimension (``(B, n_uavs, ...)``, the copies of one
``uav_marl.sim.world.World``) and gives each copy what it gives that copy alone. Where ``adjacency`` is
asked for, a ``Neighbourhood`` of it may be passed instead: what the fusion derives from the
adjacency (weights, neighbour table, two-hop sets), computed once and reused while the adjacency
does not change (the world does so between steps).

No Python loop over UAVs, pairs or cells. Weighted sums over neighbours (15)-(16) are one dense
``(n, n) @ (n, cells)`` product each (BLAS; memory-bound at these sizes, measured in
``benchmarks/bench_env.py``); the maximum over neighbours (20) gathers a padded neighbour table,
cost ``n_uavs x max_degree x cells``; (22) is written through the two-hop neighbourhood.
"""

from __future__ import annotations

import functools

import numpy as np

#: Bound on log-odds magnitudes (a decision of ``docs/model.md``: ``P_D = 1`` or ``P_F = 0`` would be infinite).
Q_MAX = 20.0


def _check_adjacency(adjacency: np.ndarray) -> np.ndarray:
    if not (isinstance(adjacency, np.ndarray) and adjacency.dtype == bool):
        adjacency = np.asarray(adjacency, dtype=bool)
    if adjacency.ndim < 2 or adjacency.shape[-1] != adjacency.shape[-2] or not adjacency.diagonal(
            axis1=-2, axis2=-1).all():
        raise ValueError("adjacency must be a square bool array (..., n, n) with a true diagonal")
    return adjacency


class Neighbourhood:
    """One (checked) adjacency and what eqs. (17), (20) and (22) derive from it, each computed on
    first use: ``weights`` (``fusion_weights``), ``table`` (``neighbour_table``) and ``two_hop``."""

    def __init__(self, adjacency: np.ndarray, check: bool = True):
        if check:  # (the world builds its adjacencies valid and read-only)
            adjacency = _check_adjacency(adjacency)
        if adjacency.flags.writeable:  # its own, read-only copy: the tables stay those of this adjacency
            adjacency = adjacency.copy()
            adjacency.setflags(write=False)
        self.adjacency, self._key = adjacency, adjacency.tobytes()
        self._weights = self._table = self._two_hop = None

    @property
    def weights(self) -> np.ndarray:
        if self._weights is None:
            self._weights = _fusion_weights(self.adjacency)
        return self._weights

    @property
    def table(self) -> np.ndarray:
        if self._table is None:
            self._table = _neighbour_table(self.adjacency)
        return self._table

    @property
    def two_hop(self) -> np.ndarray:
        if self._two_hop is None:
            a = self.adjacency.astype(np.int32)
            self._two_hop = (a @ a) > 0
        return self._two_hop

    def same(self, adjacency: np.ndarray) -> bool:
        """Whether ``adjacency`` equals this one (then this neighbourhood serves it)."""
        return adjacency.shape == self.adjacency.shape and adjacency.tobytes() == self._key


def _neighbourhood(adjacency) -> Neighbourhood:
    return adjacency if isinstance(adjacency, Neighbourhood) else Neighbourhood(adjacency)


def neighbour_table(adjacency: np.ndarray) -> np.ndarray:
    """``(n_uavs, max_degree)`` indices of each UAV's neighbours, padded with the UAV itself.

    Padding with ``i`` leaves a maximum over ``N_i`` unchanged, so ``maps[table].max(axis=1)`` is
    the neighbour max at cost ``n_uavs x max_degree x cells``.
    """
    return _neighbourhood(adjacency).table


def _neighbour_table(adjacency: np.ndarray) -> np.ndarray:
    n = adjacency.shape[-1]
    index = np.arange(n)
    key = np.where(adjacency, index, n + index)  # neighbours first, in index order
    key.sort(axis=-1)
    key = key[..., : int(adjacency.sum(axis=-1).max())]
    return np.where(key < n, key, index[:, None])


@functools.lru_cache(maxsize=64)
def _increment_values(p_detect: float, p_false_alarm: float) -> tuple[float, float]:
    with np.errstate(divide="ignore"):
        hit = float(np.clip(np.log(p_false_alarm) - np.log(p_detect), -Q_MAX, Q_MAX))
        miss = float(np.clip(np.log1p(-p_false_alarm) - np.log1p(-p_detect), -Q_MAX, Q_MAX))
    return hit, miss


def log_odds_increment(
    detections: np.ndarray, sensed: np.ndarray, p_detect: float, p_false_alarm: float
) -> np.ndarray:
    """Eq. (14): ``Delta_i,t``, each UAV's own log-odds increment.

    ``ln(P_F/P_D)`` where a sensed cell reported a detection, ``ln((1-P_F)/(1-P_D))`` where it
    reported none, 0 outside the sensing area. Clipped to ``+-Q_MAX`` so that ``P_D = 1`` or
    ``P_F = 0`` stay finite.
    """
    table = _increment_table(float(p_detect), float(p_false_alarm))
    sensed = np.asarray(sensed, dtype=bool)
    detected = sensed & np.asarray(detections, dtype=bool)
    # 0 = not sensed, 1 = sensed without detection, 2 = sensed with detection.
    code = sensed.view(np.uint8) + detected.view(np.uint8)
    return table[code] if code.size < 4096 else np.take(table, code)


@functools.lru_cache(maxsize=64)
def _increment_table(p_detect: float, p_false_alarm: float) -> np.ndarray:
    hit, miss = _increment_values(p_detect, p_false_alarm)
    table = np.array([0.0, miss, hit])
    table.flags.writeable = False
    return table


def fusion_weights(adjacency: np.ndarray) -> np.ndarray:
    """Eq. (17): ``w_ij = 1 - (d_i - 1)/N_U`` on the diagonal, ``1/N_U`` for other neighbours."""
    return _neighbourhood(adjacency).weights


def _fusion_weights(adjacency: np.ndarray) -> np.ndarray:
    n = adjacency.shape[-1]
    weights = adjacency / float(n)
    degree = adjacency.sum(axis=-1)
    weights[..., np.arange(n), np.arange(n)] = 1.0 - (degree - 1) / float(n)
    return weights


def fuse_log_odds(
    log_odds: np.ndarray, increments: np.ndarray, adjacency: np.ndarray, decay: float
) -> np.ndarray:
    """Eqs. (15)-(16): ``R_i = eta Q_i + sum_{j in N_i} Delta_j``; ``Q_i = sum_j w_ij R_j``.

    Not clipped (the environment clips the fused map to ``+-Q_MAX``).
    """
    hood = _neighbourhood(adjacency)
    lead = hood.adjacency.shape[:-1]  # (..., n)
    flat_q = np.asarray(log_odds, dtype=np.float64).reshape(*lead, -1)
    flat_increments = np.asarray(increments, dtype=np.float64).reshape(*lead, -1)
    pre_fusion = decay * flat_q + hood.adjacency.astype(np.float64) @ flat_increments
    return (hood.weights @ pre_fusion).reshape(np.shape(log_odds))


def fuse_search_status(
    search_status: np.ndarray, sensed: np.ndarray, adjacency: np.ndarray, t: int
) -> np.ndarray:
    """Eqs. (19)-(20): ``E_i = t`` on ``S_i,t``, then element-wise max over ``N_i,t``."""
    own = np.where(sensed, np.asarray(t, dtype=search_status.dtype), search_status)
    table = _neighbourhood(adjacency).table
    if table.ndim == 2:
        return own[table].max(axis=1)
    if len(table) == 1:  # a batch of one: the unbatched gather, faster
        return own[0][table[0]].max(axis=1)[None]
    batch = np.arange(len(table))[:, None]
    fused = own[batch, table[..., 0]]
    for d in range(1, table.shape[-1]):  # the max over at most max_degree neighbours, one at a time
        np.maximum(fused, own[batch, table[..., d]], out=fused)
    return fused


def fuse_uav_locations(
    uav_positions: np.ndarray, adjacency: np.ndarray, shape: tuple[int, int]
) -> np.ndarray:
    """Eqs. (21)-(22): ``L_i(x,y) = 1`` iff a UAV of ``N_i`` is at ``(x,y)``, then max over ``N_i``.

    The max over neighbours of neighbour sets is the two-hop neighbourhood: ``L_i`` marks every UAV
    ``k`` with ``(A @ A)[i, k] > 0``. Returns float32 ``(n_uavs, *shape)``.
    """
    two_hop = _neighbourhood(adjacency).two_hop
    positions = np.asarray(uav_positions)
    locations = np.zeros((*two_hop.shape[:-1], *shape), dtype=np.float32)
    if two_hop.ndim == 2:
        i_idx, k_idx = np.nonzero(two_hop)
        locations[i_idx, positions[k_idx, 0], positions[k_idx, 1]] = 1.0
    else:
        b_idx, i_idx, k_idx = np.nonzero(two_hop)
        locations[b_idx, i_idx, positions[b_idx, k_idx, 0], positions[b_idx, k_idx, 1]] = 1.0
    return locations


def probability_from_log_odds(log_odds: np.ndarray) -> np.ndarray:
    """``P = 1 / (1 + exp(Q))`` (the paper's ``Q = ln(1/P - 1)``)."""
    return 1.0 / (1.0 + np.exp(log_odds))


# ---------------------------------------------------------------------------------- Bayes filter
# Beyond the paper: a grid Bayes filter over the same readings as the log-odds maps above. The
# paper's map forgets 90% of its evidence each step (eq. (15) with eta = 0.1); this one carries it
# forward through the targets' motion. Per cell a probability ``b`` that it holds a target (cells
# independent), prior ``n_targets / cells``; each step (1) predict with the one-step motion kernel
# of a target uniform in its cell (``motion_kernel``; mass leaving the grid folded back, as targets
# reflect), (2) add the log-likelihood ratio of the readings (``reading_log_likelihood``: the paper's
# increment (14) with its sign turned, since the paper's ``Q = ln(1/P - 1)`` is the log-odds of *no*
# target), (3) fuse: ``local`` adds the readings of the UAV's neighbours ``N_i,t`` and then averages
# its neighbours' log-odds with the weights of eq. (17), as (15)-(16) do with the decay replaced by
# the prediction (a convex combination, so no reading is counted twice by the averaging); ``team``
# adds every UAV's readings to one belief all UAVs share. ``docs/model.md``, "Beyond the paper".

#: The filter's arrays are float32 (its cost per step is memory-bound; ``benchmarks/bench_filter.py``).
FILTER_DTYPE = np.float32
#: Probabilities are kept in ``[P_FLOOR, 1 - P_FLOOR]`` between the predict and the update (the
#: largest margin float32 resolves below 1).
P_FLOOR = 1e-7


@functools.lru_cache(maxsize=64)
def motion_kernel(speed: float, samples: int = 96) -> np.ndarray:
    """``(2r + 1, 2r + 1)`` probabilities, ``[dx + r, dy + r]``: the cell offset of a target placed
    uniformly in its cell after one step of ``speed`` cells on a uniform heading (``r = ceil(speed)``;
    a midpoint rule over ``samples`` positions per axis and ``4 samples`` headings, symmetrised).
    Speed 0.5: stay 0.443, each side 0.119, each corner 0.020. Read-only; ``[[1.0]]`` for speed 0."""
    if speed <= 0:
        kernel = np.ones((1, 1))
    else:
        r = int(np.ceil(speed))
        u = (np.arange(samples) + 0.5) / samples
        heading = (np.arange(4 * samples) + 0.5) * (2.0 * np.pi / (4 * samples))
        # Offsets over the joint law of (x in the cell, y in the cell, heading): (S, S, A) points.
        dx = np.floor(u[:, None, None] + speed * np.cos(heading)[None, None, :]).astype(np.int64)
        dy = np.floor(u[None, :, None] + speed * np.sin(heading)[None, None, :]).astype(np.int64)
        dx, dy = np.broadcast_arrays(dx, dy)
        counts = np.zeros((2 * r + 1, 2 * r + 1))
        np.add.at(counts, (dx.ravel() + r, dy.ravel() + r), 1.0)
        kernel = counts / counts.sum()
        kernel = (kernel + kernel[::-1] + kernel[:, ::-1] + kernel[::-1, ::-1]) / 4.0  # the law's symmetries
        kernel = (kernel + kernel.T) / 2.0
    kernel.setflags(write=False)
    return kernel


def predict_probability(prob: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """One prediction step of the filter: ``prob`` ``(..., W, H)`` spread by ``kernel``, the mass
    leaving the grid folded back onto the cells it reflects into (offset ``-1`` of cell 0 lands in
    cell 0, ``-2`` in cell 1, ...). Shifted adds, one per kernel cell; no loop over cells."""
    r = kernel.shape[0] // 2
    if r == 0:
        return prob.copy()
    w, h = prob.shape[-2:]
    if r > min(w, h):
        raise ValueError(f"motion kernel radius {r} exceeds the grid {w}x{h}")
    if r == 1 and w > 1 and h > 1:
        return _predict_3x3(prob, kernel)
    out = np.zeros((*prob.shape[:-2], w + 2 * r, h + 2 * r), dtype=prob.dtype)
    for dx in range(2 * r + 1):
        for dy in range(2 * r + 1):
            k = kernel[dx, dy]
            if k > 0:
                out[..., dx : dx + w, dy : dy + h] += prob.dtype.type(k) * prob
    for i in range(r):  # fold the x borders, then the y borders (corners fold twice, as reflections do)
        out[..., r + i, :] += out[..., r - 1 - i, :]
        out[..., r + w - 1 - i, :] += out[..., r + w + i, :]
    out = out[..., r : r + w, :]
    for i in range(r):
        out[..., r + i] += out[..., r - 1 - i]
        out[..., r + h - 1 - i] += out[..., r + h + i]
    return out[..., r : r + h]


def _predict_3x3(prob: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """``predict_probability`` for a 3x3 kernel of the motion's symmetries (centre, four sides,
    four corners), in few passes: the map padded by its edge cells (for a symmetric kernel, reading
    a reflection of the map is the same as folding back the mass that leaves it), then the sums of
    the side and of the corner neighbours."""
    t = prob.dtype.type
    centre, side, corner = t(kernel[1, 1]), t(kernel[0, 1]), t(kernel[0, 0])
    w, h = prob.shape[-2:]
    pad = np.empty((*prob.shape[:-2], w + 2, h + 2), dtype=prob.dtype)
    pad[..., 1:-1, 1:-1] = prob
    pad[..., 0, 1:-1] = prob[..., 0, :]
    pad[..., -1, 1:-1] = prob[..., -1, :]
    pad[..., :, 0] = pad[..., :, 1]
    pad[..., :, -1] = pad[..., :, -2]
    across = np.add(pad[..., :-2, :], pad[..., 2:, :])  # x - 1 and x + 1, every y of the padded map
    out = np.add(across[..., :-2], across[..., 2:])  # the four corners
    out *= corner
    sides = across[..., 1:-1]  # (a view: across is not read again)
    sides += pad[..., 1:-1, :-2]
    sides += pad[..., 1:-1, 2:]
    sides *= side
    out += sides
    np.multiply(prob, centre, out=sides)
    out += sides
    return out


def reading_log_likelihood(increments: np.ndarray) -> np.ndarray:
    """The log-likelihood ratio of a UAV's readings, ``ln(P(z | target) / P(z | none))`` per cell:
    ``n1 ln(P_D/P_F) + n0 ln((1-P_D)/(1-P_F))`` for one reading per sensed cell, which is the paper's
    increment (14) with its sign turned (the paper's log-odds are those of *no* target)."""
    return -increments


def logit(prob: np.ndarray) -> np.ndarray:
    """``ln(p / (1 - p))``, ``p`` kept in ``[P_FLOOR, 1 - P_FLOOR]``."""
    prob = np.clip(prob, P_FLOOR, 1.0 - P_FLOOR)
    return np.log(prob / (1 - prob))


def filter_step(log_odds: np.ndarray, evidence: np.ndarray, adjacency, kernel: np.ndarray, mode: str) -> np.ndarray:
    """One step of the Bayes filter: ``log_odds`` ``(..., m, W, H)`` of a target per cell (``m = n``
    for ``local``, 1 for ``team``), ``evidence`` ``(..., n, W, H)`` each UAV's reading
    log-likelihoods this step (``reading_log_likelihood``), ``adjacency`` (or a ``Neighbourhood``)
    ``(..., n, n)``. Returns the new log-odds in ``log_odds``' dtype, clipped to ``+-Q_MAX``."""
    dtype = log_odds.dtype
    prob = np.exp(-log_odds)
    prob += 1
    np.reciprocal(prob, out=prob)  # the logistic function, in place
    predicted = logit(predict_probability(prob, kernel))
    evidence = np.asarray(evidence, dtype=dtype)
    if mode == "team":
        out = predicted + evidence.sum(axis=-3, keepdims=True)
    elif mode == "local":
        hood = _neighbourhood(adjacency)
        lead = hood.adjacency.shape[:-1]
        flat_e = evidence.reshape(*lead, -1)
        pre_fusion = predicted.reshape(*lead, -1) + hood.adjacency.astype(dtype) @ flat_e
        out = (hood.weights.astype(dtype) @ pre_fusion).reshape(predicted.shape)
    else:
        raise ValueError(f"filter mode must be 'local' or 'team', got {mode!r}")
    return np.clip(out, -Q_MAX, Q_MAX, out=out)
