"""World dynamics, observations, rewards and metrics against independent recounts."""

import math

import numpy as np
import pytest

import uav_marl
from uav_marl.sim.grid import MOVES, disc_offsets


def rollout(env, seed, steps=None, rng_seed=0):
    """Random valid actions; records positions and maps after every step."""
    rng = np.random.default_rng(rng_seed)
    _, infos = env.reset(seed=seed)
    record = []
    while env.agents and (steps is None or len(record) < steps):
        masks = np.stack([infos[a]["action_mask"] for a in env.agents])
        actions = np.argmax(rng.random(masks.shape) * masks, axis=1)
        _, rewards, _, _, infos = env.step(dict(zip(env.agents, actions.tolist())))
        w = env.world
        record.append(
            dict(
                uavs=env.uav_positions.copy(),
                targets=env.target_cells.copy(),
                status=w.search_status.copy(),
                log_odds=w.log_odds.copy(),
                locations=w.uav_locations.copy(),
                rewards=np.array(list(rewards.values())),
            )
        )
    return record


def test_disc_has_29_cells():
    assert len(disc_offsets(3)) == 29
    assert len(disc_offsets(1)) == 5


def test_action_order_and_mask_at_corner():
    env = uav_marl.parallel_env(width=6, height=4, n_uavs=1, n_targets=1)
    _, infos = env.reset(seed=0, options={"uav_positions": [[0, 0]]})
    # 0 stay, N(+y), NE, E, SE, S, SW, W, NW
    np.testing.assert_array_equal(infos["uav_0"]["action_mask"], [1, 1, 1, 1, 0, 0, 0, 0, 0])
    env.step({"uav_0": 2})  # NE
    assert env.uav_positions.tolist() == [[1, 1]]
    np.testing.assert_array_equal(MOVES[1], [0, 1])


def test_unavailable_action_stays_and_bad_action_raises():
    env = uav_marl.parallel_env(width=6, height=4, n_uavs=1, n_targets=1)
    env.reset(seed=0, options={"uav_positions": [[5, 3]]})
    env.step({"uav_0": 1})  # N would leave the grid
    assert env.uav_positions.tolist() == [[5, 3]]
    for bad in (9, -1, 2.5, None, "up"):
        with pytest.raises(ValueError, match="0..8"):
            env.step({"uav_0": bad})
    with pytest.raises(ValueError, match="unknown agent"):
        env.step({"uav_7": 0})


def test_reset_options_fix_positions_and_are_checked():
    env = uav_marl.parallel_env(width=6, height=4, n_uavs=2, n_targets=1)
    env.reset(seed=0, options={"uav_positions": [[1, 1], [1, 1]], "target_positions": [[2.5, 3.5]]})
    assert env.uav_positions.tolist() == [[1, 1], [1, 1]] and env.target_cells.tolist() == [[2, 3]]
    for bad, needle in [({"uav_positions": [[6, 0], [0, 0]]}, "must lie in"),
                        ({"uav_positions": [[0, 0]]}, "shape"),
                        ({"uav_positions": [[0.5, 0], [0, 0]]}, "integer cells"),
                        ({"target_positions": [[float("nan"), 0]]}, "finite")]:
        with pytest.raises(ValueError, match=needle):
            env.reset(seed=0, options=bad)


def test_ground_truth_is_read_only():
    env = uav_marl.parallel_env()
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.uav_positions[0, 0] = 3
    with pytest.raises(ValueError):
        env.target_cells[0, 0] = 3


def test_same_seed_same_episode_and_different_seed_differs():
    a = rollout(uav_marl.parallel_env(max_steps=40), seed=7)
    b = rollout(uav_marl.parallel_env(max_steps=40), seed=7)
    c = rollout(uav_marl.parallel_env(max_steps=40), seed=8)
    for x, y in zip(a, b):
        for key in x:
            np.testing.assert_array_equal(x[key], y[key])
    assert any((x["targets"] != z["targets"]).any() for x, z in zip(a, c))


def test_target_paths_do_not_depend_on_actions():
    env = uav_marl.parallel_env(max_steps=30)
    paths = []
    for action in (0, 3):
        env.reset(seed=11)
        steps = []
        for _ in range(30):
            env.step({a: action for a in env.agents})
            steps.append(env.world.target_positions.copy())
        paths.append(np.array(steps))
    np.testing.assert_array_equal(paths[0], paths[1])


