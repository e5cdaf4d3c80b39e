"""PettingZoo layer over ``uav_marl.sim.world.World``: the env holds a world of one copy and reads
copy 0 (``env.world`` is that copy, a ``WorldCopy``).

``parallel_env`` is the native form; ``env`` is the AEC form through PettingZoo's conversion.

``uav_marl.env`` names both this module (``uav_marl.envs.search_track``, under its flat-layout
name) and, as the package's entry point, the function ``env``: the module is callable,
``uav_marl.env("train")`` is ``uav_marl.env.env("train")``, and ``import uav_marl.env as E`` gives
the module (``E.UavSearchTrackEnv``, ``E.parallel_env``) for patching and subclassing.
"""

from __future__ import annotations

import sys
import types
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec, parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from uav_marl.sim.belief import probability_from_log_odds
from uav_marl.sim.config import ScenarioConfig, make_config
from uav_marl.sim.grid import (
    N_ACTIONS,
    check_team_actions,
    claims_channel,
    observation_channels,
    scatter_claims,
    state_channels,
)
from uav_marl.sim.world import TeamKnowledge, World, first_episode_entropy

RENDER_MODES = ("human", "rgb_array")


class UavSearchTrackEnv(ParallelEnv):
    """Multi-UAV cooperative search and tracking of moving targets (Su & Qian 2023).

    Agents ``uav_0 .. uav_{N-1}``. Each observes a ``(3, obs_size, obs_size)`` window of its own
    cognitive maps (target probability, search status / t, UAV locations; more channels with the
    ``obs_summary`` / ``obs_clock`` variants, ``grid.observation_channels``), indexed
    ``[channel, x, y]`` with itself at the centre; acts with ``Discrete(9)`` (0 = stay, then N, NE,
    E, SE, S, SW, W, NW with N = +y). ``infos[agent]["action_mask"]`` marks the on-grid moves.
    Episodes never terminate; all agents are truncated after ``max_steps``.

    Layouts for other libraries (defaults: the paper's, unchanged): ``channels_last=True`` gives
    windows ``(obs_size, obs_size, C)`` and states ``(W, H, C)`` (Gymnasium's image convention);
    ``mask_in_observation=True`` gives ``{"observation": window, "action_mask": int8 (9,)}``
    observations, PettingZoo's key names (the mask stays in ``infos`` too).
    """

    metadata = {"name": "uav_search_track_v0", "render_modes": list(RENDER_MODES), "render_fps": 5,
                "is_parallelizable": True}

    def __init__(
        self,
        config: ScenarioConfig | str | None = None,
        render_mode: str | None = None,
        render_agent: str | None = None,
        channels_last: bool = False,
        mask_in_observation: bool = False,
        **overrides: Any,
    ):
        for name, value in (("channels_last", channels_last), ("mask_in_observation", mask_in_observation)):
            if not isinstance(value, (bool, np.bool_)):
                raise TypeError(f"{name} must be True or False, got {value!r}")
        self.channels_last, self.mask_in_observation = bool(channels_last), bool(mask_in_observation)
        self.config = make_config(config, **overrides)
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be one of {RENDER_MODES} or None, got {render_mode!r}")
        self.render_mode = render_mode
        c = self.config
        self.possible_agents = [f"uav_{i}" for i in range(c.n_uavs)]
        self.agent_name_mapping = {a: i for i, a in enumerate(self.possible_agents)}
        if render_agent is not None and render_agent not in self.agent_name_mapping:
            raise ValueError(f"render_agent must be one of {self.possible_agents} or None")
        self.render_agent = render_agent
        #: A line above every rendered frame's step and metrics (e.g. the method, model and seed).
        self.render_caption: str | None = None
        obs_space = spaces.Box(0.0, 1.0, self._layout((observation_channels(c), c.obs_size, c.obs_size)),
                               dtype=np.float32)
        if self.mask_in_observation:
            obs_space = spaces.Dict({"observation": obs_space,
                                     "action_mask": spaces.Box(0, 1, (N_ACTIONS,), dtype=np.int8)})
        self.observation_spaces = {a: obs_space for a in self.possible_agents}
        self.action_spaces = {a: spaces.Discrete(N_ACTIONS) for a in self.possible_agents}
        sc = state_channels(c)
        self.state_space = spaces.Box(0.0, 1.0, self._layout((sc, c.width, c.height)), dtype=np.float32)
        self.agent_state_space = spaces.Box(0.0, 1.0, self._layout((sc + 1, c.width, c.height)), dtype=np.float32)
        self._world = World(c, batch=1)
        #: The env's episode: copy 0 of its one-copy world (arrays without the copy axis).
        self.world = self._world.copy(0)
        self._seed_rng: np.random.Generator | None = None
        self._episode_entropy: int | None = None
        self.agents: list[str] = []
        self._renderer = None

    # ------------------------------------------------------------------ spaces
    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        return self.action_spaces[agent]

    # ------------------------------------------------------------------ API
    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
                raise ValueError(f"reset seed must be a non-negative integer or None, got {seed!r}")
            self._seed_rng = np.random.default_rng(seed)
        elif self._seed_rng is None:
            self._seed_rng = np.random.default_rng()
        # Each reset draws its episode's entropy from the seeded stream: reset(seed=s) fixes the
        # episode and every later reset() without a seed.
        self._episode_entropy = first_episode_entropy(self._seed_rng)
        self._world.reset([np.random.SeedSequence(self._episode_entropy)], options)
        self.agents = self.possible_agents[:]
        return self._observations(), self._infos()

    def episode_start_state(self) -> dict[str, Any]:
        """What restarts the current episode from its first step (``reset_to``): its entropy and
        the seed stream's state after drawing it; JSON-serialisable. An episode reset with
        ``options`` (fixed positions) is not covered."""
        self._require_reset("episode_start_state")
        return {"entropy": self._episode_entropy, "seed_stream": self._seed_rng.bit_generator.state}

    def reset_to(self, state: dict[str, Any]):
        """``reset`` to the first step of the episode ``state`` (from ``episode_start_state``)
        describes, with the seed stream where it was: the next ``reset()`` draws the same episode
        as it would have. Returns ``(observations, infos)``."""
        self._seed_rng = np.random.default_rng()
        self._seed_rng.bit_generator.state = state["seed_stream"]
        self._episode_entropy = int(state["entropy"])
        self._world.reset([np.random.SeedSequence(self._episode_entropy)], None)
        self.agents = self.possible_agents[:]
        return self._observations(), self._infos()

    def step(self, actions: dict[str, Any]):
        """PettingZoo's parallel step. ``actions`` maps agents to integers in 0..8; an agent left out
        of the dict stays where it is (action 0)."""
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        if not isinstance(actions, dict):
            raise TypeError(f"actions must be a dict {{agent: action}}, got {type(actions).__name__}")
        act = np.zeros(self.config.n_uavs, dtype=np.int64)  # agents without an action stay
        for agent, action in actions.items():
            if agent not in self.agent_name_mapping:
                raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}")
            try:
                value = int(action)
            except (TypeError, ValueError, OverflowError):
                value = -1
            if value != action or not 0 <= value < N_ACTIONS:
                raise ValueError(f"action of {agent} must be an integer in 0..8, got {action!r}")
            act[self.agent_name_mapping[agent]] = value
        self._world.step(act[None], check=False)  # checked above
        observations = self._observations()
        rewards = dict(zip(self.agents, self._world.rewards[0].tolist()))
        terminations = dict.fromkeys(self.agents, False)
        done = self._world.t >= self.config.max_steps
        truncations = dict.fromkeys(self.agents, done)
        infos = self._infos()
        if done:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def step_team(self, actions: np.ndarray) -> np.ndarray:
        """``step`` for a team-level controller: one action per UAV as an int array ``(n_uavs,)``
        (index ``i`` = ``uav_i``), rewards back as a float array; no per-agent dicts are built.

        Observations, masks and knowledge are then read off ``knowledge()`` (or ``world``).
        """
        if not self.agents:
            raise RuntimeError("step_team() called on a finished episode; call reset() first")
        act = check_team_actions(actions, self.config.n_uavs)
        self._world.step(act[None], check=False)  # checked above
        if self.world.t >= self.config.max_steps:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return self.world.rewards.copy()

    def _layout(self, shape: tuple[int, int, int]) -> tuple[int, int, int]:
        return (shape[1], shape[2], shape[0]) if self.channels_last else shape

    def _to_layout(self, array: np.ndarray) -> np.ndarray:
        """Channels-first ``(..., C, A, B)`` arrays of the world in this env's layout."""
        return np.ascontiguousarray(np.moveaxis(array, -3, -1)) if self.channels_last else array

    def _observations(self) -> dict[str, Any]:
        obs = self._to_layout(self._world.observations()[0])
        if self.mask_in_observation:
            masks = self._world.masks[0]
            return {a: {"observation": obs[i], "action_mask": masks[i].copy()}
                    for i, a in enumerate(self.possible_agents)}
        return {a: obs[i] for i, a in enumerate(self.possible_agents)}

    def _infos(self) -> dict[str, dict]:
        masks = self._world.masks[0]
        return {a: {"action_mask": masks[i].copy()} for i, a in enumerate(self.possible_agents)}

    def _require_reset(self, what: str) -> None:
        if not hasattr(self.world, "uav_positions"):
            raise RuntimeError(f"{what}() called before reset(); call reset() first")

    def state(self) -> np.ndarray:
        """Global state ``(3, W, H)``: true targets, ``F / max(t, 1)``, all UAV cells (and the clock
        with ``obs_clock``)."""
        self._require_reset("state")
        return self._to_layout(self.world.global_state())

    def agent_state(self, agent: str) -> np.ndarray:
        """Agent-specific global state ``(4, W, H)`` (5 with ``obs_clock``): ``state()`` plus a one-hot
        of the own cell (last)."""
        self._require_reset("agent_state")
        return self.agent_states()[self.agent_name_mapping[agent]]

    def agent_states(self) -> np.ndarray:
        """All agents' states at once, ``(n_uavs, 4, W, H)`` (``(n_uavs, W, H, 4)`` channels last)."""
        return self._to_layout(self.world.agent_states())

    def claim_index(self) -> np.ndarray:
        """int64 ``(n_uavs, n_uavs, 9)``: ``obs_claims``'s lookup table this step (``World.claim_index``):
        with ``grid.scatter_claims`` and the team's actions, the channel each UAV reads when the
        UAVs decide in index order (the env itself leaves the channel 0)."""
        self._require_reset("claim_index")
        return self.world.parent.claim_index()[self.world.index]

    # ------------------------------------------------------------------ ground truth (read-only)
    @property
    def uav_positions(self) -> np.ndarray:
        view = self.world.uav_positions.view()
        view.flags.writeable = False
        return view

    @property
    def target_cells(self) -> np.ndarray:
        view = self.world.target_cells
        view.flags.writeable = False
        return view

    @property
    def t(self) -> int:
        return self.world.t

    def metrics(self) -> dict[str, Any]:
        """Observation rate, exploration rate, per-target rates and their std, over the steps taken."""
        self._require_reset("metrics")
        return self.world.metrics()

    def cognitive_maps(self, agent: str) -> dict[str, np.ndarray]:
        """The UAV's own full-grid maps (copies): ``probability`` P_i, ``search_status`` E_i (the
        last step each cell was known to be sensed, 0 = never), ``uav_locations`` L_i, and with a
        ``belief_filter`` its ``filtered`` belief (the probability of a target per cell)."""
        i = self.agent_name_mapping[agent]
        maps = {
            "probability": probability_from_log_odds(self.world.log_odds[i]),
            "search_status": self.world.search_status[i].copy(),
            "uav_locations": self.world.uav_locations[i].copy(),
        }
        filtered = self.world.filtered_probability()
        if filtered is not None:
            maps["filtered"] = filtered[i].copy()
        return maps

    def knowledge(self) -> TeamKnowledge:
        """What each UAV knows now, stacked over UAVs (row ``i`` is UAV ``i``'s own knowledge).

        This is the observation that decentralised controllers decide from: no target truth.
        """
        self._require_reset("knowledge")
        return self.world.knowledge()

    # ------------------------------------------------------------------ rendering
    def render(self):
        if self.render_mode is None:  # as Gymnasium's envs do: a warning, no frame
            gymnasium.logger.warn("render() called without a render_mode; make the env with "
                                  "render_mode='rgb_array' (or 'human') to get frames")
            return None
        self._require_reset("render")
        from uav_marl.sim.render import Renderer

        if self._renderer is None:
            self._renderer = Renderer(self.world, self.render_agent, fps=self.metadata["render_fps"])
        frame = self._renderer.draw(self.render_caption)
        if self.render_mode == "rgb_array":
            return frame
        self._renderer.show()
        return None

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def parallel_env(config: ScenarioConfig | str | None = None, render_mode: str | None = None, **overrides):
    """The PettingZoo ``ParallelEnv``; ``config`` a ``ScenarioConfig`` or a ``SCENARIOS`` name,
    ``overrides`` any ``ScenarioConfig`` field, or ``render_agent``, ``channels_last``,
    ``mask_in_observation`` (``UavSearchTrackEnv``)."""
    return UavSearchTrackEnv(config, render_mode=render_mode, **overrides)


