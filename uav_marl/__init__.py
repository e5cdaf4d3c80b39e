"""uav-marl: multi-UAV cooperative search and tracking of moving targets (Su & Qian 2023).

Public entry points: ``ScenarioConfig``, ``SCENARIOS``, ``parallel_env``, ``env``, the
``belief`` module (the paper's Section 4 update as pure array functions) and
``action_mask_observation_v0`` (the mask in the observation, after SuperSuit's wrappers); the SB3
route is ``uav_marl.vec_env.sb3_vec_env`` (not imported here: it imports SB3 and torch).
``uav_marl.env`` is the module ``uav_marl/env.py``, callable as the AEC constructor.
"""

from uav_marl import belief, env
from uav_marl.config import SCENARIOS, ScenarioConfig, get_scenario, make_config
from uav_marl.env import UavSearchTrackEnv, parallel_env
from uav_marl.wrappers import action_mask_observation_v0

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
]
__version__ = "0.2.0"
