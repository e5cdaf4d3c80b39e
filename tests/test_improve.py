"""The fitted-critic step (``uav_marl.learn.improve``): labels on branched worlds, the critic, the exact merge,
and the step inside ``uav-marl train``."""

import json

import numpy as np
import pytest
import torch
from gymnasium import spaces

from uav_marl import ScenarioConfig
from uav_marl.learn.improve import (
    Improved,
    LabelledRows,
    fit_critic,
    label,
    load_chunks,
    merge,
)
from uav_marl.learn.train import RunSpec, train
from uav_marl.methods import registry
from uav_marl.policy.networks import policy_kwargs
from uav_marl.policy.predictors import actor_observation_space, export_policy, load_policy

TINY = dict(n_envs=2, n_steps=8, batch_size=24, n_epochs=1, features_dim=16, channels=4, hidden=8, lstm_hidden=8)
SMALL = ScenarioConfig(width=8, height=7, n_uavs=2, n_targets=3, max_steps=9, obs_size=5)


@pytest.fixture(autouse=True)
def one_thread():
    torch.set_num_threads(1)


def start_policy(tmp_path, config=SMALL, seed=0):
    """An untrained ``mappo-fpi-aco`` policy of the tiny width, shipped and loaded as a run's is."""
    spec = registry.get("mappo-fpi-aco")
    params = spec.make_params({**TINY, "improve_episodes": 2})
    torch.manual_seed(seed)
    policy = spec.policy_class()(actor_observation_space(config.obs_size), spaces.Discrete(9), lambda _: 0.0,
                                 **policy_kwargs(params, spec.centralised, spec.recurrent, inference=True))
    import dataclasses

    meta = {"method": "mappo-fpi-aco", "algo": "mappo-fpi-aco", "recurrent": False, "centralised": True,
            "obs_size": config.obs_size, "obs_channels": 3, "params": dataclasses.asdict(params)}
    _, js = export_policy(policy, tmp_path / "start", meta)
    return load_policy(js), meta


def test_labels_resume_chunk_by_chunk_and_are_zero_at_the_policys_own_action(tmp_path):
    pred, _ = start_policy(tmp_path)
    folder = tmp_path / "chunks"
    written = []
    label(pred, SMALL, folder, [11, 12, 13], batch=2, horizon=3, every=2, futures=2, log=written.append)
    assert [w["chunk"] for w in written] == [11, 13]
    first = {f.name: f.stat().st_mtime_ns for f in folder.glob("chunk_*.npz")}
    label(pred, SMALL, folder, [11, 12, 13], batch=2, horizon=3, every=2, futures=2, log=written.append)
    assert len(written) == 2 and {f.name: f.stat().st_mtime_ns for f in folder.glob("chunk_*.npz")} == first
    data = load_chunks(folder)
    assert list(data["episode_seed"]) == [11, 12, 13] and sorted(set(data["t"])) == [0, 2, 4, 6, 8]
    rows, n = data["base"].shape
    own = np.take_along_axis(data["gain_obs"], data["base"][..., None].astype(int), axis=2)
    np.testing.assert_array_equal(own, 0.0)  # each branch is paired with the own action's, same futures
    for gain in ("gain_obs", "gain_expl"):  # nan exactly where the action is unavailable
        np.testing.assert_array_equal(np.isnan(data[gain]), ~data["masks"])
    assert np.abs(np.nan_to_num(data["gain_expl"])).max() > 0  # some action changes what is covered
    # the same seeds label the same gains in another folder (fresh futures are drawn from the seeds)
    label(pred, SMALL, tmp_path / "again", [11, 12], batch=2, horizon=3, every=2, futures=2)
    again = load_chunks(tmp_path / "again")
    np.testing.assert_array_equal(again["gain_obs"], data["gain_obs"][:len(again["gain_obs"])])


