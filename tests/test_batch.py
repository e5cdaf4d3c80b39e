"""BatchedWorld: every copy's episode equals World's for its seed, bit for bit."""

import numpy as np
import pytest

import uav_marl
from uav_marl.batch import BatchedWorld
from uav_marl.world import World, first_episode_entropy

CASES = [
    uav_marl.get_scenario("train"),
    uav_marl.get_scenario("30x30", 4).replace(comm_radius=0, max_steps=40),
    uav_marl.ScenarioConfig(width=13, height=8, n_uavs=3, n_targets=4, target_motion="random_waypoint",
                            max_steps=40, p_detect=1.0, p_false_alarm=0.0),
]


def batched_and_worlds(config, seeds):
    """A BatchedWorld and one World per seed, all reset to the episodes of ``seeds``."""
    batched = BatchedWorld(config, len(seeds))
    batched.reset(seeds)
    worlds = []
    for s in seeds:
        w = World(config)
        w.reset(np.random.SeedSequence(first_episode_entropy(np.random.default_rng(s))))
        worlds.append(w)
    return batched, worlds


@pytest.mark.parametrize("config", CASES, ids=["train", "30x30-nocom", "13x8-waypoint"])
def test_each_copy_equals_world_for_its_seed(config):
    seeds = [3, 11, 5]
    batched, worlds = batched_and_worlds(config, seeds)
    rng = np.random.default_rng(0)
    for _ in range(config.max_steps):
        actions = np.argmax(rng.random((len(seeds), config.n_uavs, 9)) * batched.masks, axis=-1)
        batched.step(actions)
        obs = batched.observations()
        for k, w in enumerate(worlds):
            w.step(actions[k])
            np.testing.assert_array_equal(w.uav_positions, batched.uav_positions[k])
            np.testing.assert_array_equal(w.target_positions, batched.target_positions[k])
            np.testing.assert_array_equal(w.log_odds, batched.log_odds[k])
            np.testing.assert_array_equal(w.search_status, batched.search_status[k])
            np.testing.assert_array_equal(w.uav_locations, batched.uav_locations[k])
            np.testing.assert_array_equal(w.rewards, batched.rewards[k])
            np.testing.assert_array_equal(w.observations(), obs[k])
    for k, w in enumerate(worlds):
        assert batched.metrics(k)["observation_rate"] == w.metrics()["observation_rate"]
        assert batched.metrics(k)["exploration_rate"] == w.metrics()["exploration_rate"]
        kb, kw = batched.knowledge(k), w.knowledge()
        for field in ("observations", "action_masks", "own_cells", "neighbours", "probability", "search_status"):
            np.testing.assert_array_equal(getattr(kb, field), getattr(kw, field))


def test_reset_options_and_bad_batch():
    config = uav_marl.ScenarioConfig(width=6, height=4, n_uavs=2, n_targets=1)
    batched = BatchedWorld(config, 2)
    batched.reset([0, 1], options={"uav_positions": [[1, 1], [1, 1]]})
    assert batched.uav_positions.tolist() == [[[1, 1], [1, 1]]] * 2
    with pytest.raises(ValueError, match="needs 2 seeds"):
        batched.reset([0])
    with pytest.raises(ValueError, match="batch must be >= 1"):
        BatchedWorld(config, 0)


@pytest.mark.parametrize("variant", [{"tracking_reward": "shared"}, {"exploration_reward": "refresh"},
                                     {"obs_summary": True}])
def test_variants_batched_equal_world(variant):
    config = uav_marl.get_scenario("train").replace(max_steps=30, **variant)
    batched, worlds = batched_and_worlds(config, [1, 2])
    rng = np.random.default_rng(0)
    for _ in range(config.max_steps):
        actions = np.argmax(rng.random((2, config.n_uavs, 9)) * batched.masks, axis=-1)
        batched.step(actions)
        obs = batched.observations()
        for k, w in enumerate(worlds):
            w.step(actions[k])
            np.testing.assert_array_equal(w.rewards, batched.rewards[k])
            np.testing.assert_allclose(w.observations(), obs[k], rtol=1e-6)
