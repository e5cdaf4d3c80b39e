"""The Bayes-filter belief beside the paper's maps (``uav_marl.sim.belief.filter_step``, ``belief_filter``)."""

import numpy as np
import pytest
from scipy import ndimage

from uav_marl.sim import belief
from uav_marl.sim.config import ScenarioConfig, get_scenario
from uav_marl.sim.grid import MAX_OBSERVATION_CHANNELS, MOVES, block_means, claims_channel, observation_channels
from uav_marl.sim.world import World


def test_motion_kernel_of_the_paper_speed():
    k = belief.motion_kernel(0.5)
    assert k.shape == (3, 3) and k.sum() == pytest.approx(1.0)
    assert k[1, 1] == pytest.approx(0.443, abs=2e-3)
    assert k[0, 1] == k[1, 0] == k[2, 1] == k[1, 2] == pytest.approx(0.119, abs=2e-3)
    assert k[0, 0] == pytest.approx(0.020, abs=2e-3)
    assert np.allclose(k, k.T) and np.allclose(k, k[::-1])
    assert belief.motion_kernel(0.0).shape == (1, 1)
    assert belief.motion_kernel(1.5).shape == (5, 5)


@pytest.mark.parametrize("speed", [0.5, 1.0, 1.7])
def test_prediction_folds_mass_back_as_reflection_does(speed):
    """The shifted-add prediction equals scipy's convolution with half-sample reflection (an
    independent implementation), and keeps the mass."""
    rng = np.random.default_rng(0)
    prob = rng.random((2, 3, 9, 7))
    kernel = belief.motion_kernel(speed)
    out = belief.predict_probability(prob, kernel)
    ref = ndimage.convolve(prob, kernel[None, None], mode="reflect")
    assert np.allclose(out, ref)
    assert np.allclose(out.sum(axis=(-2, -1)), prob.sum(axis=(-2, -1)))


def _run(config, seeds=(3, 4), steps=30, actions_seed=0):
    world = World(config, len(seeds))
    world.reset(list(seeds))
    rng = np.random.default_rng(actions_seed)
    for _ in range(steps):
        world.step(rng.integers(0, 9, (len(seeds), config.n_uavs)))
    return world


def test_the_filter_leaves_the_paper_world_bit_for_bit():
    paper = _run(get_scenario("train"))
    for mode in ("local", "team"):
        filtered = _run(get_scenario("train").replace(belief_filter=mode, obs_filter=True))
        for name in ("uav_positions", "target_positions", "log_odds", "search_status", "uav_locations", "coverage",
                     "target_observed_steps", "rewards"):
            assert np.array_equal(getattr(paper, name), getattr(filtered, name)), name
        assert np.array_equal(paper.observations(), filtered.observations()[:, :, :3])


def _reference_filter(config, worlds_log_odds, increments_per_step, adjacencies):
    """The filter recomputed outside the world from each step's recovered readings."""
    kernel = belief.motion_kernel(config.target_speed)
    prior = np.log(config.n_targets / config.n_cells) - np.log1p(-config.n_targets / config.n_cells)
    m = config.n_uavs if config.belief_filter == "local" else 1
    ell = np.full((m, config.width, config.height), prior)
    for evidence, adjacency in zip(increments_per_step, adjacencies):
        pred = ndimage.convolve(1 / (1 + np.exp(-ell)), kernel[None], mode="reflect")
        pred = np.log(pred) - np.log1p(-pred)
        if config.belief_filter == "team":
            ell = pred + evidence.sum(axis=0, keepdims=True)
        else:
            w = belief.fusion_weights(adjacency)
            ell = np.einsum("ij,jxy->ixy", w, pred + np.einsum("ij,jxy->ixy", adjacency.astype(float), evidence))
        ell = np.clip(ell, -belief.Q_MAX, belief.Q_MAX)
    return ell


