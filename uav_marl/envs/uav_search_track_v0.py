"""The environment under a versioned name, as PettingZoo's environments are (``pistonball_v6``)::

    from uav_marl.envs import uav_search_track_v0

    env = uav_search_track_v0.parallel_env("train", channels_last=True, mask_in_observation=True)

``v0`` is this observation, action and reward interface; a change to any of them gets a new
version. ``env`` (AEC, order enforced), ``parallel_env`` and ``raw_env`` (AEC, unwrapped) take a
scenario (``ScenarioConfig`` or a ``SCENARIOS`` name) and keyword overrides.
"""

from uav_marl.envs.search_track import UavSearchTrackEnv, env, parallel_env, raw_env

__all__ = ["UavSearchTrackEnv", "env", "parallel_env", "raw_env"]
