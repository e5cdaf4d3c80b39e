"""The team-level rollout: action modes, lockstep, batched episodes equal to one-by-one runs."""

import numpy as np
import pandas as pd
import pytest
import torch

from uav_marl import ScenarioConfig
from uav_marl.bench.harness import EpisodeTask, make_predictor
from uav_marl.bench.runner import run_tasks
from uav_marl.bench.stats import summarize
from uav_marl.bench.store import read_rows
from uav_marl.common.paths import shipped_models
from uav_marl.envs.search_track import UavSearchTrackEnv
from uav_marl.learn.train import TrainParams, build_model, make_training_env, policy_predictor
from uav_marl.methods import registry
from uav_marl.sim.rollout import EpisodeStats, colocated_rank, controller_seed, is_policy, run_episodes, select_actions

TINY = dict(n_envs=2, n_steps=8, batch_size=16, n_epochs=1, features_dim=16, channels=4, hidden=8, lstm_hidden=8)
CONFIG = ScenarioConfig(width=12, height=10, n_uavs=3, n_targets=4, max_steps=25)


@pytest.fixture(scope="module", params=["ippo", "rmappo"])
def policy(request):
    torch.manual_seed(0)
    params = TrainParams(**TINY)
    model = build_model(request.param, make_training_env(CONFIG, request.param, params), params, seed=0)
    return policy_predictor(model, request.param, CONFIG.obs_size)


def test_select_actions_by_mode():
    probs = np.array([[0.1, 0.6, 0.3, 0, 0, 0, 0, 0, 0]] * 3)
    masks = np.ones((3, 9), dtype=np.int8)
    cells = np.array([[2, 2], [2, 2], [5, 1]])
    assert select_actions(probs, masks, "argmax").tolist() == [1, 1, 1]
    assert select_actions(probs, masks, "spread", cells=cells).tolist() == [1, 2, 1]  # 2nd in a cell: 2nd best
    masks[0, 1] = 0
    assert select_actions(probs, masks, "argmax")[0] == 2  # never an unavailable action
    draws = np.stack([select_actions(probs, masks, "sample", np.random.default_rng(s)) for s in range(400)])
    assert set(np.unique(draws[:, 0])) == {0, 2} and set(np.unique(draws[:, 1])) == {0, 1, 2}
    assert abs((draws[:, 1] == 1).mean() - 0.6) < 0.08
    assert colocated_rank(np.array([[0, 0], [1, 1], [0, 0], [0, 0]])).tolist() == [0, 0, 1, 2]
    with pytest.raises(ValueError, match="action mode must be one of"):
        select_actions(probs, masks, "greedy")


def test_lockstep_under_argmax_and_the_spread_answer(policy):
    """Two UAVs that start in one cell see the same window at every step: a shared argmax policy
    glues them for the whole episode; ``spread`` separates them at the first step."""
    start = {"uav_positions": [[4, 4], [4, 4], [9, 2]]}
    tracks = {}
    for mode in ("argmax", "spread", "sample"):
        cells: list = []
        run_episodes(policy, CONFIG, [3], policy.method, mode, options=start,
                     on_step=lambda k, world, cells=cells: cells.append(world.uav_positions.copy()))
        tracks[mode] = np.array(cells)
    glued = (tracks["argmax"][:, 0] == tracks["argmax"][:, 1]).all(axis=1)
    assert glued.all()
    assert (tracks["spread"][1, 0] != tracks["spread"][1, 1]).any()
    assert not ((tracks["sample"][:, 0] == tracks["sample"][:, 1]).all(axis=1)).all()


def env_episodes(predictor, config, seeds, method, mode="native"):
    """The episodes of ``seeds`` played by hand through the PettingZoo env (an independent loop:
    ``reset(seed=...)``, ``step_team``), scored like the rollout scores them."""
    rows = []
    for seed in seeds:
        env = UavSearchTrackEnv(config)
        env.reset(seed=seed)
        n, policy = config.n_uavs, is_policy(predictor)
        rng = np.random.default_rng(controller_seed(method, seed))
        state = predictor.initial_state(n) if policy else None
        if not policy:
            predictor.reset(config, seed=controller_seed(method, seed))
        stats, start = EpisodeStats(config, np.zeros(n)), np.ones(n, dtype=bool)
        while env.agents:
            if policy:
                probs, state = predictor.action_probabilities(env.world.observations(), env.world.masks, state, start)
                actions = select_actions(probs, env.world.masks, mode, rng, env.world.uav_positions)
            else:
                actions, state = predictor.predict(env.knowledge(), state=state, episode_start=start)
            start[:] = False
            rewards = env.step_team(np.asarray(actions))
            stats.update(env.uav_positions, env.target_cells, rewards)
        rows.append(stats.result(env.metrics(), env.t))
    return rows


