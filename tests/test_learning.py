"""Learned baselines with tiny budgets: the SuperSuit adapter's fixes, masking, train/save/load."""

import json

import numpy as np
import pytest
import torch

from uav_marl import ScenarioConfig
from uav_marl.envs.vec_env import make_vec_env
from uav_marl.learn.train import (
    RunSpec,
    TrainParams,
    build_model,
    make_training_env,
    train,
)
from uav_marl.methods import registry
from uav_marl.policy.predictors import load_policy, load_sb3_policy

ALGORITHMS = registry.names("learned")

TINY = dict(n_envs=2, n_steps=8, batch_size=24, n_epochs=1, features_dim=16, channels=4, hidden=8, lstm_hidden=8)
SMALL = ScenarioConfig(width=9, height=7, n_uavs=3, n_targets=3, max_steps=12)


@pytest.fixture(autouse=True)
def one_thread():
    torch.set_num_threads(1)


def test_time_limit_is_truncation_with_terminal_observation():
    venv = make_vec_env(SMALL, n_copies=2)
    venv.seed(0)
    venv.reset()
    for step in range(SMALL.max_steps):
        _, _, dones, infos = venv.step(np.zeros(venv.num_envs, dtype=np.int64))
        last = step == SMALL.max_steps - 1
        assert dones.all() == last and dones.any() == last
    assert all(info["TimeLimit.truncated"] for info in infos)
    assert all("terminal_observation" in info for info in infos)
    assert len({id(info) for info in infos}) == len(infos)  # one dict per slot


def test_with_the_clock_the_time_limit_is_terminal():
    config = SMALL.replace(obs_clock=True)
    venv = make_vec_env(config, n_copies=2, include_state=True)
    assert venv.observation_space["obs"].shape == (4, 7, 7) and venv.observation_space["state"].shape == (5, 9, 7)
    venv.seed(0)
    obs = venv.reset()
    assert (obs["obs"][:, -1] == 0).all() and (obs["state"][:, 3] == 0).all()
    for step in range(config.max_steps):
        obs, _, dones, infos = venv.step(np.zeros(venv.num_envs, dtype=np.int64))
        if step == config.max_steps - 2:
            assert np.allclose(obs["state"][:, 3], (step + 1) / config.max_steps)
    assert dones.all()
    assert not any(info.get("TimeLimit.truncated") for info in infos)  # no bootstrap past the horizon
    assert all((info["terminal_observation"]["obs"][-1] == 1).all() for info in infos)  # t = T
    assert (obs["obs"][:, -1] == 0).all() and (obs["state"][:, 3] == 0).all()  # the next episode at t = 0


def test_seed_reproduces_and_copies_differ():
    def first_obs(seed):
        venv = make_vec_env(SMALL, n_copies=2, include_state=True)
        venv.seed(seed)
        return venv.reset()

    a, b, c = first_obs(5), first_obs(5), first_obs(6)
    np.testing.assert_array_equal(a["state"], b["state"])
    assert not np.array_equal(a["state"], c["state"])
    n = SMALL.n_uavs
    assert not np.array_equal(a["state"][0], a["state"][n])  # copy 0 and copy 1 are different episodes


def test_action_masks_answered_for_maskable_ppo():
    from sb3_contrib import MaskablePPO

    venv = make_vec_env(SMALL, n_copies=2)
    venv.seed(0)
    obs = venv.reset()
    masks = venv.env_method("action_masks")
    assert venv.has_attr("action_masks")
    np.testing.assert_array_equal(np.stack(masks), obs["action_mask"].astype(bool))
    model = MaskablePPO("MultiInputPolicy", venv, n_steps=8, batch_size=16, n_epochs=1, seed=0)
    model.learn(32)


def test_truncation_bootstraps_the_value():
    params = TrainParams(**{**TINY, "normalize_reward": False, "n_steps": SMALL.max_steps})
    venv = make_training_env(SMALL, "ippo", params)
    model = build_model("ippo", venv, params, seed=0)
    raw = {}

    original = venv.step_wait

    def step_wait():
        obs, rewards, dones, infos = original()
        raw["rewards"], raw["infos"] = rewards.copy(), infos
        return obs, rewards, dones, infos

    venv.step_wait = step_wait
    _, callback = model._setup_learn(SMALL.max_steps * venv.num_envs, None)
    model.collect_rollouts(venv, callback, model.rollout_buffer, n_rollout_steps=SMALL.max_steps)
    terminal = {k: np.stack([i["terminal_observation"][k] for i in raw["infos"]])
                for k in raw["infos"][0]["terminal_observation"]}
    with torch.no_grad():
        values = model.policy.predict_values(model.policy.obs_to_tensor(terminal)[0]).numpy().ravel()
    stored = model.rollout_buffer.rewards[-1]
    np.testing.assert_allclose(stored, raw["rewards"] + model.gamma * values, rtol=1e-5, atol=1e-5)
    assert np.abs(values).max() > 0


