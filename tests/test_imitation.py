"""Imitation warm-start: demonstrations, behaviour cloning of the SB3 policy, critic warm-up,
distillation towards the teacher, imitation-only and extended runs."""

import json

import numpy as np
import pytest
import torch

from uav_marl import ScenarioConfig
from uav_marl.envs.search_track import UavSearchTrackEnv
from uav_marl.learn.imitation import (
    CriticWarmupCallback,
    actor_parameters,
    clone,
    collect_demonstrations,
    demo_seeds,
    distill_weight,
    mixed_demonstrations,
    point_configs,
)
from uav_marl.learn.train import RunSpec, TrainParams, build_model, make_training_env, train
from uav_marl.methods import registry
from uav_marl.sim.rollout import run_episodes

TINY = dict(n_envs=2, n_steps=8, batch_size=24, n_epochs=1, features_dim=16, channels=4, hidden=16, lstm_hidden=8)
SMALL = ScenarioConfig(width=9, height=7, n_uavs=3, n_targets=3, max_steps=12)


@pytest.fixture(autouse=True)
def one_thread():
    torch.set_num_threads(1)


def test_demonstrations_replay_the_teacher_and_match_its_rows():
    demos = collect_demonstrations("acmommt", SMALL, [3, 4, 5], batch=2)
    assert demos.observations.shape == (3, SMALL.max_steps, 3, 3, 7, 7)
    assert demos.masks.shape == (3, SMALL.max_steps, 3, 9) and demos.actions.shape == (3, SMALL.max_steps, 3)
    # The same teacher through the rollout gives the same episodes; the recorded actions replayed
    # through the PettingZoo env give the recorded observations, masks and the teacher's rates.
    rows = run_episodes(registry.get("acmommt").make_predictor(), SMALL, [3, 4, 5], "acmommt")
    assert [r["team_return"] for r in rows] == [r["team_return"] for r in demos.episodes]
    for e, seed in enumerate([3, 4, 5]):
        env = UavSearchTrackEnv(SMALL)
        env.reset(seed=seed)
        for t in range(SMALL.max_steps):
            np.testing.assert_array_equal(env.world.observations(), demos.observations[e, t])
            np.testing.assert_array_equal(env.world.masks, demos.masks[e, t])
            assert demos.masks[e, t][np.arange(3), demos.actions[e, t]].all()  # the teacher acts legally
            env.step_team(demos.actions[e, t])
        assert env.metrics()["observation_rate"] == rows[e]["observation_rate"]


def test_mixed_demonstrations_hold_each_settings_uav_episodes_once_in_a_seeded_order(tmp_path):
    other = SMALL.replace(width=8, n_uavs=2)
    settings, seeds = [("small", SMALL), ("other", other)], [3, 4, 5, 6]
    mixed, record = mixed_demonstrations("acmommt", settings, [2, 1], seeds, shuffle_seed=7)
    assert mixed.actions.shape == (2 * 3 + 1 * 2, SMALL.max_steps, 1) and len(mixed) == 8
    assert record["small"]["seeds"] == [3, 4] and record["other"]["seeds"] == [5, 5]
    parts = [collect_demonstrations("acmommt", SMALL, [3, 4]), collect_demonstrations("acmommt", other, [5])]
    assert record["other"]["observation_rate"] == parts[1].summary()["observation_rate"]
    # UAV episode (e, i) of the concatenation sits where the seeded permutation puts it.
    concat = np.concatenate([np.swapaxes(p.observations, 1, 2).reshape(-1, SMALL.max_steps, 1, 3, 7, 7)
                             for p in parts])
    place = np.argsort(np.random.default_rng(7).permutation(8))
    np.testing.assert_array_equal(mixed.observations[place], concat)
    np.testing.assert_array_equal(mixed.actions[place[6], :, 0], parts[1].actions[0, :, 0])
    assert place.tolist() != list(range(8))  # the settings are mixed, so the held-out tenth holds both
    on_disk, _ = mixed_demonstrations("acmommt", settings, [2, 1], seeds, shuffle_seed=7, folder=tmp_path / "d")
    np.testing.assert_array_equal(on_disk.observations, mixed.observations)
    assert sorted(p.name for p in (tmp_path / "d").iterdir()) == ["actions.npy", "masks.npy", "observations.npy"]
    with pytest.raises(ValueError, match="episode length"):
        mixed_demonstrations("acmommt", [("small", SMALL), ("long", SMALL.replace(max_steps=13))], [1, 1],
                             seeds, shuffle_seed=0)


