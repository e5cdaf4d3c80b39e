"""The grid's geometry, precomputed once per scenario: the moves, the sensing disc, observation
windows, action masks and distances (array functions, no state). ``GridTables`` is the one owner
of a scenario's tables; ``uav_marl.sim.world`` and the controllers read them.
"""

from __future__ import annotations

import functools

import numpy as np

from uav_marl.sim.config import ScenarioConfig

#: Action -> (dx, dy). 0 = stay, then the eight neighbours clockwise from north (+y).
ACTION_NAMES = ("stay", "N", "NE", "E", "SE", "S", "SW", "W", "NW")
MOVES = np.array(
    [(0, 0), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1)], dtype=np.int64
)
N_ACTIONS = len(MOVES)


#: The most window channels a UAV observes: every variant's channel on (``observation_channels``).
MAX_OBSERVATION_CHANNELS = 3 + 2 + 1 + 1 + 1 + 1


def observation_channels(config: ScenarioConfig) -> int:
    """3 (the paper's windows of P, E / t, L), +2 with ``obs_summary``, +1 with ``obs_filter``, +1
    with ``obs_order``, +1 with ``obs_claims``, +1 with ``obs_clock`` (last)."""
    return claims_channel(config) + config.obs_claims + config.obs_clock


def claims_channel(config: ScenarioConfig) -> int:
    """The index of ``obs_claims``'s channel (the one after the order's; where it would be without it)."""
    return 3 + 2 * config.obs_summary + config.obs_filter + config.obs_order


#: With ``obs_claims``, the key of each training slot's lookup table (``uav_marl.envs.vec_env.claims_lookup``):
#: the policy fills the claims channel from it as it decodes the team in index order
#: (``uav_marl.policy.networks``), and ``vec_env.fill_claims`` fills the observation the rollout buffer keeps.
CLAIMS_KEY = "claims_index"


def scatter_claims(index: np.ndarray, actions: np.ndarray, size: int) -> np.ndarray:
    """float32 ``(..., size)``: ``obs_claims``'s marks from its lookup table ``index`` ``(..., n, 9)``
    (``World.claim_index``: per UAV ``j`` and action, a flat index into the marked array, -1 for
    none) and the team's actions ``actions`` ``(..., n)``: 1 at every index the actions look up.
    The one computation of the channel: the world's rollouts, the vector envs' policies (which
    decode in index order) and their rollout buffers all read it."""
    index = np.asarray(index, dtype=np.int64)
    actions = np.broadcast_to(np.asarray(actions, dtype=np.int64)[..., None], (*index.shape[:-1], 1))
    flat = np.take_along_axis(index, actions, axis=-1)[..., 0]  # (..., n)
    out = np.zeros((*flat.shape[:-1], size + 1), dtype=np.float32)  # the last entry takes the -1s
    np.put_along_axis(out, np.where(flat < 0, size, flat), 1.0, axis=-1)
    return out[..., :size]


def state_channels(config: ScenarioConfig) -> int:
    """Channels of the global state: true targets, ``F / t``, all UAV cells (+ the clock with
    ``obs_clock``); the agent-specific state adds the UAV's own cell."""
    return 3 + config.obs_clock


def block_means(maps: np.ndarray, size: int) -> np.ndarray:
    """``(..., W, H)`` maps averaged over a ``size x size`` partition of the grid (blocks as equal as
    the grid allows): ``(..., size, size)``, the same shape on every grid."""
    w, h = maps.shape[-2:]
    ex = np.linspace(0, w, size + 1).round().astype(int)
    ey = np.linspace(0, h, size + 1).round().astype(int)
    sums = np.add.reduceat(np.add.reduceat(maps, ex[:-1], axis=-2), ey[:-1], axis=-1)
    return sums / (np.diff(ex)[:, None] * np.diff(ey)[None, :])


@functools.lru_cache(maxsize=64)
def disc_offsets(radius: float) -> np.ndarray:
    """Integer offsets ``(dx, dy)`` with ``dx^2 + dy^2 <= radius^2`` (29 for radius 3).

    Cached per radius (controllers ask for it every step); the array is read-only."""
    r = int(np.floor(radius))
    dx, dy = np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1), indexing="ij")
    inside = dx**2 + dy**2 <= radius**2 + 1e-9
    offsets = np.stack([dx[inside], dy[inside]], axis=1)
    offsets.flags.writeable = False
    return offsets


