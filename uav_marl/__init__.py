"""uav-marl: multi-UAV cooperative search and tracking of moving targets (Su & Qian 2023).

Public entry points: ``ScenarioConfig``, ``SCENARIOS``, ``parallel_env``, ``env`` and the
``belief`` module (the paper's Section 4 update as pure array functions).
"""

from uav_marl import belief
from uav_marl.config import SCENARIOS, ScenarioConfig, get_scenario, make_config
from uav_marl.env import UavSearchTrackEnv, env, parallel_env

__all__ = [
    "SCENARIOS",
    "ScenarioConfig",
    "UavSearchTrackEnv",
    "belief",
    "env",
    "get_scenario",
    "make_config",
    "parallel_env",
]
__version__ = "0.2.0"