@pytest.mark.parametrize("mode", ["local", "team"])
def test_the_filter_is_the_bayes_update_of_the_readings_the_paper_maps_hold(mode):
    """Without communication (W = A = I) each UAV's readings are recoverable from its own paper map,
    ``Delta_t = Q_t - eta Q_{t-1}`` (eqs. (14)-(16)); the world's filter equals the filter of
    those readings recomputed independently (scipy's reflecting convolution for the prediction)."""
    config = get_scenario("train").replace(belief_filter=mode, comm_radius=0.0)
    world = World(config, 1)
    world.reset([11])
    rng = np.random.default_rng(1)
    previous, readings, adjacencies = world.log_odds[0].copy(), [], []
    for _ in range(25):
        world.step(rng.integers(0, 9, (1, config.n_uavs)))
        delta = world.log_odds[0] - config.decay * previous
        readings.append(-delta)
        adjacencies.append(world.adjacency[0])
        previous = world.log_odds[0].copy()
    expected = _reference_filter(config, None, readings, adjacencies)
    assert np.allclose(world.filter_log_odds[0], expected, atol=1e-8)


def test_the_filter_carries_evidence_the_paper_map_forgets():
    """UAVs hovering over static targets: after 15 steps the filter is sure of the target cells in
    their discs and of the empty ones, where the paper's map (eta = 0.1) is about one reading; the
    team belief is one map for all UAVs."""
    uavs = np.array([[4, 4], [14, 14], [4, 14], [14, 4], [10, 10]])
    targets = np.array([[4.5, 5.5], [13.2, 14.7], [5.5, 13.5], [15.5, 3.5], [10.5, 11.5], [0.5, 19.5],
                        [19.5, 0.5]])
    for mode in ("local", "team"):
        config = get_scenario("train").replace(belief_filter=mode, target_speed=0.0)
        world = World(config, 1)
        world.reset([7], {"uav_positions": uavs, "target_positions": targets})
        for _ in range(15):
            world.step(np.zeros((1, 5), dtype=np.int64))
        prob, paper = world.filtered_probability()[0], world.probability()[0]
        watched = targets[:5].astype(int)
        assert prob.shape == (5, 20, 20)
        assert prob[np.arange(5), watched[:, 0], watched[:, 1]].min() > 0.99
        sensed = world.search_status[0] > 0
        empty = sensed.copy()
        empty[:, watched[:, 0], watched[:, 1]] = False
        assert prob[empty].max() < 0.05
        assert paper[np.arange(5), watched[:, 0], watched[:, 1]].min() < 0.99
        if mode == "team":
            assert all(np.array_equal(prob[0], prob[i]) for i in range(5))


def test_filter_observation_channel_and_knowledge():
    config = get_scenario("train").replace(belief_filter="local", obs_filter=True, obs_summary=True, obs_clock=True)
    world = _run(config, seeds=(2,), steps=12)
    obs = world.observations()
    assert obs.shape[2] == 7  # P, E/t, L, two summaries, the filter, the clock (last)
    assert np.allclose(obs[:, :, 5], world.windows(world.filtered_probability()))
    # the summary averages the same filtered belief beyond the window, not the paper's P
    assert np.allclose(obs[:, :, 3], block_means(world.filtered_probability(), config.obs_size))
    assert not np.allclose(obs[:, :, 3], block_means(world.probability(), config.obs_size))
    assert np.all(obs[:, :, -1] == world.clock())
    k = world.knowledge(0)
    assert np.allclose(k.filtered, world.filtered_probability()[0])
    assert k.belief("filter") is k.filtered and k.belief("paper") is k.probability
    plain = _run(get_scenario("train"), seeds=(2,), steps=2).knowledge(0)
    assert plain.filtered is None
    with pytest.raises(ValueError, match="belief_filter"):
        plain.belief("filter")


def test_filter_survives_branching():
    config = get_scenario("train").replace(belief_filter="local")
    world = _run(config, seeds=(1, 2), steps=10)
    branch = world.replicate(1, 2)
    assert np.array_equal(branch.filter_log_odds[0], world.filter_log_odds[1])
    actions = np.zeros((2, config.n_uavs), dtype=np.int64)
    branch.step(actions)
    world.step(actions)
    assert np.array_equal(branch.filter_log_odds[1], world.filter_log_odds[1])


