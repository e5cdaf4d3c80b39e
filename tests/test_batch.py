"""The batch-first world: each copy of a ``World(config, B)`` steps exactly as a world of one copy
does for its seed (the env's), bit for bit, and copy views read the right copy."""

import numpy as np
import pytest

import uav_marl
from uav_marl.sim.world import COPY_ARRAYS, World, WorldCopy

CASES = [
    uav_marl.get_scenario("train"),
    uav_marl.get_scenario("30x30", 4).replace(comm_radius=0, max_steps=40),
    uav_marl.ScenarioConfig(width=13, height=8, n_uavs=3, n_targets=4, target_motion="random_waypoint",
                            max_steps=40, p_detect=1.0, p_false_alarm=0.0),
]
VARIANTS = [{"tracking_reward": "shared"}, {"exploration_reward": "refresh"}, {"obs_summary": True},
            {"obs_clock": True, "exploration_reward": "coverage", "obs_summary": True}]


def batch_and_singles(config, seeds):
    """A world of ``len(seeds)`` copies and one single-copy world per seed, all reset."""
    batched = World(config, len(seeds))
    batched.reset(seeds)
    singles = []
    for s in seeds:
        w = World(config, 1)
        w.reset([s])
        singles.append(w)
    return batched, singles


def assert_copy_equals(batched: World, k: int, single: World) -> None:
    for name in COPY_ARRAYS:
        np.testing.assert_array_equal(getattr(batched, name)[k], getattr(single, name)[0], err_msg=name)
    np.testing.assert_array_equal(batched.target_cells[k], single.target_cells[0])
    for a, b in zip(batched.reward_parts, single.reward_parts):
        np.testing.assert_array_equal(a[k], b[0])


@pytest.mark.parametrize("config", CASES + [CASES[0].replace(max_steps=30, **v) for v in VARIANTS],
                         ids=["train", "30x30-nocom", "13x8-waypoint", "shared", "refresh", "summary",
                              "clock+coverage"])
def test_each_copy_equals_a_one_copy_world_for_its_seed(config):
    seeds = [3, 11, 5]
    batched, singles = batch_and_singles(config, seeds)
    rng = np.random.default_rng(0)
    for _ in range(config.max_steps):
        actions = np.argmax(rng.random((len(seeds), config.n_uavs, 9)) * batched.masks, axis=-1)
        batched.step(actions)
        obs, states = batched.observations(), batched.agent_states()
        for k, w in enumerate(singles):
            w.step(actions[k : k + 1])
            assert_copy_equals(batched, k, w)
            np.testing.assert_array_equal(w.observations()[0], obs[k])
            np.testing.assert_array_equal(w.agent_states()[0], states[k])
    for k, w in enumerate(singles):
        for key, value in batched.metrics(k).items():
            np.testing.assert_array_equal(value, w.metrics(0)[key], err_msg=key)
        kb, kw = batched.knowledge(k), w.knowledge(0)
        for field in ("observations", "action_masks", "own_cells", "neighbours", "probability", "search_status",
                      "uav_locations"):
            np.testing.assert_array_equal(getattr(kb, field), getattr(kw, field))


def test_the_env_is_copy_zero_of_a_one_copy_world():
    config = CASES[0].replace(max_steps=20)
    env = uav_marl.parallel_env(config)
    env.reset(seed=7)
    world = World(config, 2)
    world.reset([1, 7])
    assert isinstance(env.world, WorldCopy) and env.world.parent.batch == 1
    rng = np.random.default_rng(1)
    for _ in range(config.max_steps):
        actions = np.argmax(rng.random((config.n_uavs, 9)) * env.world.masks, axis=-1)
        rewards = env.step_team(actions)
        world.step(np.stack([np.zeros_like(actions), actions]))
        view = world.copy(1)
        np.testing.assert_array_equal(rewards, view.rewards)
        np.testing.assert_array_equal(env.state(), view.global_state())
        np.testing.assert_array_equal(env.knowledge().probability, view.knowledge().probability)
        for name in COPY_ARRAYS:
            np.testing.assert_array_equal(getattr(env.world, name), getattr(view, name), err_msg=name)
    for key, value in env.metrics().items():
        np.testing.assert_array_equal(value, view.metrics()[key], err_msg=key)


def test_a_copy_view_follows_its_world():
    config = uav_marl.ScenarioConfig(width=6, height=4, n_uavs=2, n_targets=1, max_steps=5)
    world = World(config, 2)
    world.reset([0, 1])
    view = world.copy(1)
    before = view.t
    world.step(np.zeros((2, 2), dtype=np.int64))
    assert view.t == before + 1 and view.uav_positions.shape == (2, 2)
    np.testing.assert_array_equal(view.log_odds, world.log_odds[1])
    with pytest.raises(AttributeError, match="no attribute 'nonsense'"):
        view.nonsense  # noqa: B018
    with pytest.raises(IndexError, match="copy must be in 0..1"):
        world.copy(2)


