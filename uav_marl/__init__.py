"""uav-marl: multi-UAV cooperative search and tracking of moving targets (Su & Qian 2023).

Public entry points: ``ScenarioConfig``, ``SCENARIOS``, ``parallel_env``, ``env``, the
``belief`` module (the paper's Section 4 update as pure array functions) and
``action_mask_observation_v0`` (the mask in the observation, after SuperSuit's wrappers); the SB3
route is ``uav_marl.envs.vec_env.sb3_vec_env`` (not imported here: it imports SB3 and torch).
``uav_marl.env`` is the module ``uav_marl/envs/search_track.py``, callable as the AEC constructor.

The package is in folders by concern: ``common`` (errors, paths, locks, seeds), ``sim`` (the
simulator), ``methods`` (the registry and its catalogue), ``envs`` (PettingZoo, SB3), ``policy``
(networks, shipped policies), ``bench`` (the evaluation harness), ``learn`` (training) and
``experiments``; ``MOVED`` maps the flat layout's module names to their places.
"""

import importlib
import importlib.abc
import importlib.util
import sys
import warnings

#: Where each module of the flat layout (0.2 and before) lives now: ``import uav_marl.world`` and
#: ``from uav_marl.registry import register`` keep working (with a ``DeprecationWarning``), and name
#: the same module object as the new path, so plugins, pickles and scripts written against the old
#: layout load unchanged.
MOVED = {
    "errors": "common.errors", "paths": "common.paths", "threads": "common.threads", "locks": "common.locks",
    "memory": "common.memory", "seeds": "common.seeds",
    "config": "sim.config", "grid": "sim.grid", "belief": "sim.belief", "rewards": "sim.rewards",
    "metrics": "sim.metrics", "world": "sim.world", "render": "sim.render", "rollout": "sim.rollout",
    "registry": "methods.registry",
    "env": "envs.search_track", "wrappers": "envs.wrappers", "uav_search_track_v0": "envs.uav_search_track_v0",
    "vec_env": "envs.vec_env",
    "policies": "policy.networks", "predictors": "policy.predictors",
    "harness": "bench.harness", "runner": "bench.runner", "store": "bench.store", "stats": "bench.stats",
    "plots": "bench.plots", "evaluation": "bench",
    "runs": "learn.runs", "callbacks": "learn.callbacks", "imitation": "learn.imitation", "improve": "learn.improve",
    "learning": "learn.train",
    "convergence": "experiments.convergence", "ablation": "experiments.ablation", "figures": "experiments.figures",
    "report": "experiments.report", "ceiling": "experiments.ceiling",
}
#: Public names that stay where they were without a warning.
_PUBLIC = {"env", "belief", "uav_search_track_v0"}


class _MovedModules(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Answers an old module path with the module at its new one (the same object)."""

    def find_spec(self, fullname, path=None, target=None):
        prefix, _, old = fullname.partition(".")
        if prefix == __name__ and old in MOVED:
            return importlib.util.spec_from_loader(fullname, self)
        return None

    def create_module(self, spec):
        old = spec.name.partition(".")[2]
        if old not in _PUBLIC:
            warnings.warn(f"{spec.name} moved to {__name__}.{MOVED[old]} in uav-marl 0.3; import it from there",
                          DeprecationWarning, stacklevel=3)
        module = importlib.import_module(f"{__name__}.{MOVED[old]}")
        self._own = module.__spec__, module.__loader__
        return module

    def exec_module(self, module):  # already executed at its new path: give it back its own spec
        module.__spec__, module.__loader__ = self._own


if not any(isinstance(finder, _MovedModules) for finder in sys.meta_path):
    sys.meta_path.insert(0, _MovedModules())  # first: an old name never finds a stale file

from uav_marl.envs import search_track as env  # noqa: E402
from uav_marl.envs import uav_search_track_v0  # noqa: E402
from uav_marl.envs.search_track import UavSearchTrackEnv, parallel_env  # noqa: E402
from uav_marl.envs.wrappers import action_mask_observation_v0  # noqa: E402
from uav_marl.sim import belief  # noqa: E402
from uav_marl.sim.config import SCENARIOS, ScenarioConfig, get_scenario, make_config  # noqa: E402

__all__ = [
    "SCENARIOS",
    "ScenarioConfig",
    "UavSearchTrackEnv",
    "action_mask_observation_v0",
    "belief",
    "env",
    "get_scenario",
    "make_config",
    "parallel_env",
    "uav_search_track_v0",
]
__version__ = "0.3.0"