def test_filter_fields_are_checked():
    with pytest.raises(ValueError, match="belief_filter"):
        ScenarioConfig(belief_filter="kalman")
    with pytest.raises(ValueError, match="obs_filter"):
        ScenarioConfig(obs_filter=True)
    with pytest.raises(ValueError, match="obs_filter"):
        ScenarioConfig(belief_filter="local", obs_filter=1)


def test_order_channel_marks_the_earlier_linked_uavs():
    config = get_scenario("train").replace(belief_filter="local", obs_filter=True, obs_order=True, obs_clock=True,
                                           obs_size=11, n_uavs=8)
    world = _run(config, seeds=(5, 6, 7), steps=15)
    obs = world.observations()
    assert obs.shape[2] == 6  # P, E/t, L, the filter, the order, the clock (last)
    assert np.allclose(obs[:, :, 3], world.windows(world.filtered_probability()))
    order = obs[:, :, 4]
    half = config.obs_size // 2
    pos = world.uav_positions
    expected = np.zeros_like(order)
    for b in range(world.batch):  # an independent recount, UAV pair by UAV pair
        for i in range(config.n_uavs):
            for j in range(i):
                if np.hypot(*(pos[b, i] - pos[b, j])) <= config.comm_radius:
                    dx, dy = pos[b, j] - pos[b, i] + half
                    if 0 <= dx < config.obs_size and 0 <= dy < config.obs_size:
                        expected[b, i, dx, dy] = 1.0
    assert expected.sum() > 0 and np.array_equal(order, expected)
    assert not order[:, 0].any()  # UAV 0 decides first
    alone = _run(config.replace(comm_radius=0.0), seeds=(5,), steps=5).observations()
    assert not alone[:, :, 4].any()
    with pytest.raises(ValueError, match="obs_order"):
        ScenarioConfig(obs_order="yes")
    every = config.replace(obs_summary=True, obs_claims=True)
    channels = _run(every, seeds=(1,), steps=1).observations().shape[2]
    assert observation_channels(every) == MAX_OBSERVATION_CHANNELS == channels


def test_order_channel_in_the_pettingzoo_env():
    from pettingzoo.test import parallel_api_test

    from uav_marl.envs.search_track import parallel_env

    env = parallel_env("train", belief_filter="local", obs_filter=True, obs_order=True, obs_size=11, max_steps=20)
    parallel_api_test(env, num_cycles=25)
    obs, _ = env.reset(seed=3)
    assert obs["uav_0"].shape == (5, 11, 11) and not obs["uav_0"][4].any()
    assert env.observation_space("uav_1").shape == (5, 11, 11)


CLAIMS = dict(belief_filter="local", obs_filter=True, obs_claims=True, obs_clock=True, obs_size=11)


def test_claims_channel_marks_the_cells_the_earlier_linked_uavs_move_to():
    config = get_scenario("train").replace(n_uavs=8, **CLAIMS)
    world = _run(config, seeds=(5, 6, 7), steps=15)
    channel = claims_channel(config)
    assert channel == 4 and observation_channels(config) == 6
    assert not world.observations()[:, :, channel].any()  # filled by the one who decides
    rng = np.random.default_rng(1)
    actions = np.stack([[rng.choice(np.flatnonzero(m)) for m in world.masks[b]] for b in range(world.batch)])
    claims = world.claims_windows(actions)
    half, pos = config.obs_size // 2, world.uav_positions
    expected = np.zeros_like(claims)
    for b in range(world.batch):  # an independent recount, UAV pair by UAV pair
        for i in range(config.n_uavs):
            for j in range(i):
                if np.hypot(*(pos[b, i] - pos[b, j])) <= config.comm_radius:
                    dx, dy = pos[b, j] + MOVES[actions[b, j]] - pos[b, i] + half
                    if 0 <= dx < config.obs_size and 0 <= dy < config.obs_size:
                        expected[b, i, dx, dy] = 1.0
    assert expected.sum() > 0 and np.array_equal(claims, expected)
    later = actions.copy()
    later[:, 4:] = 0  # UAV i reads only the actions of UAVs j < i
    assert np.array_equal(world.claims_windows(later)[:, :5], claims[:, :5])
    # an unavailable (off-grid) move, where a UAV at the border has one, leaves it where it is, as in step()
    blocked = np.where(world.masks.all(axis=-1), 0, np.argmin(world.masks, axis=-1))
    assert blocked.any() and np.array_equal(world.claims_windows(blocked), world.claims_windows(0 * blocked))
    with pytest.raises(ValueError, match="obs_claims"):
        ScenarioConfig(obs_claims=2)