def test_reset_options_and_bad_batch():
    config = uav_marl.ScenarioConfig(width=6, height=4, n_uavs=2, n_targets=1)
    world = World(config, 2)
    world.reset([0, 1], options={"uav_positions": [[1, 1], [1, 1]]})
    assert world.uav_positions.tolist() == [[[1, 1], [1, 1]]] * 2
    with pytest.raises(ValueError, match="needs 2 seeds"):
        world.reset([0])
    for bad in (0, 1.5, True):
        with pytest.raises(ValueError, match="batch must be an integer >= 1"):
            World(config, bad)


def test_step_refuses_actions_of_another_shape_or_range_and_views_are_read_only():
    config = uav_marl.ScenarioConfig(width=6, height=4, n_uavs=2, n_targets=1, max_steps=5)
    world = World(config, 2)
    world.reset([0, 1])
    for bad, needle in ((np.zeros(2, dtype=np.int64), r"shape \(2, 2\)"), (np.full((2, 2), -1), "in 0..8"),
                        (np.full((2, 2), 9), "in 0..8")):
        with pytest.raises(ValueError, match=needle):
            world.step(bad)
    assert world.t == 0
    with pytest.raises(AttributeError):
        world.copy(0).uav_positions = np.zeros((2, 2))  # a view: nothing is set on it
    with pytest.raises(ValueError, match="read-only"):
        world.adjacency[0, 0, 1] = True  # the neighbourhood's tables stay those of its adjacency


@pytest.mark.parametrize("config", [CASES[0], CASES[2], CASES[0].replace(max_steps=30, **VARIANTS[-1])],
                         ids=["train", "13x8-waypoint", "clock+coverage"])
def test_replicated_copies_go_on_as_the_original_and_differ_only_by_their_actions(config):
    world = World(config, 2)
    world.reset([7, 8])
    rng = np.random.default_rng(1)

    def random_actions(w):
        return np.argmax(rng.random((w.batch, config.n_uavs, 9)) * w.masks, axis=-1)

    def assert_same(branches, j):  # copy j of the branches is copy 1 of the world
        assert branches.t == world.t
        for name in COPY_ARRAYS:
            np.testing.assert_array_equal(getattr(branches, name)[j], getattr(world, name)[1], err_msg=name)
        for a, b in zip(branches.reward_parts, world.reward_parts):
            np.testing.assert_array_equal(a[j], b[1])
        np.testing.assert_array_equal(branches.observations()[j], world.observations()[1])
        np.testing.assert_array_equal(branches.agent_states()[j], world.agent_states()[1])

    for _ in range(5):
        world.step(random_actions(world))
    branches = world.replicate(1, 4)
    assert branches.batch == 4
    for j in range(4):
        assert_same(branches, j)
    branches.target_rngs[3] = np.random.default_rng(99)  # copy 3 meets another future
    branches.sensor_rngs[3] = np.random.default_rng(98)
    first = np.repeat(random_actions(world)[1:2], 4, axis=0)
    first[1, 0] = next(a for a in range(9) if branches.masks[1, 0, a] and a != first[0, 0])  # UAV 0 moves otherwise
    for step in range(10):
        actions = first if step == 0 else np.repeat(random_actions(world)[1:2], 4, axis=0)
        branches.step(actions)
        world.step(np.concatenate([random_actions(world)[:1], actions[:1]]))
        if step == 0:
            assert not np.array_equal(branches.uav_positions[1], branches.uav_positions[0])
        assert_same(branches, 0)  # stepped alone, copy 1 of the world goes on as its replicas do
        assert_same(branches, 2)
    # the same future in the branches that kept the streams, whatever the UAVs did; another in copy 3
    np.testing.assert_array_equal(branches.target_positions[1], branches.target_positions[0])
    assert not np.array_equal(branches.target_positions[3], branches.target_positions[0])
    with pytest.raises(IndexError, match="copy must be in 0..1"):
        world.replicate(2, 1)
    swapped = World(config, 2)
    swapped.load_copies(world, [1, 0])  # any copies, in any order
    np.testing.assert_array_equal(swapped.log_odds, world.log_odds[::-1])
    with pytest.raises(ValueError, match="needs 2 copies"):
        swapped.load_copies(world, [0])
    with pytest.raises(ValueError, match="another scenario"):
        swapped.load_copies(World(config.replace(max_steps=config.max_steps + 1), 1), [0, 0])
