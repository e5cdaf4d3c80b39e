"""Hand-written controllers (``shared/BASELINES.md``), all answering ``predict`` like an SB3 model.

``random``, ``acmommt``, ``aco`` (the paper's baselines) and ``lawnmower``, ``greedy`` (beyond the
paper). Each takes its numeric parameters from a small frozen dataclass (``Controller.Params``)
whose defaults are BASELINES.md's, so the tuner can search them.
"""

from baselines.acmommt import ACMOMMTController
from baselines.aco import ACOController
from baselines.base import Controller, RandomController
from baselines.greedy import GreedyController
from baselines.lawnmower import LawnmowerController

CONTROLLERS: dict[str, type[Controller]] = {
    c.name: c
    for c in (RandomController, ACMOMMTController, ACOController, LawnmowerController, GreedyController)
}


def make_controller(name: str, params=None) -> Controller:
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; choose from {', '.join(CONTROLLERS)}")
    return CONTROLLERS[name](params)


__all__ = ["CONTROLLERS", "Controller", "make_controller"]