@pytest.mark.parametrize("motion", ["random_walk", "random_waypoint"])
def test_targets_stay_inside_and_move_at_speed(motion):
    env = uav_marl.parallel_env(width=9, height=5, target_motion=motion, target_speed=0.5, max_steps=300)
    env.reset(seed=2)
    prev = env.world.target_positions.copy()
    while env.agents:
        env.step({a: 0 for a in env.agents})
        pos = env.world.target_positions
        assert (pos >= 0).all() and (pos[:, 0] < 9).all() and (pos[:, 1] < 5).all()
        # reflection can shorten a step, never lengthen it
        assert (np.linalg.norm(pos - prev, axis=1) <= 0.5 + 1e-9).all()
        prev = pos.copy()


def recount_metrics(record, shape, rs):
    t_total = len(record)
    n_targets = record[0]["targets"].shape[0]
    observed = np.zeros(n_targets)
    coverage = np.zeros(shape)
    xs, ys = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
    for t, step in enumerate(record, start=1):
        for k in range(n_targets):
            tx, ty = step["targets"][k]
            if any(math.hypot(ux - tx, uy - ty) <= rs for ux, uy in step["uavs"]):
                observed[k] += 1
        for ux, uy in step["uavs"]:
            coverage[(xs - ux) ** 2 + (ys - uy) ** 2 <= rs * rs] = t
    return observed / t_total, coverage.sum() / (t_total * shape[0] * shape[1])


@pytest.mark.parametrize("grid", [(20, 20), (11, 7)])
def test_metrics_match_recount_from_positions(grid):
    env = uav_marl.parallel_env(width=grid[0], height=grid[1], n_uavs=3, n_targets=5, max_steps=80)
    record = rollout(env, seed=5)
    rates, beta = recount_metrics(record, grid, env.config.sensing_radius)
    m = env.metrics()
    np.testing.assert_allclose(m["target_observation_rates"], rates)
    assert m["observation_rate"] == pytest.approx(rates.mean())
    assert m["observation_rate_std"] == pytest.approx(rates.std())
    assert m["exploration_rate"] == pytest.approx(beta)


def test_metrics_midway_use_steps_taken():
    env = uav_marl.parallel_env(max_steps=100)
    record = rollout(env, seed=3, steps=25)
    rates, beta = recount_metrics(record, (20, 20), 3.0)
    assert env.t == 25
    assert env.metrics()["observation_rate"] == pytest.approx(rates.mean())
    assert env.metrics()["exploration_rate"] == pytest.approx(beta)


def test_no_communication_maps_evolve_alone():
    env = uav_marl.parallel_env(comm_radius=0, n_uavs=4, max_steps=60)
    record = rollout(env, seed=9)
    rs2 = 9.0
    xs, ys = np.meshgrid(np.arange(20), np.arange(20), indexing="ij")
    own_status = np.zeros((4, 20, 20))
    ever = np.zeros((4, 20, 20), bool)
    for t, step in enumerate(record, start=1):
        for i, (ux, uy) in enumerate(step["uavs"]):
            disc = (xs - ux) ** 2 + (ys - uy) ** 2 <= rs2
            own_status[i][disc] = t
            ever[i] |= disc
            # L_i marks only the UAV itself
            assert step["locations"][i].sum() == 1 and step["locations"][i][ux, uy] == 1
        np.testing.assert_array_equal(step["status"], own_status)
        # Q_i moves only where UAV i itself has sensed
        assert (step["log_odds"][~ever] == 0).all()


def test_communication_shares_maps():
    env = uav_marl.parallel_env(comm_radius=100, n_uavs=3, max_steps=10)
    record = rollout(env, seed=1)
    status = record[-1]["status"]
    np.testing.assert_array_equal(status[0], status[1])
    np.testing.assert_array_equal(status[0], status[2])


def test_search_status_never_decreases_in_env():
    record = rollout(uav_marl.parallel_env(max_steps=80), seed=4)
    for before, after in zip(record, record[1:]):
        assert (after["status"] >= before["status"]).all()


def test_reward_by_hand():
    env = uav_marl.parallel_env(width=20, height=20, n_uavs=2, n_targets=2, target_speed=0, comm_radius=0)
    # UAVs 4 apart: within 2 R_s = 6; targets in cells (5, 7) and (15, 15).
    env.reset(seed=0, options={"uav_positions": [[5, 5], [9, 5]], "target_positions": [[5.5, 7.5], [15.2, 15.2]]})
    _, rewards, *_ = env.step({"uav_0": 0, "uav_1": 0})
    rs = 3.0
    # r1: UAV 0 sees target 0 at distance 2; UAV 1 at distance hypot(4, 2) > 3 sees nothing.
    r1 = [2.0 * (1 + (rs - 2.0) / rs), 0.0]
    # r2: beta_i,1 = (number of cells with E_i = 1) / (1 * 400): both discs fully inside.
    r2 = [29 / 400, 29 / 400]
    # r3: the other UAV at distance 4 <= 6.
    r3 = 0.5 * math.exp((6 - 4) / 6)
    expected = [r1[0] + r2[0] - r3, r1[1] + r2[1] - r3]
    assert [rewards["uav_0"], rewards["uav_1"]] == pytest.approx(expected)
    # Second step, still: beta_i,2 = 29 * 2 / (2 * 400) = beta_i,1, so r2 = 0.
    _, rewards, *_ = env.step({"uav_0": 0, "uav_1": 0})
    assert rewards["uav_0"] == pytest.approx(r1[0] - r3)


