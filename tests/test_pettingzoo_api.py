"""PettingZoo's own test suite on square and non-square grids."""

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, render_test

import uav_marl

GRIDS = [dict(width=20, height=20), dict(width=13, height=8, n_uavs=3, n_targets=4)]


@pytest.mark.parametrize("grid", GRIDS, ids=["20x20", "13x8"])
def test_parallel_api(grid):
    parallel_api_test(uav_marl.parallel_env(**grid, max_steps=60), num_cycles=200)


@pytest.mark.parametrize("grid", GRIDS, ids=["20x20", "13x8"])
def test_parallel_seed(grid):
    parallel_seed_test(lambda: uav_marl.parallel_env(**grid, max_steps=60), num_cycles=100)


@pytest.mark.parametrize("grid", GRIDS, ids=["20x20", "13x8"])
def test_aec_api(grid):
    api_test(uav_marl.env(**grid, max_steps=60), num_cycles=100)


def test_render():
    render_test(lambda render_mode=None: uav_marl.env(render_mode=render_mode, width=13, height=8))


def test_spaces_and_agents():
    env = uav_marl.parallel_env(width=13, height=8, n_uavs=3, obs_size=5)
    assert env.possible_agents == ["uav_0", "uav_1", "uav_2"]
    assert env.observation_space("uav_1").shape == (3, 5, 5)
    assert env.observation_space("uav_1").dtype == np.float32
    assert env.action_space("uav_1").n == 9
    assert env.state_space.shape == (3, 13, 8)
    obs, infos = env.reset(seed=3)
    for agent in env.agents:
        assert env.observation_space(agent).contains(obs[agent])
        assert infos[agent]["action_mask"].dtype == np.int8
        assert infos[agent]["action_mask"].shape == (9,)
    assert env.state().shape == (3, 13, 8)
    assert env.agent_state("uav_2").shape == (4, 13, 8)
    env.step({a: 0 for a in env.agents})
    assert env.state_space.contains(env.state())


def test_the_clock_is_a_last_channel_of_the_observation_and_the_state():
    env = uav_marl.parallel_env(width=13, height=8, n_uavs=3, max_steps=40, obs_clock=True, obs_summary=True)
    obs, _ = env.reset(seed=3)
    assert env.observation_space("uav_0").shape == (6, 7, 7)
    assert env.state_space.shape == (4, 13, 8) and env.agent_state_space.shape == (5, 13, 8)
    for _ in range(1, 11):
        obs, *_ = env.step({a: 3 for a in env.agents})
    np.testing.assert_array_equal(obs["uav_1"][-1], np.float32(10 / 40))
    state, own = env.state(), env.agent_state("uav_2")
    np.testing.assert_array_equal(state[3], np.float32(10 / 40))
    np.testing.assert_array_equal(own[:4], state)
    x, y = env.uav_positions[2]
    assert own[4].sum() == 1 and own[4, x, y] == 1
    assert env.observation_space("uav_0").contains(obs["uav_0"]) and env.agent_state_space.contains(own)
    plain = uav_marl.parallel_env(width=13, height=8, n_uavs=3, max_steps=40, obs_summary=True)
    plain_obs, _ = plain.reset(seed=3)
    for _ in range(1, 11):
        plain_obs, *_ = plain.step({a: 3 for a in plain.agents})
    np.testing.assert_array_equal(obs["uav_1"][:5], plain_obs["uav_1"])  # the same world, one more channel
    with pytest.raises(ValueError, match="obs_clock must be true or false"):
        uav_marl.ScenarioConfig(obs_clock="yes")


@pytest.mark.parametrize("grid", GRIDS, ids=["20x20", "13x8"])
def test_parallel_api_with_the_clock(grid):
    parallel_api_test(uav_marl.parallel_env(**grid, max_steps=60, obs_clock=True), num_cycles=100)


def test_aec_form_exposes_state():
    aec = uav_marl.env(width=13, height=8)
    aec.reset(seed=0)
    assert aec.state().shape == (3, 13, 8)
    assert aec.unwrapped.agent_state("uav_0").shape == (4, 13, 8)


LAYOUTS = [dict(channels_last=True), dict(mask_in_observation=True), dict(channels_last=True, mask_in_observation=True)]
LAYOUT_IDS = ["channels_last", "mask_in_observation", "both"]


@pytest.mark.parametrize("layout", LAYOUTS, ids=LAYOUT_IDS)
def test_pettingzoo_suites_on_the_other_layouts(layout):
    import functools

    from pettingzoo.test import max_cycles_test, seed_test

    from uav_marl.envs import uav_search_track_v0 as versioned

    grid = dict(width=13, height=8, n_uavs=3, n_targets=4, max_steps=40, **layout)
    parallel_api_test(versioned.parallel_env(**grid), num_cycles=60)
    api_test(versioned.env(**grid), num_cycles=60)
    parallel_seed_test(functools.partial(versioned.parallel_env, **grid), num_cycles=30)
    seed_test(functools.partial(versioned.env, **grid), num_cycles=30)
    assert versioned.raw_env(**grid).unwrapped.metadata["is_parallelizable"]
    max_cycles_test(type("mod", (), {"parallel_env": staticmethod(versioned.parallel_env),
                                     "env": staticmethod(versioned.env)}))


@pytest.mark.parametrize("layout", LAYOUTS, ids=LAYOUT_IDS)
def test_layouts_hold_the_same_numbers(layout):
    base = uav_marl.parallel_env(width=13, height=8, n_uavs=3)
    other = uav_marl.parallel_env("train", width=13, height=8, n_uavs=3, **layout)
    obs_a, info_a = base.reset(seed=5)
    obs_b, info_b = other.reset(seed=5)
    for _ in range(3):
        for agent in base.agents:
            b = obs_b[agent]["observation"] if layout.get("mask_in_observation") else obs_b[agent]
            np.testing.assert_array_equal(np.moveaxis(b, -1, 0) if layout.get("channels_last") else b, obs_a[agent])
            assert other.observation_space(agent).contains(obs_b[agent])
            if layout.get("mask_in_observation"):
                np.testing.assert_array_equal(obs_b[agent]["action_mask"], info_a[agent]["action_mask"])
                np.testing.assert_array_equal(info_b[agent]["action_mask"], info_a[agent]["action_mask"])
        state = other.state()
        np.testing.assert_array_equal(np.moveaxis(state, -1, 0) if layout.get("channels_last") else state, base.state())
        assert other.state_space.contains(state) and other.agent_state_space.contains(other.agent_state("uav_1"))
        actions = {a: int(info_a[a]["action_mask"].nonzero()[0][-1]) for a in base.agents}
        obs_a, _, _, _, info_a = base.step(actions)
        obs_b, _, _, _, info_b = other.step(actions)


def test_frame_stack_stacks_along_channels_when_channels_last():
    import supersuit as ss

    stacked = ss.frame_stack_v2(uav_marl.parallel_env(width=13, height=8, n_uavs=3, channels_last=True), 4)
    assert stacked.observation_space("uav_0").shape == (7, 7, 12)
    obs, _ = stacked.reset(seed=0)
    assert obs["uav_0"].shape == (7, 7, 12)


def test_layout_flags_must_be_booleans():
    with pytest.raises(TypeError, match="channels_last must be True or False"):
        uav_marl.parallel_env(channels_last="yes")