def test_masked_actions_never_sampled():
    from uav_marl.sim.grid import N_ACTIONS

    params = TrainParams(**TINY)
    venv = make_training_env(SMALL, "ippo", params)
    model = build_model("ippo", venv, params, seed=0)
    rng = np.random.default_rng(0)
    masks = (rng.random((256, N_ACTIONS)) < 0.4).astype(np.float32)
    masks[:, 0] = 1.0
    obs = {"obs": rng.random((256, 3, 7, 7)).astype(np.float32), "action_mask": masks}
    for _ in range(20):
        actions, _ = model.predict(obs, deterministic=False)
        assert masks[np.arange(256), actions].all()
    tensor_obs, _ = model.policy.obs_to_tensor(obs)
    with torch.no_grad():
        dist = model.policy.get_distribution(tensor_obs)
        probs = dist.distribution.probs.numpy()
    assert probs[masks == 0].max() < 1e-12
    # Training sees the mask too: log-probs of the actions in the buffer come from masked logits.
    model.learn(64)
    buf = model.rollout_buffer
    taken = buf.actions.reshape(-1).astype(int)
    stored_masks = buf.observations["action_mask"].reshape(-1, N_ACTIONS)
    assert stored_masks[np.arange(len(taken)), taken].all()


@pytest.mark.parametrize("algo", ["ippo", "rmappo"])
def test_the_mask_is_read_from_the_observation_each_distribution_is_made_from(algo):
    from uav_marl.sim.grid import N_ACTIONS

    params = TrainParams(**TINY)
    venv = make_training_env(SMALL, algo, params)
    model = build_model(algo, venv, params, seed=0)
    policy, recurrent = model.policy, registry.get(algo).recurrent
    rng = np.random.default_rng(1)
    obs = {key: rng.random((4, *space.shape)).astype(np.float32) for key, space in policy.observation_space.items()}
    n = 4
    extra = ()
    if recurrent:
        shape = (policy.lstm_actor.num_layers, n, policy.lstm_actor.hidden_size)
        extra = ((torch.zeros(shape), torch.zeros(shape)), torch.ones(n))
        lstm_states = type("States", (), {"pi": extra[0], "vf": extra[0]})()

    def masked(mask):
        tensor_obs, _ = policy.obs_to_tensor({**obs, "action_mask": mask})
        with torch.no_grad():
            dist = policy.get_distribution(tensor_obs, *extra)
            dist = dist[0] if recurrent else dist
            actions = torch.zeros(n, dtype=torch.long)  # action 0: allowed in `a`, not in `b`
            if recurrent:
                _, log_prob, _ = policy.evaluate_actions(tensor_obs, actions, lstm_states, extra[1])
                forward = policy.forward(tensor_obs, lstm_states, extra[1])
            else:
                _, log_prob, _ = policy.evaluate_actions(tensor_obs, actions)
                forward = policy.forward(tensor_obs)
        return dist.distribution.probs.numpy(), log_prob.numpy(), forward[0].numpy()

    a = np.zeros((n, N_ACTIONS), np.float32)
    a[:, 0] = 1
    b = 1 - a
    probs_a, logp_a, act_a = masked(a)
    probs_b, logp_b, act_b = masked(b)  # no mask left over from the call before
    assert np.allclose(probs_a[:, 0], 1) and probs_b[:, 0].max() < 1e-12
    assert np.allclose(logp_a, 0, atol=1e-6) and logp_b.max() < -1e6
    assert (act_a == 0).all() and (act_b != 0).all()
    with pytest.raises(RuntimeError, match="action_mask"):
        policy._get_action_dist_from_latent(torch.zeros(n, params.hidden))


