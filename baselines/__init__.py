"""Hand-written controllers (BASELINES.md), all answering ``predict`` like an SB3 model."""

from baselines.base import Controller, RandomController

CONTROLLERS: dict[str, type[Controller]] = {
    "random": RandomController,
}


def make_controller(name: str, params=None) -> Controller:
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; choose from {', '.join(CONTROLLERS)}")
    return CONTROLLERS[name](params)


__all__ = ["CONTROLLERS", "Controller", "make_controller"]
