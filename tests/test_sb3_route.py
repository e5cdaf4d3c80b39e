"""The SB3 route as the README builds it (``sb3_vec_env``, sb3-contrib's ``MaskablePPO``, ``WindowCNN``)
and the mask-into-observation wrapper composed with SuperSuit's observation wrappers."""

import numpy as np
import pytest
import supersuit as ss
from pettingzoo.test import api_test, parallel_api_test
from pettingzoo.utils.wrappers import BaseParallelWrapper

import uav_marl
from uav_marl import action_mask_observation_v0
from uav_marl.envs.vec_env import UavVecEnv, sb3_vec_env


class OffGridCounter(BaseParallelWrapper):
    """Counts, inside the env, the actions its agents were given that their current mask forbids."""

    chosen = 0
    off_grid = 0

    def reset(self, seed=None, options=None):
        obs, infos = self.env.reset(seed=seed, options=options)
        self._infos = infos
        return obs, infos

    def step(self, actions):
        for agent, action in actions.items():
            OffGridCounter.chosen += 1
            OffGridCounter.off_grid += int(self._infos[agent]["action_mask"][int(action)] == 0)
        obs, rewards, terms, truncs, infos = self.env.step(actions)
        self._infos = infos
        return obs, rewards, terms, truncs, infos


def small_env(**kw):
    return uav_marl.parallel_env("train", **{"max_steps": 40, **kw})


def test_maskable_ppo_trains_on_the_readme_vec_env_and_never_leaves_the_grid():
    from sb3_contrib import MaskablePPO

    from uav_marl.policy.networks import WindowCNN

    OffGridCounter.chosen = OffGridCounter.off_grid = 0
    venv = sb3_vec_env(OffGridCounter(small_env()), n_copies=2)
    model = MaskablePPO("CnnPolicy", venv, n_steps=40, batch_size=200, n_epochs=2, seed=0,
                        policy_kwargs={"features_extractor_class": WindowCNN})
    model.learn(800)
    assert OffGridCounter.chosen == 800  # 2 rollouts of 40 steps x 2 copies x 5 UAVs
    assert OffGridCounter.off_grid == 0
    buf = model.rollout_buffer  # and the buffer's own record: each stored action allowed by its mask
    actions = buf.actions.reshape(-1).astype(int)
    masks = buf.action_masks.reshape(len(actions), -1)
    assert masks.shape[1] == 9 and (masks[np.arange(len(actions)), actions] == 1).all()
    # Deterministic predict with the masks: the greedy action is never off-grid either.
    obs = venv.reset()
    for _ in range(40):
        action, _ = model.predict(obs, action_masks=venv.action_masks(), deterministic=True)
        obs, *_ = venv.step(action)
    assert OffGridCounter.off_grid == 0


def test_sb3_vec_env_answers_what_sb3_asks():
    venv = sb3_vec_env(small_env(max_steps=3), n_copies=2)
    assert venv.num_envs == 10 and venv.has_attr("action_masks")
    venv.seed(7)
    first = venv.reset()
    masks = venv.action_masks()
    assert masks.shape == (10, 9) and masks.dtype == bool
    assert all((m == masks[i]).all() for i, m in enumerate(venv.env_method("action_masks")))
    venv.seed(7)
    np.testing.assert_array_equal(venv.reset(), first)  # seed() reaches every copy
    for _ in range(3):
        _, _, dones, infos = venv.step(np.zeros(10, dtype=int))
    assert dones.all() and all(i["TimeLimit.truncated"] for i in infos)  # bootstrapped, not terminal
    venv.close()