class ClaimsAecWrapper(parallel_to_aec_wrapper):
    """PettingZoo's AEC conversion with ``obs_claims``'s channel filled (what ``env`` and ``raw_env``
    build when the channel is on): the agents act in index order, so ``observe(agent)`` marks the
    cells that the lower-index agents linked with it chose earlier in this cycle (an agent yet to act
    claims nothing; an unavailable move stays). The route for libraries that train on AEC envs;
    the parallel form leaves the channel 0."""

    def observe(self, agent):
        obs = super().observe(agent)
        par = self.env
        if not par.agents or agent not in par.agents:
            return obs
        order = par.possible_agents
        turn = order.index(self.agent_selection)  # the agents before it have acted this cycle
        index = par.claim_index()[order.index(agent)].copy()  # (n, 9)
        index[turn:] = -1
        team = np.array([self._actions[a] if j < turn else 0 for j, a in enumerate(order)], dtype=np.int64)
        size = par.config.obs_size
        marks = scatter_claims(index, team, size * size).reshape(size, size)
        window = (obs["observation"] if par.mask_in_observation else obs).copy()
        channel = claims_channel(par.config)
        if par.channels_last:
            window[..., channel] = marks
        else:
            window[channel] = marks
        return {**obs, "observation": window} if par.mask_in_observation else window