def pairwise_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distances between rows of ``a`` (n, 2) and ``b`` (m, 2): ``(n, m)``."""
    diff = a[:, None, :].astype(np.float64) - b[None, :, :]
    return np.sqrt((diff**2).sum(axis=-1))


def check_actions(actions, shape: tuple[int, ...], who: str = "actions") -> np.ndarray:
    """``actions`` as an int64 array of ``shape``: whole numbers in 0..8, or a ``ValueError`` naming
    ``who`` and what it gave (never truncated, never an index error). The one check of actions: the
    world's (copies, UAVs), a team's (UAVs), a controller's answer."""
    try:
        arr = np.asarray(actions)
    except Exception:  # ragged lists and the like
        raise ValueError(f"{who} must be an array of shape {shape} of integers in 0..{N_ACTIONS - 1}, "
                         f"got {actions!r}") from None
    if arr.shape != tuple(shape) or not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype,
                                                                                               np.floating)):
        raise ValueError(f"{who} must be an array of shape {shape} of integers in 0..{N_ACTIONS - 1}, got "
                         f"{arr.dtype} of shape {arr.shape}: {str(actions)[:80]}")
    if np.issubdtype(arr.dtype, np.floating):
        if not np.isfinite(arr).all() or (arr != np.round(arr)).any():
            raise ValueError(f"{who} must be whole numbers in 0..{N_ACTIONS - 1}, got {str(arr.tolist())[:200]}")
    if arr.size and (arr.min() < 0 or arr.max() >= N_ACTIONS):
        raise ValueError(f"{who} must be in 0..{N_ACTIONS - 1}, got {str(arr.tolist())[:200]}")
    return arr.astype(np.int64, copy=False)


def check_team_actions(actions, n_uavs: int, who: str = "actions") -> np.ndarray:
    """``actions`` as an int64 array ``(n_uavs,)``, one whole number in 0..8 per UAV (``check_actions``)."""
    return check_actions(actions, (n_uavs,), who)


def action_masks(positions: np.ndarray, width: int, height: int) -> np.ndarray:
    """int8 ``(n, 9)``: 1 where the move keeps the UAV on the grid (stay is always 1)."""
    new = positions[:, None, :] + MOVES[None]
    inside = (new[..., 0] >= 0) & (new[..., 0] < width) & (new[..., 1] >= 0) & (new[..., 1] < height)
    return inside.astype(np.int8)


class GridTables:
    """The tables every world of one scenario precomputes, with public names (their one owner;
    ``World`` and the controllers read them):

    - ``offsets``: the sensing disc's cell offsets; ``pad`` its radius in cells and
      ``padded_shape`` the grid padded by it (discs are written into padded maps, no bounds test);
    - ``window_index`` / ``window_inside`` ``(cells, L_o, L_o)``: for every grid cell, the flat
      indices of its observation window (clipped to the grid) and which of them lie inside, so an
      observation is a few gathers, cost ``n x L_o^2``;
    - ``mask_table`` ``(W, H, 9)``: the action mask of every cell; ``size``: the grid as floats and
      ``upper`` the largest float position inside it (targets are kept in ``[0, size)``).
    """

    def __init__(self, config: ScenarioConfig):
        c = config
        self.shape = (c.width, c.height)
        self.offsets = disc_offsets(c.sensing_radius)
        half = c.obs_size // 2
        o = np.arange(-half, half + 1)
        gx = np.arange(c.width)[:, None, None, None] + o[None, None, :, None]  # (W, 1, L, 1)
        gy = np.arange(c.height)[None, :, None, None] + o[None, None, None, :]  # (1, H, 1, L)
        inside = ((gx >= 0) & (gx < c.width)) & ((gy >= 0) & (gy < c.height))
        flat = np.clip(gx, 0, c.width - 1) * c.height + np.clip(gy, 0, c.height - 1)
        self.window_index = flat.reshape(c.n_cells, c.obs_size, c.obs_size)
        self.window_inside = inside.reshape(c.n_cells, c.obs_size, c.obs_size)
        self.pad = int(np.abs(self.offsets).max())
        self.padded_shape = (c.width + 2 * self.pad, c.height + 2 * self.pad)
        xs, ys = np.meshgrid(np.arange(c.width), np.arange(c.height), indexing="ij")
        masks = action_masks(np.stack([xs.ravel(), ys.ravel()], 1), c.width, c.height)
        self.mask_table = masks.reshape(c.width, c.height, N_ACTIONS)
        self.size = np.array(self.shape, dtype=np.float64)
        self.upper = np.nextafter(self.size, 0.0)  # the largest position inside the grid




def batched_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distances ``(B, n, m)`` between rows of ``a`` ``(B, n, 2)`` and ``b`` ``(B, m, 2)``
    (``pairwise_distance``'s operations, copy by copy)."""
    diff = a[:, :, None, :].astype(np.float64) - b[:, None, :, :]
    return np.sqrt((diff**2).sum(axis=-1))
