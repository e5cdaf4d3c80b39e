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


#: The per-copy arrays a ``WorldCopy`` reads (copy ``b`` of each).
COPY_ARRAYS = ("uav_positions", "target_positions", "target_cells", "waypoints", "log_odds", "search_status",
               "coverage", "target_observed_steps", "local_exploration", "adjacency", "uav_locations", "rewards",
               "masks")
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