def test_point_configs_are_fig7s_points_observed_as_the_run():
    run = ScenarioConfig(belief_filter="local", obs_filter=True, obs_clock=True)
    points = point_configs(run)
    assert [name for name, _ in points][:5] == ["20x20/4", "20x20/6", "20x20/8", "20x20/10", "30x30/4"]
    assert len(points) == 12 and points[-1][1].width == 40 and points[-1][1].n_uavs == 10
    assert all(c.obs_filter and c.obs_clock and c.belief_filter == "local" for _, c in points)
    assert all(c.max_steps == 200 for _, c in points)  # the paper's episode length, as the run's
    assert all(c.max_steps == 10 and c.n_targets == s.n_targets for (_, c), (_, s) in
               zip(point_configs(run.replace(max_steps=10)), points))  # a quick run's, the rest the point's


def test_demo_seeds_are_disjoint_from_evaluation_seeds():
    seeds = demo_seeds(4, 160)
    assert min(seeds) >= 1_000_000 and len(set(seeds) & set(demo_seeds(5, 160))) == 0
    with pytest.raises(ValueError, match="bc_episodes"):
        demo_seeds(0, 10**6)
    with pytest.raises(ValueError, match="heuristic"):
        collect_demonstrations("ippo", SMALL, [0])


@pytest.mark.parametrize("algo", ["mappo", "rippo"])
def test_cloning_fits_the_policy_to_the_teacher(algo):
    """Cloning moves the SB3 policy (recurrent too, on whole UAV episodes) towards the teacher: the
    held-out agreement rises well above the untrained network's."""
    demos = collect_demonstrations("acmommt", SMALL, list(range(30)))
    params = TrainParams(**TINY)
    model = build_model(algo, make_training_env(SMALL, algo, params), params, seed=0)
    before = clone(model.policy, demos, epochs=1, batch_size=64, learning_rate=1e-12, seed=0, validation=0.25)
    after = clone(model.policy, demos, epochs=40, batch_size=64, learning_rate=3e-3, seed=0, validation=0.25)
    assert before["validation_episodes"] == 8 and after["transitions"] == 30 * SMALL.max_steps * 3
    assert after["val_accuracy"] > before["val_accuracy"] + 0.1
    assert after["history"][-1]["train_loss"] < after["history"][0]["train_loss"]
    critic = [p for n, p in model.policy.named_parameters() if n.startswith("value_net")]
    assert critic and all(p.grad is None or not p.grad.abs().sum() for p in critic)  # the actor's loss only


def test_distillation_weight_decays_linearly_to_zero():
    assert distill_weight(2.0, 100, 0) == 2.0
    assert distill_weight(2.0, 100, 50) == pytest.approx(1.0)
    assert distill_weight(2.0, 100, 100) == 0.0 and distill_weight(2.0, 100, 500) == 0.0
    assert distill_weight(2.0, 100, 50, floor=0.5) == pytest.approx(1.25)
    assert distill_weight(2.0, 100, 100, floor=0.5) == 0.5 == distill_weight(2.0, 100, 10**6, floor=0.5)


def test_a_distillation_floor_above_the_weight_is_refused():
    from uav_marl.learn.runs import TrainParams

    with pytest.raises(ValueError, match="distill_floor must be in"):
        TrainParams(teacher="aco", distill_coef=0.5, distill_floor=0.6)


def test_the_env_labels_each_step_with_the_teachers_action():
    from uav_marl.envs.vec_env import TrainingEnv

    env = TrainingEnv(SMALL, teacher="acmommt")
    teacher = registry.get("acmommt").make_predictor()
    obs, _ = env.reset(seed=1)
    teacher.reset(SMALL, seed=0)
    for _ in range(5):
        expected, _ = teacher.predict(env.env.knowledge(), deterministic=True)
        got = np.array([obs[a]["teacher_action"][0] for a in env.possible_agents])
        np.testing.assert_array_equal(got, expected)
        obs, *_ = env.step({a: 0 for a in env.possible_agents})  # the learner stays; the teacher still labels