class _ClaimReader:
    """A feed-forward policy predictor that prefers the moves away from the claims it reads."""

    recurrent = False
    method = "claim-reader"

    def __init__(self, channel):
        self.channel, self.seen = channel, []

    def initial_state(self, rows):
        return None

    def action_probabilities(self, observations, masks, state=None, episode_start=None):
        self.seen.append(observations.copy())
        claims = observations[:, self.channel]
        half = claims.shape[-1] // 2
        near = np.array([claims[:, half + dx - 1 : half + dx + 2, half + dy - 1 : half + dy + 2].sum(axis=(1, 2))
                         for dx, dy in MOVES]).T
        logits = -near + 0.01 * np.arange(9)
        p = np.exp(logits) * masks
        return p / p.sum(axis=1, keepdims=True), None


def test_a_policy_reading_the_claims_decides_in_index_order():
    from uav_marl.sim.rollout import run_episodes

    config = get_scenario("train").replace(n_uavs=6, max_steps=12, **CLAIMS)
    channel = claims_channel(config)
    reader = _ClaimReader(channel)
    steps = []

    def record(world, obs, actions):
        assert np.array_equal(obs[:, :, channel], world.claims_windows(actions))  # filled from the team's actions
        steps.append(obs.copy())

    for mode in ("argmax", "spread", "sample"):
        reader.seen.clear(), steps.clear()
        rows = run_episodes(reader, config, [11, 12], method="claim-reader", action_mode=mode, batch=2,
                            on_batch_step=record)
        assert len(reader.seen) == config.max_steps * config.n_uavs  # one forward pass per UAV index and step
        for t, obs in enumerate(steps):
            for i in range(config.n_uavs):  # what UAV i's pass read is its row of the filled channel
                assert np.array_equal(reader.seen[t * config.n_uavs + i], obs[:, i])
        assert sum(obs[:, :, channel].sum() for obs in steps) > 0
        alone = [run_episodes(reader, config, [seed], method="claim-reader", action_mode=mode, batch=1)[0]
                 for seed in (11, 12)]  # an episode is the same alone and in a batch
        assert [r["team_return"] for r in alone] == [r["team_return"] for r in rows]
    with pytest.raises(ValueError, match="recurrent"):
        reader.recurrent = True
        run_episodes(reader, config, [11], method="claim-reader", action_mode="argmax", batch=1)


def test_a_teachers_demonstrations_record_its_own_claims():
    from uav_marl.learn.imitation import collect_demonstrations

    config = get_scenario("train").replace(n_uavs=6, max_steps=10, **CLAIMS)
    demos = collect_demonstrations("planner-filter", config, [21, 22])
    world = World(config, 2)
    world.reset([21, 22])
    channel = claims_channel(config)
    for t in range(config.max_steps):  # the recorded actions replayed: same worlds, same claims
        assert np.array_equal(demos.observations[:, t, :, channel], world.claims_windows(demos.actions[:, t]))
        world.step(demos.actions[:, t])
    assert demos.observations[:, :, :, channel].any()


