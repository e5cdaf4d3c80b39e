"""The world as an SB3 vector environment: one slot per agent, several copies, through SuperSuit.

``make_vec_env`` builds ``TrainingEnv`` (the PettingZoo env with dict observations), flattens it with
SuperSuit's ``pettingzoo_env_to_vec_env_v1``, concatenates copies with ``concat_vec_envs_v1``
(``base_class="gymnasium"``) and wraps the result in ``UavVecEnv``, a small SB3 ``VecEnv`` of our own
in place of SuperSuit's SB3 wrapper. It fixes the traps listed in ``docs/baselines.md``:

- truncation at the time limit is reported as ``info["TimeLimit.truncated"] = True`` beside the
  terminal observation, so SB3 bootstraps the value there instead of treating it as termination;
  with ``obs_clock`` (the clock in the observation and the state) it is not: the episode's fixed
  horizon is then part of the task, and its last step is terminal (Pardo et al. 2018);
- ``seed()`` works: the next ``reset`` seeds copy ``i`` with ``seed + i`` (copies would otherwise share
  one generator state, being pickled clones);
- ``action_masks()`` / ``env_method("action_masks")`` / ``has_attr`` answer from the latest infos
  (what sb3-contrib's ``MaskablePPO`` asks for);
- every slot gets its own info dict;
- at the end of an episode each slot's info carries ``episode_metrics`` (that UAV's return, the
  team's observation and exploration rates): the training rollouts' own learning curve.

Each slot's observation is a ``Dict``: ``obs`` (the ``(3, L_o, L_o)`` window), ``action_mask`` (9
floats), for a centralised critic ``state`` (the agent-specific global state ``(4, W, H)``; one more
channel of each with ``obs_clock``) and,
when a run distils a teacher (``uav_marl.learn.imitation``), ``teacher_action``: the action the teacher
heuristic would take in this state, from the same team knowledge, so the rollout buffer keeps it
beside the observation (as it keeps the mask). The policies never read it. With ``obs_claims``,
``claims_index`` (``CLAIMS_KEY``, ``claims_lookup``): the lookup table from which the policy fills
each UAV's claims channel as it decodes the team in index order, and ``fill_claims`` the kept
observations; the teacher's label is then its answer to the learner's earlier moves, given at the
step (``info["teacher_label"]``).
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from uav_marl.envs.search_track import UavSearchTrackEnv
from uav_marl.sim.config import ScenarioConfig
from uav_marl.sim.grid import (
    CLAIMS_KEY,
    N_ACTIONS,
    claims_channel,
    observation_channels,
    scatter_claims,
    state_channels,
)


def training_observation_space(config: ScenarioConfig, include_state: bool = False,
                               teacher: bool = False) -> spaces.Dict:
    """Each slot's observation space (see the module docstring)."""
    c = config
    parts = {
        "obs": spaces.Box(0.0, 1.0, (observation_channels(c), c.obs_size, c.obs_size), dtype=np.float32),
        "action_mask": spaces.Box(0.0, 1.0, (N_ACTIONS,), dtype=np.float32),
    }
    if include_state:
        parts["state"] = spaces.Box(0.0, 1.0, (state_channels(c) + 1, c.width, c.height), dtype=np.float32)
    if teacher:
        parts["teacher_action"] = spaces.Box(0.0, N_ACTIONS - 1, (1,), dtype=np.float32)
    if c.obs_claims:
        size = observation_channels(c) * c.obs_size * c.obs_size
        parts[CLAIMS_KEY] = spaces.Box(-1.0, size - 1.0, (c.n_uavs, N_ACTIONS), dtype=np.float32)
    return spaces.Dict(parts)


def claims_lookup(config: ScenarioConfig, index: np.ndarray) -> np.ndarray:
    """``World.claim_index`` (``(..., n, 9)``, flat indices in a UAV's window) as indices into its
    flattened observation ``(C, L_o, L_o)``: the ``CLAIMS_KEY`` entry of each slot's observation."""
    size = config.obs_size * config.obs_size
    return np.where(index < 0, -1, index + claims_channel(config) * size).astype(np.float32)


