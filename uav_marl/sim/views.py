"""What is read off a ``World`` without stepping it: ``WorldCopy`` (copy ``b`` as one episode, the
view the env, the renderer and per-step hooks read) and ``TeamKnowledge`` (what a decentralised
controller decides from at one step: every UAV's own knowledge, no target truth)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uav_marl.sim import belief
from uav_marl.sim.config import ScenarioConfig


@dataclass(frozen=True)
class TeamKnowledge:
    """Every UAV's own knowledge at one step, stacked over UAVs (index ``i`` = ``uav_i``).

    What a decentralised controller decides from: no target truth.

    Attributes:
        config: the scenario (known a priori: grid size, radii, sensor model, UAV count).
        t: steps taken.
        observations: ``(n, 3, L_o, L_o)`` local windows (the learned policies' input).
        action_masks: ``(n, 9)`` int8, 1 = the move stays on the grid.
        own_cells: ``(n, 2)`` each UAV's own cell ``(x, y)``.
        neighbours: ``(n, n)`` bool, ``N_i,t`` (the UAVs ``i`` exchanged maps with this step).
        probability: ``(n, W, H)`` fused target-probability maps ``P_i``.
        search_status: ``(n, W, H)`` fused search-status maps ``E_i`` (step last sensed, 0 = never).
        uav_locations: ``(n, W, H)`` fused UAV-location maps ``L_i``.
        filtered: ``(n, W, H)`` each UAV's filtered belief (probability of a target per cell) when
            the scenario keeps one (``belief_filter``), else ``None``.
    """

    config: ScenarioConfig
    t: int
    observations: np.ndarray
    action_masks: np.ndarray
    own_cells: np.ndarray
    neighbours: np.ndarray
    probability: np.ndarray
    search_status: np.ndarray
    uav_locations: np.ndarray
    filtered: np.ndarray | None = None

    @property
    def n_uavs(self) -> int:
        return self.config.n_uavs

    def belief(self, which: str) -> np.ndarray:
        """The target-probability maps ``(n, W, H)`` a controller reads: ``"paper"`` (``P_i``) or
        ``"filter"`` (the filtered belief; a ``ValueError`` when the scenario keeps none)."""
        if which == "paper":
            return self.probability
        if which == "filter":
            if self.filtered is None:
                raise ValueError("this controller reads the filtered belief: run it on a scenario with "
                                 "belief_filter 'local' or 'team' (its registered variant sets it)")
            return self.filtered
        raise ValueError(f"belief must be 'paper' or 'filter', got {which!r}")


@dataclass(frozen=True)
class StateArray:
    """One per-copy array of a world's state: its name, its axes after the copy axis (``uav``,
    ``target``, ``x``, ``y`` sized by the scenario, else a number) and, for an array that ``reset``
    starts at zero, its dtype (``None``: ``reset`` derives it from the episode's start)."""

    name: str
    axes: tuple[str | int, ...]
    zeros: str | None = None
    what: str = ""


#: A world's per-copy state, declared once: ``World.reset`` allocates the zero-started ones and
#: derives the others, ``World.load_copies`` indexes them (all but ``adjacency``, a neighbourhood's,
#: rebuilt), a ``WorldCopy`` reads them. (Beside them: the clock ``t``, the generators, the last
#: step's ``reward_parts`` and, with a filter, ``filter_log_odds``.)
STATE_ARRAYS = (
    StateArray("uav_positions", ("uav", 2), what="each UAV's cell"),
    StateArray("target_positions", ("target", 2), what="continuous target positions in [0, L)"),
    StateArray("target_cells", ("target", 2), what="the cells targets occupy"),
    StateArray("waypoints", ("target", 2), what="random-waypoint motion's goals"),
    StateArray("log_odds", ("uav", "x", "y"), "float64", "each UAV's fused log-odds Q (14)-(16)"),
    StateArray("search_status", ("uav", "x", "y"), "int32", "each UAV's search status E (19)-(20)"),
    StateArray("coverage", ("x", "y"), "int64", "F(x, y): the last step a cell was covered"),
    StateArray("target_observed_steps", ("target",), "int64", "steps each target was observed (7)"),
    StateArray("local_exploration", ("uav",), "float64", "beta_i,t of (37)"),
    StateArray("adjacency", ("uav", "uav"), what="the links N_i,t (read-only)"),
    StateArray("uav_locations", ("uav", "x", "y"), what="each UAV's UAV-location map L (21)-(22)"),
    StateArray("rewards", ("uav",), "float64", "the last step's rewards (38)"),
    StateArray("masks", ("uav", 9), what="each UAV's action mask"),
)
#: The per-copy arrays a ``WorldCopy`` reads (copy ``b`` of each).
COPY_ARRAYS = tuple(a.name for a in STATE_ARRAYS)
class WorldCopy:
    """Copy ``b`` of a ``World`` read as one episode (a view: it follows the world as it steps).

    Every array of ``COPY_ARRAYS`` without the copy axis (``uav_positions`` ``(n, 2)``, maps
    ``(n, W, H)``, ...), ``t``, ``config``, ``reward_parts``, and the world's views
    for this copy: ``observations()``, ``global_state()``, ``agent_states()``, ``probability()``,
    ``knowledge()`` and ``metrics()``. What the env, the renderer and per-step hooks read.
    """

    __slots__ = ("parent", "index", "config")  # a view: the arrays are read from the world, never set here

    def __init__(self, world, b: int):  # a uav_marl.sim.world.World (which imports this module)
        self.parent, self.index, self.config = world, int(b), world.config  # parent: the whole World

    def __getattr__(self, name: str):
        if name in COPY_ARRAYS:
            return getattr(self.parent, name)[self.index]
        raise AttributeError(f"{type(self).__name__} has no attribute {name!r}")

    @property
    def t(self) -> int:
        return self.parent.t

    @property
    def timings(self) -> dict[str, float] | None:
        return self.parent.timings

    @timings.setter
    def timings(self, value: dict[str, float] | None) -> None:
        self.parent.timings = value

    @property
    def reward_parts(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return tuple(part[self.index] for part in self.parent.reward_parts)

    def observations(self) -> np.ndarray:
        return self.parent.observations()[self.index]

    def global_state(self) -> np.ndarray:
        return self.parent.global_state()[self.index]

    def agent_states(self) -> np.ndarray:
        return self.parent.agent_states()[self.index]

    def probability(self) -> np.ndarray:
        return belief.probability_from_log_odds(self.log_odds)

    def filtered_probability(self) -> np.ndarray | None:
        return self.parent.filtered_probability(self.index)

    def knowledge(self, observations: np.ndarray | None = None) -> TeamKnowledge:
        return self.parent.knowledge(self.index, observations)

    def metrics(self) -> dict:
        return self.parent.metrics(self.index)