def test_critic_warmup_freezes_the_actor_only():
    params = TrainParams(**TINY, teacher="acmommt", critic_warmup=10_000)
    venv = make_training_env(SMALL, "mappo", params)
    model = build_model("mappo", venv, params, seed=0)
    actor = [p.detach().clone() for p in actor_parameters(model.policy)]
    critic = {n: p.detach().clone() for n, p in model.policy.named_parameters() if n.startswith("vf_features")}
    model.learn(2 * params.n_envs * params.n_steps * SMALL.n_uavs, callback=CriticWarmupCallback(10_000, SMALL.n_uavs))
    assert all(torch.equal(a, p) for a, p in zip(actor, actor_parameters(model.policy)))
    now = dict(model.policy.named_parameters())
    assert any(not torch.equal(v, now[n]) for n, v in critic.items())
    assert all(p.requires_grad for p in model.policy.parameters())  # thawed when training ends


@pytest.mark.parametrize("floor", [0.0, 0.5])
def test_past_its_schedule_the_distillation_acts_only_above_a_floor(floor):
    from uav_marl.learn.imitation import DistillationCallback

    params = TrainParams(**TINY, teacher="acmommt", distill_coef=1.0, distill_until=1, distill_floor=floor)
    venv = make_training_env(SMALL, "mappo", params)  # labels every step with the teacher's action
    model = build_model("mappo", venv, params, seed=0)
    model.learn(params.n_envs * params.n_steps * SMALL.n_uavs)  # one rollout in the buffer
    callback = DistillationCallback(1.0, 1, 1, SMALL.n_uavs, params.batch_size, floor=floor)
    callback.init_callback(model)
    callback.num_timesteps = 10**6  # far past distill_until
    before = [p.detach().clone() for p in actor_parameters(model.policy)]
    callback.on_rollout_end()
    moved = any(not torch.equal(a, p) for a, p in zip(before, actor_parameters(model.policy)))
    assert moved == (floor > 0)


@pytest.mark.parametrize("algo", ["mappo", "rmappo"])
def test_in_the_dagger_phase_only_the_distillation_moves_the_actor(algo):
    """Actor frozen for PPO (as in the critic warm-up): the distillation still moves it and leaves
    it frozen; from rollouts ending at or before its ``start`` nothing is distilled."""
    from uav_marl.learn.imitation import DistillationCallback, set_actor_trainable

    params = TrainParams(**TINY, teacher="acmommt", distill_coef=1.0, distill_floor=1.0, dagger_until=10**6)
    venv = make_training_env(SMALL, algo, params)
    model = build_model(algo, venv, params, seed=0)
    model.learn(params.n_envs * params.n_steps * SMALL.n_uavs)  # one rollout in the buffer
    set_actor_trainable(model.policy, False)
    for start, expect_moved in ((10**6, False), (0, True)):
        callback = DistillationCallback(1.0, 10**7, 1, SMALL.n_uavs, params.batch_size, start=start, ppo_from=10**7)
        callback.init_callback(model)
        callback.num_timesteps = 1000 * SMALL.n_uavs
        before = [p.detach().clone() for p in actor_parameters(model.policy)]
        callback.on_rollout_end()
        moved = any(not torch.equal(a, p) for a, p in zip(before, actor_parameters(model.policy)))
        assert moved == expect_moved
        assert not any(p.requires_grad or p.grad is not None for p in actor_parameters(model.policy))