class TrainingEnv(ParallelEnv):
    """``UavSearchTrackEnv`` with dict observations for the learned policies."""

    metadata = {"name": "uav_search_track_training_v0", "render_modes": []}

    def __init__(self, config: ScenarioConfig, include_state: bool = False, teacher: str | None = None):
        self.env = UavSearchTrackEnv(config)
        self.config = config
        self.include_state = include_state
        self._teacher = None
        self._teacher_rng = None
        self._teacher_seed: int | None = None
        self._restart: dict[str, Any] | None = None
        if teacher is not None:
            from uav_marl.methods import registry

            self._teacher = registry.get(teacher).make_predictor()
        self.possible_agents = self.env.possible_agents
        self.render_mode = None
        self._space = training_observation_space(config, include_state, teacher is not None)
        self._action_space = spaces.Discrete(N_ACTIONS)

    @property
    def agents(self):
        return self.env.agents

    def observation_space(self, agent):
        return self._space

    def action_space(self, agent):
        return self._action_space

    def _dict_obs(self, obs: dict, infos: dict) -> dict:
        states = self.env.agent_states() if self.include_state else None
        claims = claims_lookup(self.config, self.env.claim_index()) if self.config.obs_claims else None
        labels = None
        if self._teacher is not None:
            if self.env.agents and not self.config.obs_claims:
                labels, _ = self._teacher.predict(self.env.knowledge(), deterministic=True)
                labels = np.asarray(labels, dtype=np.float32)
            else:  # the terminal observation: never acted on, so never labelled; with obs_claims the
                # label is the teacher's answer to the learner's earlier moves, given at the step (step)
                labels = np.zeros(self.config.n_uavs, dtype=np.float32)
        out = {}
        for i, agent in enumerate(self.possible_agents):
            o = {"obs": obs[agent], "action_mask": infos[agent]["action_mask"].astype(np.float32)}
            if states is not None:
                o["state"] = states[i]
            if labels is not None:
                o["teacher_action"] = labels[i : i + 1]
            if claims is not None:
                o[CLAIMS_KEY] = claims[i]
            out[agent] = o
        return out

    def reset(self, seed=None, options=None):
        restart, self._restart = self._restart, None
        if restart is not None:  # the episode a checkpoint recorded, from its first step (seed ignored)
            obs, infos = self.env.reset_to(restart["env"])
        else:
            obs, infos = self.env.reset(seed=seed, options=options)
        self._returns = np.zeros(self.config.n_uavs)
        if self._teacher is not None:  # the teacher's own randomness, seeded with the episodes
            if restart is not None:
                self._teacher_rng = np.random.default_rng()
                self._teacher_rng.bit_generator.state = restart["teacher_stream"]
                self._teacher_seed = int(restart["teacher_seed"])
            else:
                if seed is not None or self._teacher_rng is None:
                    self._teacher_rng = np.random.default_rng(seed)
                self._teacher_seed = int(self._teacher_rng.integers(2**63))
            self._teacher.reset(self.config, seed=self._teacher_seed)
        return self._dict_obs(obs, infos), infos

    def episode_start_state(self) -> dict[str, Any]:
        """What restarts this copy's current episode from its first step (JSON-serialisable): the
        env's (``UavSearchTrackEnv.episode_start_state``) and the teacher's seed and stream."""
        state = {"env": self.env.episode_start_state()}
        if self._teacher is not None:
            state.update(teacher_seed=self._teacher_seed, teacher_stream=self._teacher_rng.bit_generator.state)
        return state

    def restart_at_next_reset(self, state: dict[str, Any] | None) -> None:
        """Make the next ``reset`` (whatever its seed) restart the episode ``state`` describes
        (None: cancel a pending restart)."""
        self._restart = state

    def step(self, actions):
        labels = None
        if self._teacher is not None and self.config.obs_claims:
            # The teacher's action for UAV i after the UAVs j < i made the learner's moves (DAgger's label
            # where the UAVs decide in index order); fill_claims writes it into the observation kept.
            team = np.array([actions.get(agent, 0) for agent in self.possible_agents], dtype=np.int64)
            labels = self._teacher.predict_given(self.env.knowledge(), team)
        obs, rewards, terms, truncs, infos = self.env.step(actions)
        if labels is not None:
            for i, agent in enumerate(self.possible_agents):
                infos[agent]["teacher_label"] = float(labels[i])
        self._returns += np.fromiter(rewards.values(), dtype=np.float64, count=len(rewards))
        if not self.env.agents:  # the episode ended: what the learner just collected, per slot
            m = self.env.metrics()
            for i, agent in enumerate(self.possible_agents):
                infos[agent]["episode_metrics"] = {
                    "mean_uav_return": float(self._returns[i]),  # this UAV's undiscounted return
                    "observation_rate": m["observation_rate"],
                    "exploration_rate": m["exploration_rate"],
                }
        return self._dict_obs(obs, infos), rewards, terms, truncs, infos

    def metrics(self):
        return self.env.metrics()