@pytest.mark.parametrize("algo", ALGORITHMS)
def test_each_algorithm_trains_saves_loads_predicts(algo, tmp_path):
    # a method with the fitted-critic step ships the improved policy; the run's own one (compared with
    # its SB3 zip here) is kept in improve/ (tests/test_improve.py checks the step)
    improves = bool(registry.get(algo).defaults.get("improve_episodes"))
    params = {**TINY, "improve_episodes": 2} if improves else dict(TINY)
    if registry.get(algo).defaults.get("teacher"):  # a few demonstrations are enough to exercise the cloning
        params["bc_episodes"] = 16
    if registry.get(algo).defaults.get("bc_point_episodes"):  # and one at each of Fig. 7's points
        params["bc_point_episodes"] = 1
    steps = 40
    spec = RunSpec(algo, "train", seed=1, timesteps=steps, out=str(tmp_path), params=params,
                   eval_every=20, eval_episodes=1, final_eval_episodes=1, checkpoint_every=20,
                   overrides=dict(max_steps=10))
    final = train(spec, progress=False)
    run = spec.directory
    assert (run / "model.zip").exists() and (run / "run.json").exists()
    meta = json.loads((run / "run.json").read_text())
    assert meta["timesteps_env"] == steps and meta["timesteps_agent"] == steps * 5
    assert meta["eval_modes"] == ["argmax", "sample", "spread"]
    assert meta["device"] == "cpu"  # the device the run trained on
    from uav_marl.learn.runs import STAGES

    assert meta["stages"] == list(STAGES)  # each stage recorded as it was done, in order
    import pandas as pd

    curve = pd.read_csv(run / "learning_curve.csv")
    evals = curve[curve.source == "eval"]
    assert set(evals.action_mode) == {"argmax", "sample", "spread"}
    assert set(evals.env_steps) >= {0, 20, 40} - set(range(steps + 1, 41))
    assert set(final) == {"argmax", "sample", "spread"}
    assert all(0 <= m["observation_rate"] <= 1 for m in final.values())
    # The shipped format (weights + JSON, no pickles) loads and acts like the SB3 zip.
    own = run / "improve" / "start.json" if improves else run / "policy.json"
    shipped = load_policy(own, expect_method=algo)
    trusted = load_sb3_policy(run / "model.zip", algo)
    assert shipped.recurrent == registry.get(algo).recurrent
    assert json.loads(own.read_text())["parameters"] < sum(
        p.numel() for p in trusted.policy.parameters())  # the critic is not shipped
    from uav_marl.sim.rollout import run_episodes

    config = ScenarioConfig(width=30, height=30, n_uavs=3, n_targets=5, max_steps=15,
                            **registry.get(algo).eval_overrides())  # what the variant observes
    for mode in ("argmax", "sample", "spread"):
        a = run_episodes(shipped, config, [7, 8], algo, mode)
        b = run_episodes(trusted, config, [7, 8], algo, mode)
        assert [r["team_return"] for r in a] == pytest.approx([r["team_return"] for r in b])
        assert all(r["steps"] == 15 for r in a)  # runs on another scale and UAV count


def test_rollout_rows_record_the_training_episodes(tmp_path):
    params = dict(TINY, n_steps=10)
    spec = RunSpec("ippo", "train", seed=0, timesteps=60, out=str(tmp_path), params=params, eval_every=1000,
                   eval_episodes=1, final_eval_episodes=1, checkpoint_every=1000, overrides=dict(max_steps=10))
    train(spec, progress=False)
    import pandas as pd

    curve = pd.read_csv(spec.directory / "learning_curve.csv")
    rollout = curve[curve.source == "rollout"]
    assert len(rollout) >= 3 and (rollout.episodes == params["n_envs"]).all()
    assert rollout.entropy.iloc[1:].between(0, np.log(9) + 1e-6).all()  # from the update before
    assert rollout.observation_rate.between(0, 1).all()


def test_same_seed_same_first_update():
    def first_update(seed):
        params = TrainParams(**TINY)
        venv = make_training_env(SMALL, "mappo", params)
        model = build_model("mappo", venv, params, seed=seed)
        model.learn(params.n_envs * SMALL.n_uavs * params.n_steps)
        return torch.cat([p.detach().flatten() for p in model.policy.parameters()])

    a, b, c = first_update(3), first_update(3), first_update(4)
    assert torch.equal(a, b)
    assert not torch.equal(a, c)


def test_resume_continues_from_checkpoint_and_falls_back_past_a_damaged_one(tmp_path, capsys):
    base = dict(algo="ippo", scenario="train", seed=0, out=str(tmp_path), params=dict(TINY), eval_every=16,
                eval_episodes=1, final_eval_episodes=1, checkpoint_every=16, overrides=dict(max_steps=8))
    train(RunSpec(timesteps=64, **base), progress=False)
    run = tmp_path / "train__ippo__0"
    (run / "model.zip").unlink()  # as if interrupted after the last checkpoint
    (run / "final_eval.json").unlink()
    ckpts = sorted((run / "checkpoints").glob("state_*.json"))
    assert len(ckpts) >= 3, "checkpoints written"
    assert not list((run / "checkpoints").glob("*.zip")) + list((run / "checkpoints").glob("*.pkl"))  # no pickles
    pt = ckpts[-1].with_suffix(".pt")
    pt.write_bytes(pt.read_bytes()[:100])  # a truncated latest checkpoint
    ckpts[-2].write_text("{")  # and a damaged record of the one before
    train(RunSpec(timesteps=64, **base), resume=True, progress=False)
    err = capsys.readouterr().err
    assert f"checkpoint {ckpts[-1].name} does not load" in err and "SHA-256 differs" in err
    assert f"checkpoint {ckpts[-2].name} does not load" in err
    import pandas as pd

    curve = pd.read_csv(run / "learning_curve.csv")
    evals = curve[(curve.source == "eval") & (curve.action_mode == "argmax")]
    assert evals["env_steps"].is_monotonic_increasing and not evals["env_steps"].duplicated().any()
    assert evals["env_steps"].max() >= 64 and (run / "model.zip").exists()
    from uav_marl.common.errors import UsageError

    with pytest.raises(UsageError, match="exists; pass --resume"):
        train(RunSpec(timesteps=64, **base), progress=False)
    with pytest.raises(UsageError, match="other settings .*learning_rate"):
        train(RunSpec(timesteps=64, **{**base, "params": dict(TINY, learning_rate=1e-3)}), resume=True,
              progress=False)
    with pytest.raises(UsageError, match="--timesteps 64"):  # a larger budget extends (test_imitation)
        train(RunSpec(timesteps=32, **base), resume=True, progress=False)


