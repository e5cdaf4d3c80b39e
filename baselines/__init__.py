"""Hand-written controllers (``docs/baselines.md``), all answering ``predict`` like an SB3 model.

``random``, ``acmommt``, ``aco`` (the paper's baselines) and ``lawnmower``, ``greedy`` (beyond the
paper). Each takes its numeric parameters from a small frozen dataclass (``Controller.Params``)
whose defaults are ``docs/baselines.md``'s, so the tuner can search them. The list of controllers is
``uav_marl.methods.registry`` (``registry.names("heuristic")``): register a new one there.
"""

from baselines.base import Controller


def make_controller(name: str, params=None) -> Controller:
    """The registered heuristic ``name`` with ``params`` (a dict or its Params instance)."""
    from uav_marl.methods import registry

    spec = registry.get(name)
    if spec.learned:
        raise ValueError(f"{name} is a learned method, not a controller")
    if params is not None and not isinstance(params, dict):
        return registry.resolve(spec.predictor)(params)
    return spec.make_predictor(params)


__all__ = ["Controller", "make_controller"]
