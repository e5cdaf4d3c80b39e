import dataclasses

import pytest

import uav_marl
from uav_marl import SCENARIOS, ScenarioConfig


def test_defaults_match_spec_table():
    c = ScenarioConfig()
    assert (c.width, c.height, c.n_uavs, c.n_targets, c.max_steps) == (20, 20, 5, 7, 200)
    assert (c.p_detect, c.p_false_alarm, c.sensing_radius, c.comm_radius) == (0.9, 0.1, 3, 6)
    assert (c.obs_size, c.decay, c.target_speed, c.target_motion) == (7, 0.1, 0.5, "random_walk")
    assert (c.w_track, c.w_explore, c.w_overlap) == (2, 1, 0.5)
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.width = 3


def test_scenarios():
    assert (SCENARIOS["train"].n_uavs, SCENARIOS["train"].n_targets) == (5, 7)
    for name, size, targets in [("20x20", 20, 10), ("30x30", 30, 15), ("40x40", 40, 20)]:
        assert (SCENARIOS[name].width, SCENARIOS[name].height) == (size, size)
        assert SCENARIOS[name].n_targets == targets
    assert uav_marl.get_scenario("30x30", n_uavs=8).n_uavs == 8
    with pytest.raises(ValueError, match="unknown scenario 'nope'.*train"):
        uav_marl.get_scenario("nope")


BAD = [
    ("width", 0, "positive integer"),
    ("height", -3, "positive integer"),
    ("n_uavs", 0, "positive integer"),
    ("n_targets", 2.5, "positive integer"),
    ("max_steps", 0, "positive integer"),
    ("obs_size", 6, "odd"),
    ("obs_size", -1, "positive"),
    ("p_detect", 1.2, r"\[0, 1\]"),
    ("p_false_alarm", -0.1, r"\[0, 1\]"),
    ("decay", 1.5, r"\[0, 1\]"),
    ("sensing_radius", 0, r"in \(0, 20\]"),
    ("comm_radius", -1, ">= 0"),
    ("target_speed", -0.5, r"in \[0, 20\]"),
    ("target_motion", "teleport", "random_walk"),
]


@pytest.mark.parametrize("field,value,message", BAD, ids=[f"{b[0]}={b[1]}" for b in BAD])
def test_bad_values_name_the_field(field, value, message):
    with pytest.raises(ValueError, match=rf"ScenarioConfig\.{field}.*{message}|{message}.*"):
        ScenarioConfig(**{field: value})
    with pytest.raises(ValueError, match=field):
        ScenarioConfig(**{field: value})


def test_detect_must_exceed_false_alarm():
    with pytest.raises(ValueError, match="p_detect must be greater than p_false_alarm"):
        ScenarioConfig(p_detect=0.3, p_false_alarm=0.3)


def test_unknown_keyword_is_named():
    with pytest.raises(TypeError, match="widht"):
        ScenarioConfig(widht=3)
    with pytest.raises(TypeError, match="widht"):
        uav_marl.parallel_env(widht=3)
    with pytest.raises(TypeError, match="n_uav"):
        ScenarioConfig().replace(n_uav=3)


def test_extreme_sensor_works_and_stays_finite():
    import numpy as np

    env = uav_marl.parallel_env(p_detect=1.0, p_false_alarm=0.0, max_steps=30)
    env.reset(seed=0)
    while env.agents:
        obs, *_ = env.step({a: 3 for a in env.agents})
    assert np.isfinite(env.world.log_odds).all()
    assert np.abs(env.world.log_odds).max() <= uav_marl.sim.belief.Q_MAX
    for o in obs.values():
        assert np.isfinite(o).all() and (o >= 0).all() and (o <= 1).all()


def test_static_targets():
    env = uav_marl.parallel_env(target_speed=0, max_steps=20)
    env.reset(seed=1)
    before = env.world.target_positions.copy()
    for _ in range(10):
        env.step({a: 1 for a in env.agents})
    assert (env.world.target_positions == before).all()


@pytest.mark.parametrize("field,value,needle", [
    ("w_track", float("inf"), "w_track must be a finite real number"),
    ("w_explore", float("-inf"), "w_explore must be a finite real number"),
    ("w_overlap", float("nan"), "w_overlap must be a finite real number"),
    ("w_track", 1e308, "w_track must be in"),
    ("target_speed", 25.0, "target_speed must be in [0, 20]"),
    ("target_speed", 100, "target_speed must be in"),
    ("sensing_radius", float("inf"), "sensing_radius must be a finite real number"),
    ("sensing_radius", 1e9, "sensing_radius must be in (0, 20]"),
    ("comm_radius", float("inf"), "comm_radius must be a finite real number"),
    ("width", 3000, "width must be at most 2000"),
    ("n_uavs", 20_000, "n_uavs must be at most"),
    ("p_detect", "0.9", "p_detect must be a finite real number"),
])
def test_bad_values_are_named(field, value, needle):
    with pytest.raises(ValueError) as info:
        ScenarioConfig(**{field: value})
    assert needle in str(info.value) and field in str(info.value)


def test_grids_too_large_for_memory_are_refused():
    with pytest.raises(ValueError, match="n_uavs x width x height"):
        ScenarioConfig(width=2000, height=2000, n_uavs=50)


def test_numpy_scalars_and_pettingzoos_max_cycles_are_accepted():
    import numpy as np

    c = ScenarioConfig(n_uavs=np.int64(5), p_detect=np.float32(0.5), p_false_alarm=np.float64(0.1))
    assert c.n_uavs == 5 and type(c.n_uavs) is int and type(c.p_detect) is float
    assert uav_marl.parallel_env(max_cycles=17).config.max_steps == 17
    with pytest.raises(TypeError, match="not both"):
        ScenarioConfig().replace(max_cycles=3, max_steps=4)


def test_max_cycles_test_of_pettingzoo():
    import sys

    from pettingzoo.test import max_cycles_test

    max_cycles_test(sys.modules["uav_marl"])


@pytest.mark.parametrize("call,error,needle", [
    (lambda e: e.step([1, 2]), TypeError, "actions must be a dict"),
    (lambda e: e.step(None), TypeError, "actions must be a dict"),
    (lambda e: e.step({"uav_0": float("inf")}), ValueError, "integer in 0..8"),
    (lambda e: e.step({"uav_0": 9}), ValueError, "integer in 0..8"),
    (lambda e: e.step_team([1] * 4), ValueError, "shape (5,)"),
])
def test_bad_actions_are_named(call, error, needle):
    env = uav_marl.parallel_env()
    env.reset(seed=0)
    with pytest.raises(error) as info:
        call(env)
    assert needle in str(info.value)


@pytest.mark.parametrize("method", ["metrics", "state", "knowledge", "render"])
def test_views_before_reset_say_so(method):
    env = uav_marl.parallel_env(render_mode="rgb_array")
    with pytest.raises(RuntimeError, match=f"{method}\\(\\) called before reset"):
        getattr(env, method)()