def test_observation_windows():
    env = uav_marl.parallel_env(width=13, height=8, n_uavs=2, n_targets=3, obs_size=5)
    env.reset(seed=0)
    for _ in range(6):
        obs, *_ = env.step({"uav_0": 7, "uav_1": 3})
    maps = env.cognitive_maps("uav_0")
    x, y = env.uav_positions[0]
    o = obs["uav_0"]
    t = env.t
    for dx in range(-2, 3):
        for dy in range(-2, 3):
            gx, gy = x + dx, y + dy
            cell = o[:, dx + 2, dy + 2]
            if 0 <= gx < 13 and 0 <= gy < 8:
                assert cell[0] == pytest.approx(maps["probability"][gx, gy], rel=1e-6)
                assert cell[1] == pytest.approx(maps["search_status"][gx, gy] / t)
                assert cell[2] == maps["uav_locations"][gx, gy]
            else:
                np.testing.assert_array_equal(cell, [0.0, 1.0, 0.0])
    assert o[2, 2, 2] == 1.0  # the UAV itself at the centre
    assert x <= 1  # moved west into the border, so some cells were outside


def test_windows_of_a_map_of_the_whole_copy_and_of_each_uavs_own():
    from uav_marl.sim.config import ScenarioConfig
    from uav_marl.sim.world import World

    world = World(ScenarioConfig(width=11, height=9, n_uavs=3, n_targets=2, obs_size=5), 2)
    world.reset([3, 4])
    for _ in range(5):
        world.step(np.zeros((2, 3), dtype=int))  # everyone west, into the border
    # each UAV's own map: the observation's channel of the UAV-location map
    np.testing.assert_array_equal(world.windows(world.uav_locations), world.observations()[:, :, 2])
    # one map per copy (here: cell numbers, so each window cell says where it was read)
    cells = np.broadcast_to(np.arange(99, dtype=float).reshape(11, 9), (2, 11, 9)) + np.array([0, 1000])[:, None, None]
    got = world.windows(cells, outside=-1.0)
    for b in range(2):
        for i in range(3):
            x, y = world.uav_positions[b, i]
            for dx in range(-2, 3):
                for dy in range(-2, 3):
                    inside = 0 <= x + dx < 11 and 0 <= y + dy < 9
                    want = 1000 * b + 9 * (x + dx) + (y + dy) if inside else -1.0
                    assert got[b, i, dx + 2, dy + 2] == want
    assert (got == -1.0).any()  # some window cells were off the grid


def test_reset_makes_no_detection():
    env = uav_marl.parallel_env()
    obs, _ = env.reset(seed=0)
    for o in obs.values():
        inside = o[1] == 0  # E = 0 inside the grid
        np.testing.assert_array_equal(o[0][inside], 0.5)
    assert env.t == 0 and env.metrics()["exploration_rate"] == 0.0


def test_state_channels():
    env = uav_marl.parallel_env(width=13, height=8, n_uavs=2)
    env.reset(seed=1)
    env.step({a: 0 for a in env.agents})
    s = env.state()
    cells = env.target_cells
    assert s[0][cells[:, 0], cells[:, 1]].all() and s[0].sum() == len(np.unique(cells, axis=0))
    np.testing.assert_allclose(s[1], env.world.coverage / 1.0)
    agent_state = env.agent_state("uav_1")
    np.testing.assert_array_equal(agent_state[:3], s)
    assert agent_state[3].sum() == 1 and agent_state[3][tuple(env.uav_positions[1])] == 1
    np.testing.assert_array_equal(env.agent_states()[1], agent_state)


def test_episode_truncates_at_max_steps():
    env = uav_marl.parallel_env(max_steps=5)
    env.reset(seed=0)
    for step in range(5):
        _, _, term, trunc, _ = env.step({a: 0 for a in env.agents})
        assert not any(term.values())
        assert all(trunc.values()) == (step == 4)
    assert env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})