def test_the_merged_network_is_the_improved_policy_exactly(tmp_path):
    pred, meta = start_policy(tmp_path)
    label(pred, SMALL, tmp_path / "chunks", list(range(20, 26)), batch=3, horizon=3, every=2, futures=1)
    rows = LabelledRows.from_chunks(load_chunks(tmp_path / "chunks"))
    critic, history = fit_critic(pred.policy, rows, epochs=2, lr=3e-3, report_ws=(0.6,))
    assert len(history) == 2 and {"r2_obs", "r2_expl", "w0.6_fitted_pick_gain_expl_e3"} <= set(history[-1])
    merged = load_policy(merge(pred.policy, critic, 0.6, 0.2, meta, tmp_path / "merged"))
    info = json.loads((tmp_path / "merged.json").read_text())
    assert (info["params"]["hidden"], info["params"]["channels"]) == (2 * TINY["hidden"], 2 * TINY["channels"])
    target = Improved(pred, critic.advantage(0.6), 0.2)
    got = merged.action_probabilities(rows.obs, rows.masks)[0]
    want = target.action_probabilities(rows.obs, rows.masks)[0]
    np.testing.assert_allclose(got, want, atol=1e-5)
    start = pred.action_probabilities(rows.obs, rows.masks)[0]
    assert np.abs(got - start).max() > 1e-3  # the step moved the policy
    assert (got[~rows.masks] == 0).all()  # and it still masks


def test_train_runs_the_step_and_ships_the_improved_policy(tmp_path):
    params = {**TINY, "bc_episodes": 2, "improve_episodes": 3, "improve_horizon": 3, "improve_epochs": 1}
    spec = RunSpec("mappo-fpi-aco", "train", seed=1, timesteps=16, out=str(tmp_path), params=params,
                   eval_every=10**6, eval_episodes=1, final_eval_episodes=2, checkpoint_every=10**6,
                   overrides=dict(max_steps=6))
    final = train(spec, progress=False)
    run = spec.directory
    shipped = json.loads((run / "policy.json").read_text())
    start = json.loads((run / "improve" / "start.json").read_text())
    assert shipped["params"]["hidden"] == 2 * start["params"]["hidden"] == 2 * TINY["hidden"]
    assert shipped["final_eval"] == final == json.loads((run / "final_eval.json").read_text())
    summary = json.loads((run / "improve" / "summary.json").read_text())
    assert summary["label_seeds"] == [5_100_000, 5_100_002]
    assert summary["merged"]["max_abs_probability_difference"] < 1e-5
    assert len(list((run / "improve" / "chunks").glob("chunk_*.npz"))) == 1
    load_policy(run / "policy.json", expect_method="mappo-fpi-aco")  # loads as the method it names
    assert train(spec, resume=True, progress=False) == final  # finished: nothing is redone


def test_the_step_needs_the_paper_layout_and_a_feed_forward_policy(tmp_path):
    with pytest.raises(ValueError, match="improve_episodes > 0 needs layout 'paper'"):
        registry.get("mappo-fpi-aco").make_params({"layout": "sb3"})
    with pytest.raises(ValueError, match="improve_tau must be > 0"):
        registry.get("mappo-fpi-aco").make_params({"improve_tau": 0})
    from uav_marl.common.errors import UsageError

    with pytest.raises(UsageError, match="needs a feed-forward policy"):
        train(RunSpec("rmappo", "train", seed=0, timesteps=8, out=str(tmp_path),
                      params={**TINY, "improve_episodes": 1}), progress=False)


def test_labels_of_another_start_are_set_aside_not_reused(tmp_path):
    from uav_marl.learn.improve import improve_run

    params = registry.get("mappo-fpi-aco").make_params({**TINY, "improve_episodes": 2, "improve_horizon": 2,
                                                        "improve_epochs": 1})
    start_policy(tmp_path / "a")
    run = tmp_path / "run"
    run.mkdir()
    for name in ("start.json", "start.pt"):
        (run / name.replace("start", "policy")).write_bytes((tmp_path / "a" / name).read_bytes())
    assert improve_run(run / "policy.json", SMALL, params, 0, run / "improve", evaluate=lambda pred: {"ok": 1}) == {
        "ok": 1}
    assert json.loads((run / "policy.json").read_text())["params"]["hidden"] == 2 * TINY["hidden"]
    old = json.loads((run / "improve" / "start.json").read_text())["sha256"]
    start_policy(tmp_path / "b", seed=1)  # another start policy of the same run (as after an extension)
    for name in ("start.json", "start.pt"):
        (run / name.replace("start", "policy")).write_bytes((tmp_path / "b" / name).read_bytes())
    improve_run(run / "policy.json", SMALL, params, 0, run / "improve", evaluate=lambda pred: {})
    assert (run / f"improve_{old[:8]}" / "chunks").is_dir()  # the first start's labels, kept aside
    assert json.loads((run / "improve" / "start.json").read_text())["sha256"] != old