def test_bad_train_params_named():
    from uav_marl.learn.train import check_train_params

    with pytest.raises(TypeError, match="lr"):
        check_train_params("ippo", {"lr": 1})
    with pytest.raises(ValueError, match="unknown method 'ppo'"):
        check_train_params("ppo", {})
    with pytest.raises(ValueError, match="gamma"):
        check_train_params("ippo", {"gamma": 1.5})


def test_nan_loss_stops_training_with_floating_point_error(tmp_path, monkeypatch):
    from stable_baselines3 import PPO

    monkeypatch.setattr(PPO, "train", lambda self: self.logger.record("train/loss", float("nan")))
    spec = RunSpec("ippo", "train", seed=0, timesteps=64, out=str(tmp_path), params=dict(TINY),
                   eval_every=1000, eval_episodes=1, final_eval_episodes=1, checkpoint_every=1000,
                   overrides=dict(max_steps=10))
    with pytest.raises(FloatingPointError, match="nan"):
        train(spec, progress=False)


def test_model_files_are_checked_against_the_method(tmp_path):
    from uav_marl.bench.harness import HarnessError, make_predictor

    spec = RunSpec("ippo", "train", seed=0, timesteps=16, out=str(tmp_path), params=dict(TINY), eval_every=16,
                   eval_episodes=1, final_eval_episodes=1, checkpoint_every=16, overrides=dict(max_steps=10))
    train(spec, progress=False)
    run = spec.directory
    (tmp_path / "notes.txt").write_text("not a model")
    (tmp_path / "empty.zip").write_bytes(b"")
    cases = [
        ("mappo", run / "model.zip", r"independent \(IPPO-style\) critic, not a mappo model"),
        ("rippo", run / "model.zip", "cannot load .* as a rippo model"),
        ("mappo", run / "policy.json", "holds a ippo policy, not mappo"),
        ("ippo", tmp_path / "notes.txt", "cannot load .* as a ippo model"),
        ("ippo", tmp_path / "empty.zip", "is not a model file"),
        ("ippo", tmp_path, "is not a model file"),
    ]
    for method, path, needle in cases:
        with pytest.raises(HarnessError, match=needle):
            make_predictor(method, model=path)
    # A policy JSON with a field missing or of the wrong kind: named, with what is allowed.
    import copy

    info = json.loads((run / "policy.json").read_text())
    edits = [
        (lambda d: d.pop("params"), "field 'params' is missing"),
        (lambda d: d.pop("obs_size"), "field 'obs_size' is missing"),
        (lambda d: d["params"].update(channels=16.5), "channels must be an integer"),
        (lambda d: d["params"].update(channels="abc"), "channels must be a finite number"),
        (lambda d: d.update(obs_size=6), "'obs_size' must be an odd integer"),
        (lambda d: d.update(obs_channels="3"), "'obs_channels' must be 3"),
        (lambda d: d.update(obs_channels=10), "'obs_channels' must be 3 .* to 9"),
    ]
    for edit, needle in edits:
        broken = copy.deepcopy(info)
        edit(broken)
        (tmp_path / "broken.json").write_text(json.dumps(broken))
        (tmp_path / "broken.pt").write_bytes((run / "policy.pt").read_bytes())
        with pytest.raises(HarnessError, match=needle) as caught:
            make_predictor("ippo", model=tmp_path / "broken.json")
        assert "broken.json" in str(caught.value)
    # Weights replaced or damaged behind their JSON: the hash says so.
    pt = run / "policy.pt"
    pt.write_bytes(pt.read_bytes()[:-10])
    with pytest.raises(HarnessError, match="SHA-256 differs"):
        make_predictor("ippo", model=run / "policy.json")


def test_cartpole_model_is_refused(tmp_path):
    import gymnasium as gym
    from stable_baselines3 import PPO

    from uav_marl.bench.harness import HarnessError, make_predictor

    PPO("MlpPolicy", gym.make("CartPole-v1"), n_steps=16, batch_size=16).save(tmp_path / "cartpole.zip")
    with pytest.raises(HarnessError, match="not a uav-marl model"):
        make_predictor("ippo", model=tmp_path / "cartpole.zip")


