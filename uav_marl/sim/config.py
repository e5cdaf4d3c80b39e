"""Scenario configuration: one frozen dataclass, validated once.

Defaults are the paper's Table 2 and Section 6 (see ``docs/model.md``, "Parameters"). Every field
is checked in ``__post_init__``; an impossible value raises a ``ValueError`` naming the field and the
allowed range, an unknown keyword raises a ``TypeError`` naming it.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, fields
from typing import Any, Mapping

import numpy as np

TARGET_MOTIONS = ("random_walk", "random_waypoint")
#: Reward variants beyond the paper; the first of each is the paper's (the default).
TRACKING_REWARDS = ("per_uav", "shared")
EXPLORATION_REWARDS = ("difference", "refresh", "coverage")
#: Fields that shape what a UAV observes: the only ones of a method's training variant that also
#: apply when it is evaluated (its network is built for them); the world is the scenario's.
OBSERVATION_FIELDS = ("obs_size", "obs_summary", "obs_clock", "belief_filter", "obs_filter", "obs_order",
                      "obs_claims")
#: The beliefs a world can keep beside the paper's maps (``uav_marl.sim.belief.filter_step``).
BELIEF_FILTERS = ("none", "local", "team")
REAL_FIELDS = ("p_detect", "p_false_alarm", "sensing_radius", "comm_radius", "decay", "w_track", "w_explore",
               "w_overlap", "target_speed")
#: Sanity maxima of the sizes; what a machine can hold is checked against its memory where a
#: world is made (``World``, ``uav_marl.common.memory.check_world``) and before a harness runs an episode.
MAX_SIDE = 2_000
MAX_AGENTS = 10_000
MAX_MAP_CELLS = 50_000_000
#: Reward weights beyond this overflow the returns of an episode in float64.
MAX_WEIGHT = 1e6
#: PettingZoo's name for the episode length, accepted for ``max_steps``.
ALIASES = {"max_cycles": "max_steps"}


@dataclass(frozen=True)
class ScenarioConfig:
    """One search-and-track scenario.

    Attributes:
        width: grid size along x, ``L_x`` (cells).
        height: grid size along y, ``L_y`` (cells).
        n_uavs: number of UAVs, ``N_U``.
        n_targets: number of moving targets, ``N_V``.
        max_steps: episode length ``T`` (steps); the episode is truncated after it.
        p_detect: ``P_D = P(Z=1 | target in cell)``.
        p_false_alarm: ``P_F = P(Z=1 | no target)``; must be below ``p_detect``.
        sensing_radius: ``R_s``, radius of the sensing disc (cells, Euclidean).
        comm_radius: ``R_c``; UAVs at most this far apart fuse maps. 0 = no communication.
        obs_size: ``L_o``, odd side of the local observation window.
        decay: ``eta``, information decaying factor of eq. (15), in [0, 1].
        w_track: ``omega_1``, weight of the tracking reward (35).
        w_explore: ``omega_2``, weight of the exploration reward (36).
        w_overlap: ``omega_3``, weight of the overlap penalty (38).
        target_speed: ``v_max``, cells per step (0 = static targets).
        target_motion: ``"random_walk"`` (default) or ``"random_waypoint"``.
        tracking_reward: beyond the paper. ``"per_uav"`` (the paper's (35): every UAV is paid for
            every target in its disc) or ``"shared"`` (each target's term is divided among the UAVs
            that have it in their disc, so stacking on one target pays no more than one UAV does).
        exploration_reward: beyond the paper. ``"difference"`` (the paper's (36): ``w2`` times the
            change of the UAV's mean search status; it telescopes to at most ``w2`` per episode) or
            ``"refresh"`` (each step, ``w2`` times the mean staleness ``(t - E)/t`` of the cells in the
            UAV's disc before it refreshes them: 1 for a disc never seen, 0 for one just seen) or
            ``"coverage"`` (the exploration rate (9) itself, paid as it accrues: each step every cell
            the team senses adds ``w2 * (t - F) / (T |S|)`` (``F`` its last covered step, ``|S|``
            the disc's cells), shared equally among the UAVs that sense it; over an episode the
            team earns ``w2 L_x L_y / |S|`` times the final exploration rate).
        obs_summary: beyond the paper. Add two channels to the observation: the UAV's whole fused
            ``P`` and ``E / t`` maps averaged over an ``obs_size x obs_size`` partition of the grid (a
            coarse map of where to search that keeps its size on every grid). With ``obs_filter`` the
            first is the UAV's filtered belief instead of ``P``: the summary reads the belief that the
            window's filter channel reads.
        obs_clock: beyond the paper. Add the clock ``t / T`` as a last, constant channel of the
            observation and of the critic's global state. The paper's metrics are taken over a fixed
            horizon (the exploration rate (9) at its last step), which a policy without the clock
            cannot see coming; with it, the SB3 training env also treats the time limit as the end
            of the task (no bootstrapped value past it: Pardo et al. 2018, "Time Limits in
            Reinforcement Learning"). The PettingZoo env still reports it as a truncation.
        belief_filter: beyond the paper. ``"none"`` (the paper's maps only), ``"local"`` or
            ``"team"``: the world also keeps a grid Bayes filter of the same readings
            (``uav_marl.sim.belief.filter_step``): ``local`` per UAV, from the readings that reach it
            through its links as the paper's fusion does; ``team`` one belief from every UAV's
            readings. The paper's maps, the world and every random stream are unchanged by it.
        obs_filter: beyond the paper. Add the window of the UAV's filtered belief (the probability
            of a target per cell) as a channel of the observation, after the paper's three and the
            summary's; needs ``belief_filter`` other than ``"none"``.
        obs_order: beyond the paper. Add the team's decision order as a channel, after the filter's:
            the window of the cells of the lower-index UAVs this UAV is linked with this step (1 at
            each, 0 elsewhere; always 0 for UAV 0 and without links). A team that decides in index
            order, as ``planner-filter`` does (each UAV yields to the claims of the earlier UAVs it
            exchanged maps with), is one a parameter-shared policy cannot imitate without knowing
            which of its neighbours decide before it; the channel shows where they are, not the
            cells they claim.
        obs_claims: beyond the paper. Add the cells those UAVs have just claimed as a channel, after
            the order's: the window of the next cells chosen this step by the lower-index UAVs this
            UAV is linked with (1 at each; 0 for UAV 0 and without links), the within-step exchange
            of intended cells that ``planner-filter``'s UAVs make. It depends on this step's
            actions, so ``World.observations`` leaves it 0 and the one who decides fills it
            (``World.claims_windows``): the rollout decodes a policy's UAVs in index order, one
            forward pass per index (``uav_marl.sim.rollout.policy_actions``), and records a
            heuristic teacher's own claims in its demonstrations. The training vector envs hand each
            slot the channel's lookup table (``World.claim_index``): the SB3 policy decodes each
            team in index order and the rollout buffer keeps the filled channel
            (``uav_marl.envs.vec_env.fill_claims``), so PPO and DAgger run on it (feed-forward
            policies only).
    """

    width: int = 20
    height: int = 20
    n_uavs: int = 5
    n_targets: int = 7
    max_steps: int = 200
    p_detect: float = 0.9
    p_false_alarm: float = 0.1
    sensing_radius: float = 3.0
    comm_radius: float = 6.0
    obs_size: int = 7
    decay: float = 0.1
    w_track: float = 2.0
    w_explore: float = 1.0
    w_overlap: float = 0.5
    target_speed: float = 0.5
    target_motion: str = "random_walk"
    tracking_reward: str = "per_uav"
    exploration_reward: str = "difference"
    obs_summary: bool = False
    obs_clock: bool = False
    belief_filter: str = "none"
    obs_filter: bool = False
    obs_order: bool = False
    obs_claims: bool = False

    def __post_init__(self) -> None:
        for name in ("width", "height", "n_uavs", "n_targets", "max_steps", "obs_size"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
                raise ValueError(f"ScenarioConfig.{name} must be a positive integer, got {value!r}")
            object.__setattr__(self, name, int(value))  # numpy integers become ints
        for name in REAL_FIELDS:
            value = getattr(self, name)
            if not _is_real(value):
                raise ValueError(f"ScenarioConfig.{name} must be a finite real number, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.obs_size % 2 == 0:
            raise ValueError(
                f"ScenarioConfig.obs_size must be a positive odd integer, got {self.obs_size!r}"
            )
        for name, limit in (("width", MAX_SIDE), ("height", MAX_SIDE), ("n_uavs", MAX_AGENTS),
                            ("n_targets", MAX_AGENTS), ("obs_size", MAX_SIDE)):
            if getattr(self, name) > limit:
                raise ValueError(f"ScenarioConfig.{name} must be at most {limit}, got {getattr(self, name)}")
        if self.n_uavs * self.width * self.height > MAX_MAP_CELLS:
            raise ValueError(
                f"ScenarioConfig: n_uavs x width x height must be at most {MAX_MAP_CELLS:,} (each UAV keeps "
                f"three maps of the grid), got {self.n_uavs * self.width * self.height:,}"
            )
        for name in ("p_detect", "p_false_alarm", "decay"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"ScenarioConfig.{name} must be in [0, 1], got {value!r}")
        if self.p_detect <= self.p_false_alarm:
            raise ValueError(
                "ScenarioConfig.p_detect must be greater than p_false_alarm, got "
                f"p_detect={self.p_detect!r} <= p_false_alarm={self.p_false_alarm!r}"
            )
        side = max(self.width, self.height)
        if not 0 < self.sensing_radius <= side:
            raise ValueError(
                f"ScenarioConfig.sensing_radius must be in (0, {side}] (the larger grid side), "
                f"got {self.sensing_radius!r}"
            )
        if self.comm_radius < 0:
            raise ValueError(f"ScenarioConfig.comm_radius must be >= 0, got {self.comm_radius!r}")
        for name in ("w_track", "w_explore", "w_overlap"):
            if abs(getattr(self, name)) > MAX_WEIGHT:
                raise ValueError(
                    f"ScenarioConfig.{name} must be in [-{MAX_WEIGHT:g}, {MAX_WEIGHT:g}], got {getattr(self, name)!r}"
                )
        if not 0 <= self.target_speed <= min(self.width, self.height):
            raise ValueError(
                f"ScenarioConfig.target_speed must be in [0, {min(self.width, self.height)}] cells per step "
                f"(the smaller grid side), got {self.target_speed!r}"
            )
        for name, allowed in (("target_motion", TARGET_MOTIONS), ("tracking_reward", TRACKING_REWARDS),
                              ("exploration_reward", EXPLORATION_REWARDS), ("belief_filter", BELIEF_FILTERS)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"ScenarioConfig.{name} must be one of {allowed}, got {getattr(self, name)!r}")
        for name in ("obs_summary", "obs_clock", "obs_filter", "obs_order", "obs_claims"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"ScenarioConfig.{name} must be true or false, got {getattr(self, name)!r}")
            object.__setattr__(self, name, bool(getattr(self, name)))
        if self.obs_filter and self.belief_filter == "none":
            raise ValueError("ScenarioConfig.obs_filter needs a filter belief: set belief_filter to 'local' or 'team'")
        if self.obs_summary and min(self.width, self.height) < self.obs_size:
            raise ValueError(f"ScenarioConfig.obs_summary needs a grid at least obs_size = {self.obs_size} wide "
                             f"and high, got {self.width}x{self.height}")

    @property
    def n_cells(self) -> int:
        return self.width * self.height

    def replace(self, **overrides: Any) -> ScenarioConfig:
        """A copy with some fields changed (validated; unknown names rejected; ``max_cycles`` is
        PettingZoo's name for ``max_steps``)."""
        overrides = resolve_aliases(overrides)
        check_field_names(overrides)
        return dataclasses.replace(self, **overrides)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _is_real(value: Any) -> bool:
    """A finite real number (numpy scalars included; not a bool)."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_)) and math.isfinite(value)


FIELD_NAMES = tuple(f.name for f in fields(ScenarioConfig))


def resolve_aliases(overrides: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(overrides)
    for alias, name in ALIASES.items():
        if alias in out:
            if name in out:
                raise TypeError(f"give {name} or its alias {alias}, not both")
            out[name] = out.pop(alias)
    return out


def check_field_names(overrides: Mapping[str, Any]) -> None:
    unknown = sorted(set(overrides) - set(FIELD_NAMES))
    if unknown:
        raise TypeError(
            f"unknown ScenarioConfig field(s) {unknown}; allowed: {', '.join(FIELD_NAMES)}"
        )


def make_config(config: ScenarioConfig | str | None = None, **overrides: Any) -> ScenarioConfig:
    """A config from a ``ScenarioConfig``, a name in ``SCENARIOS`` or the defaults, plus overrides."""
    if config is None:
        config = ScenarioConfig()
    elif isinstance(config, str):
        config = get_scenario(config)
    elif not isinstance(config, ScenarioConfig):
        raise TypeError(f"config must be a ScenarioConfig or a scenario name, got {config!r}")
    return config.replace(**overrides) if overrides else config


#: The paper's scenarios (Section 6.2 for ``train``, Section 6.4 for the three scales). The UAV
#: count of the evaluation scales is chosen separately (4, 6, 8, 10 in the paper); 5 is the default.
SCENARIOS: dict[str, ScenarioConfig] = {
    "train": ScenarioConfig(width=20, height=20, n_uavs=5, n_targets=7),
    "20x20": ScenarioConfig(width=20, height=20, n_uavs=5, n_targets=10),
    "30x30": ScenarioConfig(width=30, height=30, n_uavs=5, n_targets=15),
    "40x40": ScenarioConfig(width=40, height=40, n_uavs=5, n_targets=20),
}


def get_scenario(name: str, n_uavs: int | None = None) -> ScenarioConfig:
    """The scenario called ``name``, optionally with another UAV count."""
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; choose from {', '.join(SCENARIOS)}")
    config = SCENARIOS[name]
    return config if n_uavs is None else config.replace(n_uavs=n_uavs)
