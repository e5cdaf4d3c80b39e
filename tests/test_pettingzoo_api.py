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


def test_aec_form_exposes_state():
    aec = uav_marl.env(width=13, height=8)
    aec.reset(seed=0)
    assert aec.state().shape == (3, 13, 8)
    assert aec.unwrapped.agent_state("uav_0").shape == (4, 13, 8)