def test_shared_tracking_reward_divides_a_target_among_its_watchers():
    start = {"uav_positions": [[5, 5], [5, 5]], "target_positions": [[5.5, 6.5], [15.2, 15.2]]}
    rewards = {}
    for mode in ("per_uav", "shared"):
        env = uav_marl.parallel_env(width=20, height=20, n_uavs=2, n_targets=2, target_speed=0, comm_radius=0,
                                    tracking_reward=mode)
        env.reset(seed=0, options=start)
        env.step({"uav_0": 0, "uav_1": 0})
        rewards[mode] = env.world.reward_parts[0]
    rs = 3.0
    one = 2.0 * (1 + (rs - 1.0) / rs)  # target 0 at distance 1 from both
    assert rewards["per_uav"].tolist() == pytest.approx([one, one])
    assert rewards["shared"].tolist() == pytest.approx([one / 2, one / 2])


def test_refresh_exploration_reward_pays_for_stale_cells():
    env = uav_marl.parallel_env(width=20, height=20, n_uavs=1, n_targets=1, exploration_reward="refresh")
    env.reset(seed=0, options={"uav_positions": [[0, 0]]})
    env.step({"uav_0": 0})  # a corner: 11 of the 29 disc cells lie on the grid, never seen
    assert env.world.reward_parts[1][0] == pytest.approx(1.0 * 11 / 29)
    env.step({"uav_0": 0})  # the same cells, seen one step ago: (2 - 1) / 2 each
    assert env.world.reward_parts[1][0] == pytest.approx(1.0 * 11 * 0.5 / 29)
    paper = uav_marl.parallel_env(width=20, height=20, n_uavs=1, n_targets=1)
    paper.reset(seed=0, options={"uav_positions": [[0, 0]]})
    paper.step({"uav_0": 0})
    assert paper.world.reward_parts[1][0] == pytest.approx(11 / 400)  # the paper's (36) at t = 1


def test_coverage_reward_adds_up_to_the_exploration_rate_and_is_shared_per_cell():
    from uav_marl.sim.grid import disc_offsets

    config = uav_marl.ScenarioConfig(width=20, height=20, n_uavs=3, n_targets=2, max_steps=50,
                                     exploration_reward="coverage", w_explore=2.0)
    disc = len(disc_offsets(config.sensing_radius))
    env = uav_marl.parallel_env(config)
    env.reset(seed=0, options={"uav_positions": [[0, 0], [0, 0], [10, 10]]})
    env.step({a: 0 for a in env.agents})  # UAVs 0 and 1 share a corner's 11 cells, UAV 2 has 29 alone
    paid = env.world.reward_parts[1]
    assert paid.tolist() == pytest.approx([2.0 * 11 * 1 / 2 / (50 * disc), 2.0 * 11 * 1 / 2 / (50 * disc),
                                           2.0 * 29 * 1 / (50 * disc)])
    env.step({a: 0 for a in env.agents})  # the same cells again: each was covered one step ago
    assert env.world.reward_parts[1][2] == pytest.approx(2.0 * 29 * 1 / (50 * disc))
    total = paid.sum() + env.world.reward_parts[1].sum()
    rng = np.random.default_rng(1)
    for _ in range(config.max_steps - 2):
        actions = {a: int(rng.integers(9)) for a in env.agents}  # off-grid moves stay put
        env.step(actions)
        total += env.world.reward_parts[1].sum()
    beta = env.world.metrics()["exploration_rate"]
    assert total == pytest.approx(2.0 * config.n_cells / disc * beta)  # the team's pay is the metric


def test_observation_summary_channels_are_block_means_of_the_whole_maps():
    from uav_marl.sim.grid import block_means

    env = uav_marl.parallel_env(width=21, height=14, n_uavs=2, n_targets=3, obs_summary=True)
    obs, _ = env.reset(seed=1)
    for _ in range(5):
        obs, *_ = env.step({"uav_0": 1, "uav_1": 3})
    assert env.observation_space("uav_0").shape == (5, 7, 7) and obs["uav_0"].shape == (5, 7, 7)
    maps = env.cognitive_maps("uav_1")
    np.testing.assert_allclose(obs["uav_1"][3], block_means(maps["probability"], 7), rtol=1e-6)
    np.testing.assert_allclose(obs["uav_1"][4], block_means(maps["search_status"] / 5.0, 7), rtol=1e-6)
    np.testing.assert_allclose(block_means(np.ones((21, 14)), 7), 1.0)
    with pytest.raises(ValueError, match="obs_summary needs a grid"):
        uav_marl.ScenarioConfig(width=6, height=20, obs_summary=True)
