"""Heuristic controllers: the predict protocol, legal actions, and what each is for."""

import dataclasses

import numpy as np
import pytest

import uav_marl
from baselines import make_controller
from uav_marl.bench.harness import EpisodeTask, run_episode
from uav_marl.methods import registry
from uav_marl.sim.world import TeamKnowledge

NAMES = list(registry.names("heuristic"))


@pytest.mark.parametrize("name", NAMES)
def test_never_emits_unavailable_action(name):
    """Raw ``act`` output (before predict's safety net) on grids where UAVs hit the borders."""
    for grid, n in [((9, 6), 3), ((20, 20), 6)]:
        config = uav_marl.ScenarioConfig(width=grid[0], height=grid[1], n_uavs=n, n_targets=4, max_steps=120)
        env = uav_marl.parallel_env(config)
        controller = make_controller(name)
        env.reset(seed=3)
        controller.reset(config, seed=3)
        while env.agents:
            k = env.knowledge()
            actions = np.asarray(controller.act(k, deterministic=False))
            assert actions.shape == (n,)
            assert k.action_masks[np.arange(n), actions].all(), (name, env.t, actions)
            env.step(dict(zip(env.agents, actions.tolist())))


@pytest.mark.parametrize("name", NAMES)
def test_predict_protocol_and_seeding(name):
    config = uav_marl.ScenarioConfig(n_uavs=4, max_steps=30).replace(**registry.get(name).eval_overrides())

    def episode(seed):
        env = uav_marl.parallel_env(config)
        env.reset(seed=0)
        c = make_controller(name)
        c.reset(config, seed=seed)
        chosen, state = [], None
        while env.agents:
            actions, state = c.predict(env.knowledge(), state=state, episode_start=None, deterministic=False)
            chosen.append(actions.copy())
            env.step(dict(zip(env.agents, actions.tolist())))
        return np.array(chosen)

    a, b = episode(1), episode(1)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (30, 4)


def test_knowledge_holds_no_ground_truth_of_targets():
    names = {f.name for f in dataclasses.fields(TeamKnowledge)}
    assert not any("target" in n for n in names)
    assert names == {"config", "t", "observations", "action_masks", "own_cells", "neighbours",
                     "probability", "search_status", "uav_locations", "filtered"}


def test_defaults_follow_baselines_md():
    p = registry.get("acmommt").params_class()()
    assert (p.p_min, p.do1, p.do2, p.do3, p.do4_extra, p.dr1, p.dr2, p.w_low) == (0.7, 0, 0.5, 1, 1.5, 1, 2, 0.25)
    p = registry.get("aco").params_class()()
    assert (p.rho, p.rho_regrow, p.tau_min, p.alpha, p.beta, p.q0, p.epsilon) == (0.5, 0.02, 0.01, 1, 2, 0.9, 1e-3)


def test_unknown_or_bad_parameter_is_named():
    with pytest.raises(TypeError, match="unknown parameter.*'q1'.*allowed"):
        make_controller("aco", {"q1": 0.5})
    with pytest.raises(ValueError, match="q0"):
        make_controller("aco", {"q0": 1.5})
    with pytest.raises(ValueError, match="unknown method 'nope'"):
        make_controller("nope")


def _mean(method, metric, scenario="20x20", n_uavs=4, episodes=8):
    rows = [run_episode(EpisodeTask(method, scenario, n_uavs, 500 + k)) for k in range(episodes)]
    return np.mean([r[metric] for r in rows]), np.std([r[metric] for r in rows])


@pytest.fixture(scope="module")
def random_rates():
    return {m: _mean("random", m) for m in ("observation_rate", "exploration_rate")}


@pytest.mark.parametrize("name,metric", [
    ("acmommt", "observation_rate"),
    ("aco", "observation_rate"),
    ("lawnmower", "exploration_rate"),
])
def test_beats_random(name, metric, random_rates):
    """8 fixed episode seeds on 20x20 / 10 targets / 4 UAVs; margins are many standard errors."""
    mine, mine_sd = _mean(name, metric)
    theirs, theirs_sd = random_rates[metric]
    standard_error = np.sqrt((mine_sd**2 + theirs_sd**2) / 8)
    assert mine > theirs + 3 * standard_error, (name, metric, mine, theirs, standard_error)


def test_acmommt_force_shapes():
    from baselines.acmommt import target_attraction, uav_repulsion

    d = np.array([0.0, 0.75, 1.5, 3.0, 3.75, 4.5, 6.0])
    np.testing.assert_allclose(target_attraction(d, 0.0, 1.5, 3.0, 4.5), [0, 0.5, 1, 1, 0.5, 0, 0])
    np.testing.assert_allclose(target_attraction(np.array([0.5]), 1.0, 1.5, 3.0, 4.5), [-0.5])
    np.testing.assert_allclose(uav_repulsion(np.array([1.0, 3.0, 4.5, 6.0, 7.0]), 3.0, 6.0), [-1, -1, -0.5, 0, 0])


def test_lawnmower_route_covers_its_strip():
    from baselines.lawnmower import sweep_waypoints

    pts = sweep_waypoints(0, 20, 20, 3.0, 1.0)
    assert pts[:, 0].min() == 3 and pts[:, 0].max() == 16
    assert set(pts[:, 1]) == {3, 16}
    assert (np.diff(pts[::2, 0]) <= 7).all()


def test_information_gain_peaks_at_half():
    from baselines.greedy import expected_information_gain

    p = np.linspace(0.01, 0.99, 99)
    g = expected_information_gain(p, 0.9, 0.1)
    assert (g > 0).all() and abs(p[np.argmax(g)] - 0.5) < 0.02
    assert expected_information_gain(np.array(0.5), 0.9, 0.9 - 1e-9) < 1e-6  # useless sensor
