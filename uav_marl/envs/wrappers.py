"""PettingZoo wrappers of this suite, versioned in PettingZoo's and SuperSuit's style (``_v0``).

``action_mask_observation_v0`` moves each agent's ``action_mask`` from ``infos`` into its
observation, ``{"observation": ..., "action_mask": int8 (9,)}``, for the clients that read the mask
only there (TorchRL's ``MaskedCategorical``, Tianshou, RLlib's action-masking module). The env's own
``mask_in_observation=True`` gives the same keys, but a ``Dict`` observation stops SuperSuit's
observation wrappers (``frame_stack_v2``, ``normalize_obs_v0``, ``dtype_v0``, ``flatten_v0``,
``pad_observations_v0`` take a ``Box``); this wrapper goes last, after them::

    import supersuit as ss
    from uav_marl import parallel_env
    from uav_marl.envs.wrappers import action_mask_observation_v0

    env = parallel_env("train")                          # windows (3, 7, 7), channel first
    env = ss.frame_stack_v2(env, 4, stack_dim=0)          # (12, 7, 7): stack along the channels
    env = action_mask_observation_v0(env)                 # {"observation": (12, 7, 7), "action_mask": (9,)}

The mask is always the current step's (SuperSuit's wrappers pass ``infos`` through untouched).
On the default channel-first layout ``frame_stack_v2``'s default ``stack_dim=-1`` stacks along the
window's y axis, ``(3, 7, 28)``, which PettingZoo's API tests do not catch: pass ``stack_dim=0``,
or make the env with ``channels_last=True`` and keep the default.

Both forms are wrapped: a ``ParallelEnv`` (``parallel_env``) and an ``AECEnv`` (``env``).
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.utils.wrappers import BaseParallelWrapper, BaseWrapper

from uav_marl.sim.grid import N_ACTIONS

#: The ``action_mask`` entry of the wrapped observation space (as the env's ``mask_in_observation``).
MASK_SPACE = spaces.Box(0, 1, (N_ACTIONS,), dtype=np.int8)


def _mask_of(infos: dict, agent: str) -> np.ndarray:
    try:
        mask = infos[agent]["action_mask"]
    except KeyError:
        raise KeyError(f"action_mask_observation_v0: infos[{agent!r}] has no 'action_mask'; wrap an env of "
                       "this suite (or one whose infos carry the mask), after SuperSuit's wrappers") from None
    return np.asarray(mask, dtype=np.int8).copy()


def _dict_space(wrapper, agent: str) -> spaces.Dict:
    """The wrapped space of ``agent``, the same object on every call (PettingZoo's API test asks it)."""
    cache = wrapper.__dict__.setdefault("_mask_spaces", {})
    if agent not in cache:
        cache[agent] = _with_mask(wrapper.env.observation_space(agent))
    return cache[agent]


def _with_mask(inner: spaces.Space) -> spaces.Dict:
    if isinstance(inner, spaces.Dict):
        raise TypeError("action_mask_observation_v0: the observation is already a Dict (made with "
                        "mask_in_observation=True?); wrap the env's Box observation instead")
    return spaces.Dict({"observation": inner, "action_mask": MASK_SPACE})


class ActionMaskObservationParallel(BaseParallelWrapper):
    """``action_mask_observation_v0`` of a ``ParallelEnv``."""

    def observation_space(self, agent):
        return _dict_space(self, agent)

    def _wrap(self, obs: dict, infos: dict) -> dict:
        return {a: {"observation": o, "action_mask": _mask_of(infos, a)} for a, o in obs.items()}

    def reset(self, seed=None, options=None):
        obs, infos = self.env.reset(seed=seed, options=options)
        return self._wrap(obs, infos), infos

    def step(self, actions):
        obs, rewards, terms, truncs, infos = self.env.step(actions)
        return self._wrap(obs, infos), rewards, terms, truncs, infos


class ActionMaskObservationAEC(BaseWrapper):
    """``action_mask_observation_v0`` of an ``AECEnv``: ``observe`` and ``last`` carry the mask."""

    def observation_space(self, agent):
        return _dict_space(self, agent)

    def observe(self, agent):
        obs = self.env.observe(agent)
        return None if obs is None else {"observation": obs, "action_mask": _mask_of(self.infos, agent)}


def action_mask_observation_v0(env):
    """``env`` (parallel or AEC) with ``infos[agent]["action_mask"]`` also in its observation, as
    ``{"observation": <the wrapped observation>, "action_mask": int8 (9,)}``; see the module."""
    if isinstance(env, ParallelEnv):
        return ActionMaskObservationParallel(env)
    if isinstance(env, AECEnv):
        return ActionMaskObservationAEC(env)
    raise TypeError(f"action_mask_observation_v0 wraps a PettingZoo ParallelEnv or AECEnv, got {type(env).__name__}")