def raw_env(config: ScenarioConfig | str | None = None, render_mode: str | None = None, **overrides):
    """The AEC form without PettingZoo's order-enforcing wrapper (PettingZoo's ``raw_env``);
    ``ClaimsAecWrapper`` with ``obs_claims``."""
    par = parallel_env(config, render_mode=render_mode, **overrides)
    return ClaimsAecWrapper(par) if par.config.obs_claims else parallel_to_aec_wrapper(par)


def env(config: ScenarioConfig | str | None = None, render_mode: str | None = None, **overrides):
    """The AEC form of ``parallel_env`` (PettingZoo's ``parallel_to_aec``, order enforced; with
    ``obs_claims``, over ``ClaimsAecWrapper``)."""
    par = parallel_env(config, render_mode=render_mode, **overrides)
    if par.config.obs_claims:
        return OrderEnforcingWrapper(ClaimsAecWrapper(par))
    return parallel_to_aec(par)


class _CallableModule(types.ModuleType):
    """This module's type: calling it calls ``env`` (see the module docstring)."""

    def __call__(self, config: ScenarioConfig | str | None = None, render_mode: str | None = None, **overrides):
        return env(config, render_mode=render_mode, **overrides)

    def __reduce__(self):  # pickled by name, as a function is (``functools.partial(uav_marl.envs.search_track, ...)``)
        import importlib

        return importlib.import_module, (self.__name__,)


sys.modules[__name__].__class__ = _CallableModule
