"""The controller protocol shared by heuristics and learned policies.

A controller acts for the whole team but decides for each UAV only from that UAV's own knowledge
(``uav_marl.envs.search_track.TeamKnowledge``: its own cell, its fused maps, the step, its action mask, its
communication links), never from the simulator's ground truth. Its call is SB3's
``predict(observation, state=None, episode_start=None, deterministic=False) -> (action, state)``
with the team's knowledge as the observation and one action per UAV as the answer, so the
evaluation harness runs heuristics and trained models the same way.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import numpy as np

from uav_marl.methods.registry import build_dataclass
from uav_marl.sim.config import ScenarioConfig
from uav_marl.sim.grid import MOVES, check_team_actions
from uav_marl.sim.world import TeamKnowledge

#: Unit direction of each action (stay = 0 vector).
DIRECTIONS = MOVES / np.maximum(np.linalg.norm(MOVES, axis=1, keepdims=True), 1e-12)


def check_params(cls: type, values: dict[str, Any] | None, owner: str):
    """An instance of the params dataclass ``cls`` from ``values``; unknown keys are named."""
    return build_dataclass(cls, values, owner)


@dataclasses.dataclass(frozen=True)
class NoParams:
    pass


class Controller:
    """Base class: subclasses set ``name``, ``Params`` and implement ``act``.

    A ``Params`` with a ``belief`` field (``"paper"`` or ``"filter"``) says which target-probability
    map the controller reads: with ``"filter"``, ``act`` sees the filtered belief as
    ``knowledge.probability`` (``TeamKnowledge.belief``)."""

    name: ClassVar[str] = "controller"
    Params: ClassVar[type] = NoParams
    #: The UAVs decide in index order, each reading the moves that the earlier UAVs it is linked with
    #: have just chosen (``planner-filter``, ``greedy``): ``act`` then takes ``given``, the moves those
    #: UAVs made instead of its own choices (``predict_given``).
    decides_in_order: ClassVar[bool] = False

    def __init__(self, params: dict[str, Any] | Any | None = None):
        if params is None or isinstance(params, dict):
            self.params = check_params(self.Params, params, self.name)
        else:
            self.params = params
        self.rng = np.random.default_rng(0)
        self.config: ScenarioConfig | None = None

    def reset(self, config: ScenarioConfig, seed: int | np.random.SeedSequence | None = None) -> None:
        """Start an episode of ``config``; ``seed`` seeds the controller's own generator."""
        self.config = config
        self.rng = np.random.default_rng(seed)

    def predict(
        self,
        observation: TeamKnowledge,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, Any]:
        if self.config is None or observation.config != self.config:
            self.reset(observation.config)
        return self._answer(observation, deterministic), state

    def predict_given(self, observation: TeamKnowledge, given: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """The team's actions where each UAV ``i`` decides after the UAVs ``j < i`` made the moves
        ``given`` ``(n,)`` (a learner's, for a DAgger label under ``obs_claims``; an unavailable move
        stays). A controller whose UAVs decide at once answers as ``predict``."""
        if self.config is None or observation.config != self.config:
            self.reset(observation.config)
        given = check_team_actions(given, observation.n_uavs, f"{self.name}: the given moves")
        return self._answer(observation, deterministic, given if self.decides_in_order else None)

    def _answer(self, observation: TeamKnowledge, deterministic: bool, given: np.ndarray | None = None) -> np.ndarray:
        which = getattr(self.params, "belief", "paper")  # a controller that reads the filtered belief
        if which != "paper":
            observation = dataclasses.replace(observation, probability=observation.belief(which))
        acted = self.act(observation, deterministic) if given is None else self.act(observation, deterministic, given)
        return self.safe_actions(acted, observation.action_masks)

    def safe_actions(self, actions, masks: np.ndarray) -> np.ndarray:
        """``act``'s answer checked (one whole number in 0..8 per UAV, else a ``ValueError`` naming
        the controller), an unavailable action replaced by stay (always available)."""
        actions = check_team_actions(actions, len(masks), f"{self.name}.act() output")
        ok = masks[np.arange(len(actions)), actions].astype(bool)
        return np.where(ok, actions, 0)

    def act(self, knowledge: TeamKnowledge, deterministic: bool, given: np.ndarray | None = None) -> np.ndarray:
        """One action per UAV; ``given`` only where ``decides_in_order`` (``predict_given``)."""
        raise NotImplementedError


def best_available_direction(force: np.ndarray, masks: np.ndarray) -> np.ndarray:
    """Per UAV, the available action whose unit direction best aligns with ``force`` ``(n, 2)``.

    Stay scores 0; ties go to the lower index (``np.argmax``).
    """
    scores = force @ DIRECTIONS.T  # (n, 9)
    scores = np.where(masks.astype(bool), scores, -np.inf)
    return np.argmax(scores, axis=1)


class RandomController(Controller):
    """Uniform over the available actions."""

    name = "random"

    def act(self, knowledge: TeamKnowledge, deterministic: bool) -> np.ndarray:
        masks = knowledge.action_masks
        return np.argmax(self.rng.random(masks.shape) * masks, axis=1)