@pytest.mark.parametrize("warmup, dagger_until", [(0, 0), (0, 32), (16, 48)])
def test_a_dagger_phase_keeps_ppo_off_the_actor(tmp_path, warmup, dagger_until):
    """Rollouts of 16 environment steps: nothing is distilled from those ending in the critic
    warm-up, the distillation moves the actor after it; each PPO update (between one rollout's end,
    after the distillation, and the next rollout) leaves the actor alone up to ``dagger_until`` and
    moves it after."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Watch(BaseCallback):
        def __init__(self):
            super().__init__()
            self.start, self.snapshot = None, None  # the actor at the rollout's start / end
            self.ppo_moved, self.distilled, self.distill_moved = [], [], []

        def _on_step(self):
            return True

        def _on_rollout_start(self):
            now = [p.detach().clone() for p in actor_parameters(self.model.policy)]
            if self.snapshot is not None:
                self.ppo_moved.append(any(not torch.equal(a, p) for a, p in zip(self.snapshot, now)))
            self.start = now

        def _on_rollout_end(self):  # after the safeguards' own rollout-end (they come first)
            self.snapshot = [p.detach().clone() for p in actor_parameters(self.model.policy)]
            self.distilled.append(self.logger.name_to_value["imitation/distill_weight"] > 0)
            self.distill_moved.append(any(not torch.equal(a, p) for a, p in zip(self.start, self.snapshot)))

    params = dict(TINY, teacher="acmommt", bc_episodes=2, bc_epochs=1, distill_coef=1.0, distill_until=10_000,
                  critic_warmup=warmup, dagger_until=dagger_until)
    spec = RunSpec("mappo", "train", seed=0, timesteps=64, out=str(tmp_path), params=params, eval_every=10**6,
                   eval_episodes=1, final_eval_episodes=1, checkpoint_every=10**6, overrides=dict(max_steps=8))
    watch = Watch()
    train(spec, progress=False, callbacks=[watch])
    ends = [16, 32, 48, 64]  # environment steps at each rollout's end
    assert watch.distilled == [t > warmup for t in ends] == watch.distill_moved
    assert watch.ppo_moved == [t > max(warmup, dagger_until) for t in ends[:3]]  # the last update: after the run
    assert json.loads((spec.directory / "policy.json").read_text())["params"]["dagger_until"] == dagger_until


def test_kickstart_run_curve_starts_at_the_clone_and_distills(tmp_path):
    params = dict(TINY, teacher="acmommt", bc_episodes=6, bc_epochs=2, critic_warmup=16, distill_coef=1.0,
                  distill_until=10_000)
    spec = RunSpec("mappo", "train", seed=0, timesteps=48, out=str(tmp_path), params=params, eval_every=16,
                   eval_episodes=1, final_eval_episodes=1, checkpoint_every=16, keep_checkpoints=2,
                   overrides=dict(max_steps=8))
    train(spec, progress=False)
    run = spec.directory
    info = json.loads((run / "imitation.json").read_text())
    assert info["teacher"] == "acmommt" and info["clone"]["episodes"] == 6
    import pandas as pd

    curve = pd.read_csv(run / "learning_curve.csv")
    teacher = curve[curve.source == "teacher"]
    assert len(teacher) == 1 and teacher.env_steps.iloc[0] == 0 and teacher.action_mode.iloc[0] == "native"
    assert set(curve[curve.source == "eval"].env_steps) >= {0, 16, 32, 48}
    assert len(list((run / "checkpoints").glob("state_*.json"))) == 2  # keep_checkpoints
    meta = json.loads((run / "policy.json").read_text())
    assert meta["params"]["teacher"] == "acmommt" and meta["params"]["distill_coef"] == 1.0


def test_imitation_only_run_and_extension(tmp_path, capsys):
    from uav_marl.common.errors import UsageError

    base = dict(algo="ippo", scenario="train", seed=0, out=str(tmp_path), eval_every=16, eval_episodes=1,
                final_eval_episodes=1, checkpoint_every=16, overrides=dict(max_steps=8))
    with pytest.raises(UsageError, match="imitation only.*teacher"):
        train(RunSpec(timesteps=0, params=dict(TINY), **base), progress=False)
    params = dict(TINY, teacher="greedy", bc_episodes=3, bc_epochs=1)
    final = train(RunSpec(timesteps=0, params=params, **base), progress=False)
    run = tmp_path / "train__ippo__0"
    assert set(final) == {"argmax", "sample", "spread"} and (run / "policy.json").exists()
    assert json.loads((run / "run.json").read_text())["timesteps_env_run"] == 0
    assert [p.name for p in (run / "checkpoints").glob("state_*.json")] == ["state_000000000.json"]
    with pytest.raises(UsageError, match="started for 0"):  # an imitation-only run stays one
        train(RunSpec(timesteps=32, params=params, **base), resume=True, progress=False)

    rl = dict(base, out=str(tmp_path / "rl"))
    train(RunSpec(timesteps=32, params=dict(TINY), **rl), progress=False)
    run = tmp_path / "rl" / "train__ippo__0"
    with pytest.raises(UsageError, match="--timesteps 32"):
        train(RunSpec(timesteps=16, params=dict(TINY), **rl), resume=True, progress=False)
    train(RunSpec(timesteps=64, params=dict(TINY), **rl), resume=True, progress=False)
    assert "extending the run from 32 to 64" in capsys.readouterr().err
    meta = json.loads((run / "run.json").read_text())
    assert meta["timesteps_env"] == 64 and meta["extended"] == [{"from": 32, "to": 64}]
    assert (run / "final_eval_32.json").exists() and (run / "final_eval.json").exists()
    import pandas as pd

    evals = pd.read_csv(run / "learning_curve.csv").query("source == 'eval' and action_mode == 'argmax'")
    assert list(evals.env_steps) == [0, 16, 32, 48, 64]  # continued from the final checkpoint at 32


def test_an_imitation_run_clones_the_points_demonstrations_too(tmp_path, monkeypatch):
    import uav_marl.learn.imitation as imitation

    monkeypatch.setattr(imitation, "point_configs", lambda config: [("a", config.replace(n_uavs=2)),
                                                                     ("b", config.replace(width=10, n_uavs=4))])
    spec = RunSpec(algo="ippo", scenario="train", seed=1, out=str(tmp_path), timesteps=0, eval_episodes=1,
                   final_eval_episodes=1, params=dict(TINY, teacher="greedy", bc_episodes=2, bc_point_episodes=1,
                                                      bc_epochs=1),
                   overrides=dict(width=9, height=7, n_uavs=3, n_targets=3, max_steps=8))
    train(spec, progress=False)
    record = json.loads((tmp_path / "train__ippo__1" / "imitation.json").read_text())
    assert list(record["settings"]) == ["train", "a", "b"] and record["clone"]["episodes"] == 2 * 3 + 2 + 4
    seeds = demo_seeds(1, 4)  # the training scenario's two, then one per point
    assert record["demo_seeds"] == [seeds[0], seeds[3]] and record["settings"]["b"]["seeds"] == [seeds[3]] * 2
    assert not (tmp_path / "train__ippo__1" / ".demonstrations").exists()


def test_bad_imitation_parameters_are_named():
    with pytest.raises(ValueError, match="teacher must be a heuristic"):
        TrainParams(teacher="mappo")
    with pytest.raises(ValueError, match="distill_coef > 0 needs a teacher"):
        TrainParams(distill_coef=0.5)
    with pytest.raises(ValueError, match="bc_episodes"):
        TrainParams(teacher="aco", bc_episodes=0)
    with pytest.raises(ValueError, match="bc_point_episodes > 0 needs a teacher"):
        TrainParams(bc_point_episodes=2)
    with pytest.raises(ValueError, match="bc_point_episodes must be >= 0"):
        TrainParams(teacher="aco", bc_point_episodes=-1)
    with pytest.raises(ValueError, match="dagger_until needs the distillation"):
        TrainParams(teacher="aco", dagger_until=1000)  # distill_coef 0: nothing would move the actor
    with pytest.raises(ValueError, match="dagger_until must be >= 0"):
        TrainParams(teacher="aco", distill_coef=1.0, dagger_until=-1)
    with pytest.raises(ValueError, match="dagger_until must be 0 or above critic_warmup"):
        TrainParams(teacher="aco", distill_coef=1.0, critic_warmup=1000, dagger_until=1000)
    with pytest.raises(ValueError, match="nothing would move the actor"):
        TrainParams(teacher="aco", distill_coef=1.0, distill_until=1000, dagger_until=2000)
    with pytest.raises(ValueError, match="timesteps"):
        registry.MethodSpec(name="x", kind="learned", params="a:b", sampler="a:b", algorithm="a:b", policy="a:b",
                            timesteps=-1)