def test_the_cheaper_critic_trains_exactly_like_the_pooling_one():
    """No pooling layer on the 20x20 grid is an identity removed: same outputs, same gradients, same
    update (so Fig. 4 is the same with either critic); only the time differs (bench_critic.py)."""
    from stable_baselines3 import PPO

    from uav_marl.policy import networks as policies
    from uav_marl.sim.config import get_scenario

    config = get_scenario("train").replace(max_steps=20)
    params = TrainParams(**TINY)
    weights = []
    for pool_always in (True, False):
        kwargs = policies.policy_kwargs(params, centralised=True)
        kwargs["critic_extractor_kwargs"]["pool_always"] = pool_always
        model = PPO(policies.MaskedActorCriticPolicy, make_training_env(config, "mappo", params), seed=0,
                    policy_kwargs=kwargs, n_steps=params.n_steps, batch_size=params.batch_size, n_epochs=1,
                    device="cpu")
        has_pool = any(isinstance(m, torch.nn.AdaptiveAvgPool2d) for m in model.policy.vf_features_extractor.modules())
        assert has_pool == pool_always
        model.learn(2 * params.n_envs * config.n_uavs * params.n_steps)
        weights.append(torch.cat([p.detach().flatten() for p in model.policy.parameters()]))
    assert torch.equal(weights[0], weights[1])


def test_resume_keeps_the_runs_cadence_and_settings_and_says_when_it_starts_over(tmp_path, capsys):
    import shutil

    from uav_marl.cli import main
    from uav_marl.common.errors import UsageError

    params = tmp_path / "p.json"
    params.write_text(json.dumps({"ippo": TINY}))
    out = str(tmp_path / "runs")
    first = ["train", "--algo", "ippo", "--timesteps", "16", "--eval-every", "16", "--checkpoint-every", "16",
             "--eval-episodes", "1", "--keep-checkpoints", "1", "--params", str(params), "--out", out]
    assert main(first) == 0
    run = tmp_path / "runs" / "train__ippo__0"
    # --resume alone: the run's own parameters, cadence and checkpoints kept; a larger budget extends it.
    assert main(["train", "--algo", "ippo", "--resume", "--timesteps", "32", "--out", out]) == 0
    meta = json.loads((run / "run.json").read_text())
    assert meta["eval_every"] == 16 and meta["params"]["hidden"] == TINY["hidden"] and meta["timesteps_env"] == 32
    assert [p.name for p in (run / "checkpoints").glob("state_*.json")] == ["state_000000032.json"]
    capsys.readouterr()
    assert main(["train", "--algo", "ippo", "--resume", "--eval-every", "8", "--out", out]) == 2
    assert "started with --eval-every 16" in capsys.readouterr().err
    assert main(["train", "--algo", "ippo", "--seed", "3", "--resume", "--out", out]) == 2  # no such run
    assert main(["train", "--algo", "mappo", "--resume", "--out", out]) == 2  # another algorithm's folder
    assert "holds no run" in capsys.readouterr().err
    shutil.rmtree(run / "checkpoints")
    (run / "final_eval.json").unlink()
    (run / "model.zip").unlink()
    spec = RunSpec("ippo", "train", 0, 32, out, dict(TINY), eval_every=16, eval_episodes=1, checkpoint_every=16)
    with pytest.raises(UsageError, match="--eval-every 16"):
        train(RunSpec("ippo", "train", 0, 32, out, dict(TINY), eval_every=8, eval_episodes=1, checkpoint_every=16),
              resume=True, progress=False)
    train(spec, resume=True, progress=False)
    assert "no checkpoint to resume from; starting from 0" in capsys.readouterr().err
    # The API too keeps the run's --keep-checkpoints where the spec gives none; another is recorded.
    assert [p.name for p in (run / "checkpoints").glob("state_*.json")] == ["state_000000032.json"]
    assert main(["train", "--algo", "ippo", "--resume", "--keep-checkpoints", "2", "--out", out]) == 0
    assert json.loads((run / "run.json").read_text())["keep_checkpoints"] == 2
    # a refused resume (a smaller budget) records nothing, the new number included
    assert main(["train", "--algo", "ippo", "--resume", "--keep-checkpoints", "3", "--timesteps", "16",
                 "--out", out]) == 2
    assert json.loads((run / "run.json").read_text())["keep_checkpoints"] == 2


@pytest.mark.parametrize("layout", [{}, {"channels_last": True}], ids=["channels_first", "channels_last"])
def test_window_cnn_serves_sb3s_cnn_policy_on_a_plain_supersuit_vec_env(layout):
    import supersuit as ss
    from stable_baselines3 import PPO

    import uav_marl
    from uav_marl.policy.networks import WindowCNN

    env = uav_marl.parallel_env(width=9, height=7, n_uavs=3, n_targets=3, max_steps=12, **layout)
    venv = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(env), 2, num_cpus=0, base_class="stable_baselines3")
    model = PPO("CnnPolicy", venv, n_steps=8, batch_size=24, n_epochs=1,  # no seed=: a SuperSuit trap
                policy_kwargs={"features_extractor_class": WindowCNN,
                               "features_extractor_kwargs": {"features_dim": 16, "channels": 4}})
    model.learn(48)
    assert model.policy.features_extractor.cnn[0].in_channels == 3
    actions, _ = model.predict(venv.reset(), deterministic=True)
    assert actions.shape == (6,)
    venv.close()