def test_sb3_vec_env_takes_what_supersuit_built():
    from stable_baselines3 import PPO

    from uav_marl.policy.networks import WindowCNN

    for base in ("gymnasium", "stable_baselines3"):
        built = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(small_env()), 2, base_class=base)
        venv = sb3_vec_env(built)
        assert isinstance(venv, UavVecEnv) and venv.num_envs == 10
        PPO("CnnPolicy", venv, n_steps=8, batch_size=40, seed=0,  # seed= works (SuperSuit's wrapper refuses it)
            policy_kwargs={"features_extractor_class": WindowCNN})
    with pytest.raises(TypeError, match="ParallelEnv"):
        sb3_vec_env(uav_marl.env("train"))
    with pytest.raises(ValueError, match="n_copies"):
        sb3_vec_env(small_env(), n_copies=0)


WRAPPERS = {
    "frame_stack_v2": lambda e: ss.frame_stack_v2(e, 4, stack_dim=0),
    "normalize_obs_v0": ss.normalize_obs_v0,
    "dtype_v0": lambda e: ss.dtype_v0(e, np.float64),
    "flatten_v0": ss.flatten_v0,
    "pad_observations_v0": ss.pad_observations_v0,
    "all four": lambda e: ss.flatten_v0(ss.frame_stack_v2(ss.normalize_obs_v0(ss.dtype_v0(e, np.float32)), 3,
                                                          stack_dim=0)),
}


@pytest.mark.parametrize("name", list(WRAPPERS))
def test_mask_wrapper_goes_after_supersuit_wrappers(name):
    wrap = WRAPPERS[name]
    par = action_mask_observation_v0(wrap(uav_marl.parallel_env("train", max_steps=30)))
    parallel_api_test(par, num_cycles=40)
    api_test(action_mask_observation_v0(wrap(uav_marl.env("train", max_steps=30))), num_cycles=40)
    obs, infos = par.reset(seed=1)
    rng = np.random.default_rng(0)
    for _ in range(12):  # the mask in the observation is the current one, the one in infos
        for a in par.agents:
            assert obs[a]["action_mask"].dtype == np.int8
            np.testing.assert_array_equal(obs[a]["action_mask"], infos[a]["action_mask"])
            assert par.observation_space(a).contains(obs[a])
        obs, _, _, _, infos = par.step({a: int(rng.integers(9)) for a in par.agents})


def test_mask_wrapper_in_aec_last_and_its_refusals():
    aec = action_mask_observation_v0(ss.frame_stack_v2(uav_marl.env("train", max_steps=5, width=8, height=8), 2,
                                                       stack_dim=0))
    aec.reset(seed=3)
    for _agent in aec.agent_iter():
        obs, _, term, trunc, info = aec.last()
        np.testing.assert_array_equal(obs["action_mask"], info["action_mask"])
        assert obs["observation"].shape == (6, 7, 7)
        aec.step(None if term or trunc else int(np.flatnonzero(obs["action_mask"])[-1]))
    with pytest.raises(TypeError, match="already a Dict"):
        action_mask_observation_v0(uav_marl.parallel_env("train", mask_in_observation=True)).observation_space("uav_0")
    with pytest.raises(TypeError, match="ParallelEnv or AECEnv"):
        action_mask_observation_v0(object())


def test_frame_stack_needs_stack_dim_0_on_the_default_layout():
    """What the README says: channel first, frame_stack_v2's default stacks along y."""
    assert ss.frame_stack_v2(small_env(), 4).observation_space("uav_0").shape == (3, 7, 28)
    assert ss.frame_stack_v2(small_env(), 4, stack_dim=0).observation_space("uav_0").shape == (12, 7, 7)
    assert ss.frame_stack_v2(small_env(channels_last=True), 4).observation_space("uav_0").shape == (7, 7, 12)


def test_uav_marl_env_is_the_module_and_still_makes_the_aec_env():
    import uav_marl.env as module

    assert module.UavSearchTrackEnv is uav_marl.UavSearchTrackEnv and module.parallel_env is uav_marl.parallel_env
    aec = uav_marl.env("train", max_steps=5)
    assert type(aec).__name__ == type(module.env("train")).__name__ and aec.possible_agents[0] == "uav_0"
    from uav_marl.envs import search_track as env

    assert env is module