def fill_claims(obs: dict[str, np.ndarray], actions: np.ndarray, labels: np.ndarray | None = None) -> None:
    """Fill, in place, the claims channel of the slots' observations ``obs`` (one row per slot, each
    step's slots the copies' UAVs in index order, as ``make_vec_env`` lays them out) from the slots'
    actions ``actions``, through ``obs[CLAIMS_KEY]``: what the policy read as it decoded each team in
    index order. With ``labels`` (one per row: the infos' ``teacher_label``, ``TrainingEnv.step``),
    the teacher's answers to those moves go into ``obs["teacher_action"]``."""
    index = np.asarray(obs[CLAIMS_KEY], dtype=np.int64)
    slots, n = index.shape[:2]
    if slots % n:
        raise ValueError(f"fill_claims: {slots} slots are not whole teams of {n} UAVs")
    team = np.repeat(np.asarray(actions, dtype=np.int64).reshape(slots // n, n), n, axis=0)
    window = obs["obs"]
    marks = scatter_claims(index, team, int(np.prod(window.shape[1:]))).reshape(window.shape)
    np.maximum(window, marks, out=window)
    if labels is not None:
        obs["teacher_action"][:, 0] = labels


def make_vec_env(config: ScenarioConfig, n_copies: int, include_state: bool = False,
                 teacher: str | None = None) -> UavVecEnv:
    import supersuit as ss

    markov = ss.pettingzoo_env_to_vec_env_v1(TrainingEnv(config, include_state, teacher))
    concat = ss.concat_vec_envs_v1(markov, n_copies, num_cpus=0, base_class="gymnasium")
    return UavVecEnv(concat, n_agents=config.n_uavs, finite_horizon=config.obs_clock)


def sb3_vec_env(env, n_copies: int = 1, finite_horizon: bool = False) -> UavVecEnv:
    """A PettingZoo parallel env of this suite (as made by ``parallel_env``, with SuperSuit's
    wrappers on it or not) as an SB3 ``VecEnv``, one slot per agent and ``n_copies`` copies: the
    route for SB3 users. It is ``UavVecEnv`` over SuperSuit's ``pettingzoo_env_to_vec_env_v1`` and
    ``concat_vec_envs_v1``, so ``seed``, ``TimeLimit.truncated``, ``has_attr`` / ``env_method`` /
    ``action_masks`` answer as sb3-contrib's ``MaskablePPO`` needs (SuperSuit's own SB3 wrapper
    answers none of them). ``env`` may also be a vec env SuperSuit already built with ``num_cpus=0``
    (``concat_vec_envs_v1(..., base_class="gymnasium")`` or ``"stable_baselines3"``), which is then
    wrapped as it is. ``finite_horizon=True``: the time limit ends the task (no bootstrap past it).
    Off-grid moves are masked only by an algorithm that reads ``action_masks()`` (``MaskablePPO``);
    plain ``PPO`` never sees the mask."""
    import supersuit as ss
    from supersuit.vector import ConcatVecEnv, MarkovVectorEnv, ProcConcatVec
    from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper

    if isinstance(env, SB3VecEnvWrapper):
        env = env.venv
    if isinstance(env, ParallelEnv):
        if isinstance(n_copies, bool) or not isinstance(n_copies, (int, np.integer)) or n_copies < 1:
            raise ValueError(f"n_copies must be a positive integer, got {n_copies!r}")
        n_agents = len(env.possible_agents)
        env = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(env), int(n_copies), num_cpus=0,
                                    base_class="gymnasium")
    elif isinstance(env, ProcConcatVec):
        raise TypeError("sb3_vec_env: a vec env made with num_cpus > 0 returns its infos nested by process "
                        "(docs/baselines.md); build it with num_cpus=0, or pass the PettingZoo env")
    elif isinstance(env, (ConcatVecEnv, MarkovVectorEnv)):
        n_agents = None
    else:
        raise TypeError("sb3_vec_env takes a PettingZoo ParallelEnv (parallel_env(...)) or a vec env made by "
                        f"SuperSuit's concat_vec_envs_v1, got {type(env).__name__}")
    return UavVecEnv(env, n_agents=n_agents, finite_horizon=finite_horizon)


def base_vec_env(venv):
    """The vec env under SB3's wrappers (``VecNormalize``, ``VecMonitor``, ...)."""
    from stable_baselines3.common.vec_env import VecEnvWrapper

    while isinstance(venv, VecEnvWrapper):
        venv = venv.venv
    return venv


class UavVecEnv(VecEnv):
    """SB3 ``VecEnv`` over SuperSuit's ``ConcatVecEnv`` (see the module docstring)."""

    def __init__(self, venv, n_agents: int | None = None, finite_horizon: bool = False):
        self.venv = venv
        self.n_agents = n_agents
        #: The time limit ends the task (no ``TimeLimit.truncated``, so no bootstrap past it).
        self.finite_horizon = finite_horizon
        super().__init__(venv.num_envs, venv.observation_space, venv.action_space)
        self._actions = None
        self._masks = np.ones((self.num_envs, N_ACTIONS), dtype=np.int8)
        self.render_mode = None

    # -- seeding and reset
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        if seed is None:
            seed = int(np.random.SeedSequence().generate_state(1)[0])
        self._seeds = [seed + i for i in range(self.num_envs)]
        return self._seeds

    def reset(self):
        base = self._seeds[0] if self._seeds and self._seeds[0] is not None else None
        # ConcatVecEnv gives copy i the seed base + i (base stepped by copies, not slots).
        obs, infos = self.venv.reset(seed=base)
        self._reset_seeds()
        self.reset_infos = [dict(i) for i in infos]
        self._store_masks(self.reset_infos)
        return obs

    def _store_masks(self, infos) -> None:
        for i, info in enumerate(infos):
            mask = info.get("action_mask")
            if mask is not None:
                self._masks[i] = mask

    # -- stepping
    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        obs, rewards, terms, truncs, infos = self.venv.step(self._actions)
        terms = np.asarray(terms, dtype=bool)
        truncs = np.asarray(truncs, dtype=bool)
        infos = [dict(i) for i in infos]
        if not self.finite_horizon:
            for i in np.flatnonzero(truncs & ~terms):
                infos[i]["TimeLimit.truncated"] = True
        self._store_masks(infos)
        return obs, np.asarray(rewards, dtype=np.float32), terms | truncs, infos

    # -- checkpoints: every copy at the first step of an episode
    def _training_envs(self) -> list[TrainingEnv]:
        envs = [getattr(v, "par_env", None) for v in getattr(self.venv, "vec_envs", ())]
        if not envs or not all(isinstance(e, TrainingEnv) for e in envs):
            raise TypeError("episode start states need the training env (make_vec_env), not a user's env")
        return envs

    def episode_start_states(self) -> list[dict[str, Any]] | None:
        """Each copy's ``TrainingEnv.episode_start_state`` where every copy is at the first step of
        an episode (a checkpoint at an episode boundary), else None."""
        envs = self._training_envs()
        if not all(e.env.agents and e.env.t == 0 for e in envs):
            return None
        return [e.episode_start_state() for e in envs]

    def restart_at_next_reset(self, states: Sequence[dict[str, Any]] | None) -> None:
        """The next ``reset`` restarts copy ``i`` at the episode ``states[i]`` describes (None: no
        restart pending, the next ``reset`` is an ordinary one)."""
        envs = self._training_envs()
        if states is not None and len(states) != len(envs):
            raise ValueError(f"a checkpoint of {len(states)} environment copies cannot restart {len(envs)}")
        for i, env in enumerate(envs):
            env.restart_at_next_reset(None if states is None else states[i])

    # -- what MaskablePPO and SB3 helpers ask for
    def action_masks(self) -> np.ndarray:
        return self._masks.astype(bool)

    def has_attr(self, attr_name: str) -> bool:
        return attr_name in ("action_masks", "render_mode")

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        if attr_name == "render_mode":
            return [None] * len(self._get_indices(indices))
        raise AttributeError(f"UavVecEnv slots have no attribute {attr_name!r}")

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        raise AttributeError(f"UavVecEnv does not set {attr_name!r} on its slots")

    def env_method(self, method_name: str, *args, indices=None, **kwargs) -> list[Any]:
        if method_name == "action_masks":
            return [self._masks[i].astype(bool) for i in self._get_indices(indices)]
        raise AttributeError(f"UavVecEnv slots have no method {method_name!r}")

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * len(self._get_indices(indices))

    def get_images(self):
        return [None] * self.num_envs

    def close(self) -> None:
        self.venv.close()