def test_image_layout_is_inferred_where_it_can_be_and_refused_where_it_cannot():
    from gymnasium import spaces

    from uav_marl.policy.networks import image_input

    def layout(shape, **kw):
        return image_input(spaces.Box(0.0, 1.0, shape, dtype=np.float32), ("obs",), **kw)[1:]

    assert layout((3, 7, 7)) == ((3, 7, 7), False)
    assert layout((7, 7, 3)) == ((3, 7, 7), True)
    assert layout((3, 5, 5)) == ((3, 5, 5), False)  # both ends channel counts: the square pair decides
    assert layout((5, 5, 3)) == ((3, 5, 5), True)
    assert layout((4, 20, 20)) == ((4, 20, 20), False) and layout((20, 20, 5)) == ((5, 20, 20), True)
    with pytest.raises(ValueError, match="pass channels_last"):
        layout((6, 10, 4))  # the state of a 6 x 10 grid, channels last? or of a 10 x 4 grid, first?
    assert layout((6, 10, 4), channels_last=True) == ((4, 6, 10), True)


def test_tensorboard_logs_through_sb3(tmp_path):
    spec = RunSpec("ippo", "train", seed=0, timesteps=16, out=str(tmp_path / "runs"), params=dict(TINY), eval_every=16,
                   eval_episodes=1, final_eval_episodes=1, checkpoint_every=16, overrides=dict(max_steps=8),
                   tensorboard=str(tmp_path / "tb"))
    train(spec, progress=False)
    events = list((tmp_path / "tb").rglob("events.out.tfevents.*"))
    assert events and events[0].parent.name.startswith("train__ippo__0")


def test_init_from_starts_a_new_run_at_another_runs_weights_and_normaliser(tmp_path, capsys):


    from uav_marl.cli import main
    from uav_marl.common.errors import UsageError

    cadence = dict(eval_every=16, eval_episodes=1, final_eval_episodes=1, checkpoint_every=16,
                   overrides=dict(max_steps=10))
    train(RunSpec("ippo", "train", 0, 32, str(tmp_path / "a"), dict(TINY), **cadence), progress=False)
    source = tmp_path / "a" / "train__ippo__0"
    # Other PPO settings and copies, which --resume would refuse, and a distillation (the env then
    # labels each step with the teacher's action: other observation spaces); the same network.
    other = dict(TINY, learning_rate=1e-3, n_envs=3, n_epochs=2, teacher="acmommt", distill_coef=0.5)
    train(RunSpec("ippo", "train", 0, 16, str(tmp_path / "b"), other, init_from=str(source), **cadence),
          progress=False)
    run = tmp_path / "b" / "train__ippo__0"
    init = json.loads((run / "init.json").read_text())
    assert init["source_env_steps"] == 32 and init["source_algo"] == "ippo" and init["reward_normaliser"]
    assert json.loads((run / "run.json").read_text())["init_from"] == str(source)
    assert not (run / "imitation.json").exists()  # the source's weights, not a clone
    from uav_marl.learn.runs import read_checkpoint

    start, start_tensors = read_checkpoint(run / "checkpoints" / "state_000000000.json")
    end, end_tensors = read_checkpoint(source / "checkpoints" / "state_000000032.json")
    meta = json.loads((run / "run.json").read_text())
    assert meta["params"]["learning_rate"] == 1e-3 and meta["params"]["n_epochs"] == 2 and meta["params"]["n_envs"] == 3
    assert start["envs"] == "fresh" and end["envs"] is None  # the source ended mid-episode (max_steps 10)
    for key, value in end_tensors["policy"].items():
        assert torch.equal(start_tensors["policy"][key], value), key
    norm, norm_source = start["normaliser"], end["normaliser"]
    assert norm["count"] == norm_source["count"] > 1 and norm["var"] == norm_source["var"]
    # What does not fit is refused before anything is written.
    for params, algo, pattern in ((dict(TINY, hidden=16), "ippo", "does not fit"),
                                  (dict(TINY), "mappo", "not of mappo's family")):
        with pytest.raises(UsageError, match=pattern):
            train(RunSpec(algo, "train", 0, 16, str(tmp_path / "c"), params, init_from=str(source), **cadence),
                  progress=False)
    with pytest.raises(UsageError, match="not a run folder"):
        train(RunSpec("ippo", "train", 1, 16, str(tmp_path / "c"), dict(TINY), init_from=str(tmp_path), **cadence),
              progress=False)
    # The command line: a resume keeps the run's source and refuses another.
    params = tmp_path / "p.json"
    params.write_text(json.dumps({"ippo": other}))
    args = ["train", "--algo", "ippo", "--timesteps", "16", "--eval-every", "16", "--checkpoint-every", "16",
            "--eval-episodes", "1", "--params", str(params), "--out", str(tmp_path / "d"), "--init-from", str(source)]
    assert main(args) == 0
    capsys.readouterr()
    assert main(["train", "--algo", "ippo", "--resume", "--out", str(tmp_path / "d"),
                 "--init-from", str(tmp_path / "b" / "train__ippo__0")]) == 2
    assert "was started from" in capsys.readouterr().err
    assert main(["train", "--algo", "ippo", "--resume", "--timesteps", "32", "--out", str(tmp_path / "d")]) == 0