def test_claims_channel_in_the_pettingzoo_env_and_recurrent_training_refused(tmp_path):
    from pettingzoo.test import parallel_api_test

    from uav_marl.common.errors import UsageError
    from uav_marl.envs.search_track import parallel_env
    from uav_marl.learn.runs import RunSpec
    from uav_marl.learn.train import train

    env = parallel_env("train", max_steps=20, **CLAIMS)
    parallel_api_test(env, num_cycles=25)
    obs, _ = env.reset(seed=3)
    assert obs["uav_1"].shape == (6, 11, 11) and not obs["uav_1"][4].any()
    spec = RunSpec("rmappo", "train", seed=0, timesteps=32, out=str(tmp_path), overrides=CLAIMS)
    with pytest.raises(UsageError, match="obs_claims.*feed-forward"):
        train(spec, progress=False)
    assert not any(tmp_path.iterdir())


def _claims_model(teacher=None, algo="mappo"):
    from uav_marl.envs.vec_env import make_vec_env
    from uav_marl.learn.train import build_model
    from uav_marl.methods import registry

    config = get_scenario("train").replace(n_uavs=6, max_steps=12, **CLAIMS)
    params = registry.get(algo).make_params(dict(n_envs=2, n_steps=16, batch_size=32, n_epochs=1, channels=4,
                                                 hidden=8, features_dim=16))
    venv = make_vec_env(config, 2, include_state=True, teacher=teacher)
    venv.seed(4)
    return config, build_model(algo, venv, params, seed=4)


def _collect(model):
    from stable_baselines3.common.callbacks import CallbackList

    from uav_marl.learn.callbacks import ClaimsCallback

    _, callback = model._setup_learn(10**6, CallbackList([ClaimsCallback()]))
    callback.on_training_start(locals(), globals())
    model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=model.n_steps)
    return model.rollout_buffer


def test_ppo_keeps_the_claims_its_policy_read_as_it_decoded_in_order():
    import torch

    config, model = _claims_model()
    buffer = _collect(model)
    channel = claims_channel(config)
    obs = {k: torch.as_tensor(v.reshape(-1, *v.shape[2:])) for k, v in buffer.observations.items()}
    assert obs["obs"][:, channel].sum() > 0 and not obs["obs"][0 :: config.n_uavs, channel].any()  # UAV 0: none
    from uav_marl.envs.vec_env import CLAIMS_KEY

    index = obs[CLAIMS_KEY].numpy()  # slot s is UAV s % n of its team: its table reads only UAVs j < s % n
    for i in range(config.n_uavs):
        assert (index[i :: config.n_uavs, i:] == -1).all()
    assert (index[:, :, :] >= 0).any()
    actions = torch.as_tensor(buffer.actions.reshape(-1))
    _, log_prob, _ = model.policy.evaluate_actions(obs, actions)  # PPO's update reads what each UAV read
    assert np.allclose(log_prob.detach().numpy(), buffer.log_probs.reshape(-1), atol=1e-5)
    blank = dict(obs, obs=obs["obs"].clone())
    blank["obs"][:, channel] = 0  # without its claims the UAVs' choices would have other probabilities
    _, other, _ = model.policy.evaluate_actions(blank, actions)
    assert not np.allclose(other.detach().numpy(), buffer.log_probs.reshape(-1), atol=1e-5)
    # SB3's predict decodes in order too: UAV 0 of each team reads no claims, the rows agree with forward
    with torch.no_grad():
        first = {k: v[: 2 * config.n_uavs] for k, v in obs.items()}
        first["obs"] = first["obs"].clone()
        first["obs"][:, channel] = 0
        greedy, _, _ = model.policy(first, deterministic=True)
        assert torch.equal(model.policy._predict(first, deterministic=True), greedy)