def _same(rows_a, rows_b):
    for a, b in zip(rows_a, rows_b, strict=True):
        for key in ("observation_rate", "exploration_rate", "team_return", "distinct_cells", "colocated_fraction"):
            assert a[key] == pytest.approx(b[key], rel=1e-9, abs=1e-9), key


def test_batched_episodes_equal_one_by_one(policy):
    """Lockstep episodes in one World = one at a time = played by hand through the PettingZoo env."""
    seeds = [11, 12, 13, 14, 15]
    for mode in ("argmax", "sample", "spread"):
        together = run_episodes(policy, CONFIG, seeds, policy.method, mode, batch=5)
        alone = [run_episodes(policy, CONFIG, [s], policy.method, mode, batch=1)[0] for s in seeds]
        through_env = env_episodes(policy, CONFIG, seeds, policy.method, mode)
        _same(together, alone)
        _same(together, through_env)


@pytest.mark.parametrize("method", registry.names("heuristic"))
def test_batched_heuristic_episodes_equal_the_env_path(method):
    seeds = [21, 22, 23]
    config = CONFIG.replace(**registry.get(method).eval_overrides())  # the filter variants keep their belief
    together = run_episodes(make_predictor(method), config, seeds, method, batch=3)
    through_env = env_episodes(make_predictor(method), config, seeds, method)
    _same(together, through_env)


def test_action_mode_is_recorded_and_never_mixed(tmp_path):
    from uav_marl.learn.train import RunSpec, train

    spec = RunSpec("ippo", "train", 0, 16, str(tmp_path / "runs"), dict(TINY), eval_every=16, eval_episodes=1,
                   final_eval_episodes=1, checkpoint_every=16, overrides=dict(max_steps=10))
    train(spec, progress=False)
    model = str(spec.directory / "policy.json")
    tasks = [EpisodeTask("ippo", "train", 3, 100 + k, model=model, action_mode=mode, overrides={"max_steps": 12})
             for mode in ("argmax", "sample") for k in range(3)]
    tasks += [EpisodeTask("random", "train", 3, 100 + k, overrides={"max_steps": 12}) for k in range(3)]
    out = tmp_path / "ep.csv"
    assert run_tasks(tasks, out) == 9
    rows = read_rows(out)
    assert sorted(rows.action_mode.unique()) == ["argmax", "native", "sample"]
    summary = summarize(rows)
    assert len(summary) == 3 and (summary.episodes == 3).all()
    assert set(zip(summary.method, summary.action_mode)) == {("ippo", "argmax"), ("ippo", "sample"),
                                                             ("random", "native")}
    with pytest.raises(ValueError, match="decides by its own rule"):
        run_episodes(make_predictor("random"), CONFIG, [1], "random", "argmax")
    assert pd.read_csv(out).columns[3] == "action_mode"
    assert run_tasks(tasks, out) == 0  # keys include the mode: nothing reruns


@pytest.mark.parametrize("method", [m for m in registry.names("learned")
                                    if registry.get(m).variant_of is None or shipped_models(m)])
def test_a_shipped_model_of_each_algorithm_runs_through_the_harness(method):
    from uav_marl.bench.harness import default_models, run_chunk

    models = default_models(method)
    seeds = 3 if registry.get(method).variant_of else 5
    assert len(models) >= seeds, f"results/models/{method} should hold {seeds} training seeds or more"
    rows = run_chunk([EpisodeTask(method, "30x30", 4, 7 + k, model=str(models[0]), overrides={"max_steps": 20})
                      for k in range(2)])
    assert [r["steps"] for r in rows] == [20, 20] and rows[0]["run"].startswith(models[0].stem + "@")
    assert rows[0]["params"].startswith("train-") and rows[0]["action_mode"] == "sample"


def test_hooks_see_every_episode_across_batches():
    """``on_step`` gets each episode's own copy, by its index in ``seeds``, after the reset and every
    step, whatever batch it ran in; its last view is the episode's result."""
    seeds, steps = [5, 6, 7], 4
    seen: dict[int, list] = {}

    def hook(k, world):
        seen.setdefault(k, []).append((world.t, world.uav_positions.copy(), world.metrics()["exploration_rate"]))

    rows = run_episodes(make_predictor("acmommt"), CONFIG, seeds, "acmommt", batch=2, steps=steps, on_step=hook)
    assert sorted(seen) == [0, 1, 2]
    for k, seed in enumerate(seeds):
        assert [t for t, _, _ in seen[k]] == list(range(steps + 1))
        assert seen[k][-1][2] == rows[k]["exploration_rate"]
        alone = []
        run_episodes(make_predictor("acmommt"), CONFIG, [seed], "acmommt", steps=steps,
                     on_step=lambda _, world, alone=alone: alone.append(world.uav_positions.copy()))
        np.testing.assert_array_equal(np.array([c for _, c, _ in seen[k]]), np.array(alone))