def test_a_missing_curve_value_is_written_alike_before_and_after_a_resume_rewrites_the_curve(tmp_path):
    """The appender and the resume's rewrite (pandas) write a missing entropy the same way."""
    from uav_marl.learn.runs import CURVE_FIELDS, append_curve
    from uav_marl.learn.train import _truncate_curve

    path = tmp_path / "learning_curve.csv"
    row = {"env_steps": 10, "source": "eval", "observation_rate": 0.5, "entropy": float("nan")}
    append_curve(path, row)
    append_curve(path, {**row, "env_steps": 20, "entropy": None})
    _truncate_curve(path, 10)  # what a resume from step 10 does
    append_curve(path, {**row, "env_steps": 20})
    lines = path.read_text().splitlines()
    column = CURVE_FIELDS.index("entropy")
    assert [line.split(",")[column] for line in lines[1:]] == ["", ""]
    assert [line.split(",")[0] for line in lines[1:]] == ["10", "20"]


class Interrupt(Exception):
    """What a kill looks like to the run: it stops, whatever it was doing."""


def _interrupting(monkeypatch, where: str, at: int):
    """Callbacks (or a patch) that interrupt a run once at ``at`` env steps (``where``: in a rollout,
    in PPO's update) or in the cloning."""
    from stable_baselines3.common.callbacks import BaseCallback

    if where == "rollout":
        class Crash(BaseCallback):
            def _on_step(self):
                if self.num_timesteps // 3 >= at:
                    raise Interrupt(where)
                return True

        return [Crash()]
    if where == "update":
        calls = []
        for cls in (registry.get("ippo").algorithm_class(), registry.get("rmappo").algorithm_class()):
            original = cls.train

            def train_then_crash(self, original=original):
                calls.append(1)
                if self.num_timesteps // 3 >= at:
                    raise Interrupt(where)
                return original(self)

            monkeypatch.setattr(cls, "train", train_then_crash)
        return []
    import uav_marl.learn.imitation as imitation

    original_clone = imitation.clone

    def clone_then_crash(*args, **kwargs):
        original_clone(*args, **kwargs)
        raise Interrupt(where)

    monkeypatch.setattr(imitation, "clone", clone_then_crash)
    return []


@pytest.mark.parametrize("algo, extra, where, at", [
    ("ippo", {}, "rollout", 72),
    ("rmappo", {}, "update", 80),
    ("mappo-kick-aco", {"bc_episodes": 4, "critic_warmup": 48, "distill_until": 400, "distill_epochs": 1},
     "rollout", 72),
    ("mappo-kick-aco", {"bc_episodes": 4, "critic_warmup": 48, "distill_until": 400, "distill_epochs": 1},
     "cloning", 0),
])
def test_a_run_interrupted_and_resumed_ends_bit_for_bit_as_the_uninterrupted_one(tmp_path, monkeypatch, capsys,
                                                                                 algo, extra, where, at):
    import pandas as pd
    from stable_baselines3.common.save_util import load_from_zip_file

    params = dict(TINY, batch_size=16, n_epochs=2, **extra)

    def spec(folder):  # 3 UAVs x 2 copies, episodes of 16 steps: a boundary every other rollout
        return RunSpec(algo, "train", seed=0, timesteps=96, out=str(tmp_path / folder), params=params,
                       eval_every=48, eval_episodes=1, final_eval_episodes=1, checkpoint_every=32,
                       overrides=dict(max_steps=16, n_uavs=3))

    whole = train(spec("a"), progress=False)
    with monkeypatch.context() as patch:
        with pytest.raises(Interrupt):
            train(spec("b"), progress=False, callbacks=_interrupting(patch, where, at))
    resumed = train(spec("b"), resume=True, progress=False)
    a, b = (tmp_path / f / f"train__{algo}__0" for f in ("a", "b"))
    wa, wb = (load_from_zip_file(r / "model.zip")[1]["policy"] for r in (a, b))
    assert wa.keys() == wb.keys() and all(torch.equal(wa[k], wb[k]) for k in wa)
    ca, cb = (pd.read_csv(r / "learning_curve.csv").drop(columns="wall_seconds") for r in (a, b))
    pd.testing.assert_frame_equal(ca, cb)
    assert resumed == whole
    assert "not exact" not in capsys.readouterr().err