def test_the_env_lookup_gives_the_worlds_claims_and_the_teacher_answers_the_learners_moves():
    from uav_marl.envs.vec_env import CLAIMS_KEY, TrainingEnv, fill_claims
    from uav_marl.methods import registry

    config = get_scenario("train").replace(n_uavs=8, max_steps=30, **CLAIMS)
    env = TrainingEnv(config, include_state=True, teacher="planner-filter")
    obs, _ = env.reset(seed=9)
    rng = np.random.default_rng(2)
    channel, differs, agree = claims_channel(config), 0, 0.0
    planner = registry.get("planner-filter").make_predictor()
    for t in range(20):
        stacked = {k: np.stack([obs[a][k] for a in env.possible_agents]) for k in obs[env.possible_agents[0]]}
        assert not stacked["obs"][:, channel].any() and stacked[CLAIMS_KEY].shape == (8, 8, 9)
        actions = np.array([rng.choice(np.flatnonzero(m)) for m in stacked["action_mask"]])
        world = env.env.world.parent
        expected = world.claims_windows(actions[None])[0]
        knowledge = env.env.knowledge()
        planner.reset(config, seed=t)
        own = planner.predict(knowledge, deterministic=True)[0]
        planner.reset(config, seed=t)
        assert np.array_equal(planner.predict_given(knowledge, own), own)  # its own moves given: its own answer
        planner.reset(config, seed=t)
        answer = planner.predict_given(knowledge, actions)
        assert answer[0] == own[0]  # UAV 0 reads no earlier moves
        differs += int((answer != own).any())
        obs, _, _, _, infos = env.step(dict(zip(env.possible_agents, actions.tolist())))
        fill_claims(stacked, actions, np.array([infos[a]["teacher_label"] for a in env.possible_agents]))
        assert np.array_equal(stacked["obs"][:, channel], expected)
        # the env's labels are the teacher's answer to the learner's moves (its own generator breaks ties)
        agree += (stacked["teacher_action"][:, 0] == answer).mean() / 20
    assert differs > 0 and agree > 0.95
    aco = registry.get("aco").make_predictor()  # UAVs that decide at once: the given moves change nothing
    aco.reset(config, seed=1)
    alone = aco.predict(knowledge, deterministic=True)[0]
    aco.reset(config, seed=1)
    assert np.array_equal(aco.predict_given(knowledge, actions), alone)


@pytest.mark.parametrize("layout", [{}, {"channels_last": True, "mask_in_observation": True}])
def test_the_aec_form_fills_the_claims_as_the_agents_act_in_turn(layout):
    from pettingzoo.test import api_test

    import uav_marl
    from uav_marl.sim.rollout import run_episodes

    config = get_scenario("train").replace(n_uavs=6, max_steps=15, **CLAIMS)
    api_test(uav_marl.env(config, **layout), num_cycles=20)
    channel = claims_channel(config)
    reader = _ClaimReader(channel)
    aec = uav_marl.env(config, **layout)
    aec.reset(seed=31)
    marked = 0
    for _agent in aec.agent_iter():
        obs, _, term, trunc, info = aec.last()
        if term or trunc:
            aec.step(None)
            continue
        window = obs["observation"] if layout else obs
        window = np.moveaxis(window, -1, 0) if layout else window
        marked += window[channel].sum()
        probs, _ = reader.action_probabilities(window[None], info["action_mask"][None])
        aec.step(int(np.argmax(probs[0])))
    metrics = aec.unwrapped.metrics()
    # the same reader decoded in order by the harness, on the same episode: the same rates
    row = run_episodes(reader, config, [31], method="claim-reader", action_mode="argmax", batch=1)[0]
    assert marked > 0
    assert (metrics["observation_rate"], metrics["exploration_rate"]) == (row["observation_rate"],
                                                                          row["exploration_rate"])


def test_dagger_on_the_claims_keeps_the_teachers_answers_in_the_buffer():
    config, model = _claims_model(teacher="planner-filter", algo="mappo-dagger-planner-claims")
    buffer = _collect(model)
    labels = buffer.observations["teacher_action"].reshape(-1).astype(int)
    masks = buffer.observations["action_mask"].reshape(-1, 9)
    assert len(set(labels)) > 3 and masks[np.arange(len(labels)), labels].all()  # labelled, and allowed moves