def test_an_sb3_checkpoint_of_an_earlier_release_still_resumes_and_says_so_once(tmp_path, capsys):
    """The committed runs of earlier releases hold ``model_*.zip`` and ``vecnormalize_*.pkl``."""
    from uav_marl.learn.train import _load_checkpoint, check_train_params, make_training_env

    base = dict(algo="ippo", scenario="train", seed=0, out=str(tmp_path), params=dict(TINY), eval_every=16,
                eval_episodes=1, final_eval_episodes=1, checkpoint_every=16, overrides=dict(max_steps=8))
    train(RunSpec(timesteps=32, **base), progress=False)
    run = tmp_path / "train__ippo__0"
    config, params = RunSpec(timesteps=32, **base).config(), check_train_params("ippo", TINY)
    model, steps, venv = _load_checkpoint(run, "ippo", make_training_env(config, "ippo", params), params, "cpu", 0)
    for p in (run / "checkpoints").iterdir():  # the run as an earlier release left it
        p.unlink()
    model.save(run / "checkpoints" / "model_000000032.zip")
    venv.save(run / "checkpoints" / "vecnormalize_000000032.pkl")
    (run / "model.zip").unlink()
    (run / "final_eval.json").unlink()
    capsys.readouterr()
    train(RunSpec(timesteps=48, **base), resume=True, progress=False)
    err = capsys.readouterr().err
    assert err.count("a checkpoint of an earlier release") == 1 and "not exactly" in err
    assert (run / "final_eval.json").exists() and (run / "checkpoints" / "state_000000048.json").exists()


def test_a_committed_run_folder_without_its_sb3_zip_resumes_as_finished(capsys):
    """results/ceiling/runs keeps no pickle: the policy and the last checkpoint say it is finished."""
    from pathlib import Path

    from uav_marl.cli import main

    out = Path(__file__).resolve().parents[1] / "results" / "ceiling" / "runs"
    run = out / "train__mappo-dagger-planner__0"
    before = sorted(p.name for p in run.rglob("*"))
    assert "model.zip" not in before and "state_000100000.pt" in before
    assert main(["train", "--algo", "mappo-dagger-planner", "--seed", "0", "--out", str(out), "--resume"]) == 0
    assert "already finished" in capsys.readouterr().out
    assert sorted(p.name for p in run.rglob("*")) == before  # nothing written


def test_episode_start_states_come_from_the_copies_not_the_step_count():
    venv = make_vec_env(SMALL, 2)
    venv.seed(0)
    venv.reset()
    assert len(venv.episode_start_states()) == 2
    still = np.zeros(venv.num_envs, dtype=int)
    venv.step(still)
    assert venv.episode_start_states() is None  # mid-episode
    for _ in range(SMALL.max_steps - 1):
        obs, *_ = venv.step(still)
    states = venv.episode_start_states()  # the copies reset themselves at the time limit
    assert states is not None
    again = make_vec_env(SMALL, 2)
    again.restart_at_next_reset(states)
    restarted = again.reset()
    rng = np.random.default_rng(0)
    for _ in range(5):  # the restarted copies play on exactly as the originals
        for key in obs:
            np.testing.assert_array_equal(restarted[key], obs[key])
        masks = venv.action_masks()
        actions = np.array([rng.choice(np.flatnonzero(m)) for m in masks])
        obs, *_ = venv.step(actions)
        restarted, *_ = again.step(actions)
    venv.close()
    again.close()


def test_a_run_records_its_stages_and_an_extension_strikes_out_those_after_reinforce(tmp_path):
    from stable_baselines3.common.callbacks import BaseCallback

    from uav_marl.learn.runs import STAGES, TrainingStopped

    class StopAtOnce(BaseCallback):
        def _on_step(self) -> bool:
            return False

    def spec(timesteps):
        return RunSpec("ippo", "train", seed=0, timesteps=timesteps, out=str(tmp_path), params=TINY, eval_every=16,
                       eval_episodes=1, final_eval_episodes=1, checkpoint_every=16, overrides=dict(max_steps=8))

    train(spec(16), progress=False)
    record = spec(16).directory / "run.json"
    assert json.loads(record.read_text())["stages"] == list(STAGES)
    with pytest.raises(TrainingStopped):  # extended to 32 steps, stopped inside reinforce
        train(spec(32), resume=True, progress=False, callbacks=[StopAtOnce()])
    meta = json.loads(record.read_text())
    assert meta["stages"] == ["start", "initial_evaluation"] and meta["extended"] == [{"from": 16, "to": 32}]
    assert not (spec(32).directory / "final_eval.json").exists()  # set aside as final_eval_16.json
    train(spec(32), resume=True, progress=False)
    assert json.loads(record.read_text())["stages"] == list(STAGES)
