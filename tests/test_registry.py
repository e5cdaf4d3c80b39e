"""The method registry: the one list of methods, and a method registered from outside the package."""

import json
import subprocess
import sys
import textwrap

import pandas as pd
import pytest

from uav_marl.cli import main
from uav_marl.methods import registry

TOY = textwrap.dedent('''
    """A toy controller living outside the package: always heads east, or stays."""
    from dataclasses import dataclass

    import numpy as np

    from baselines.base import Controller
    from uav_marl.methods.registry import register


    @dataclass(frozen=True)
    class EastParams:
        stay_probability: float = 0.1

        def __post_init__(self):
            if not 0 <= self.stay_probability <= 1:
                raise ValueError("toy-east: stay_probability must be in [0, 1]")


    class EastController(Controller):
        name = "toy-east"
        Params = EastParams

        def act(self, knowledge, deterministic):
            stay = self.rng.random(knowledge.n_uavs) < self.params.stay_probability
            return np.where(stay, 0, 3)


    def sample(trial):
        return {"stay_probability": trial.suggest_float("stay_probability", 0.0, 1.0)}


    register("toy-east", kind="heuristic", predictor=EastController, params=EastParams, sampler=sample,
             description="a toy: east, sometimes stay")
''')


@pytest.fixture
def toy(tmp_path, monkeypatch):
    (tmp_path / "toy_plugin.py").write_text(TOY)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv("PYTHONPATH", str(tmp_path))
    sys.modules.pop("toy_plugin", None)
    registry.load_plugins("toy_plugin")
    yield "toy-east"
    registry.unregister("toy-east")
    sys.modules.pop("toy_plugin", None)


def test_entries_say_what_each_method_is():
    for name in registry.names():
        spec = registry.get(name)
        assert spec.name == name and spec.kind in registry.KINDS
        spec.make_params({})  # the parameter class builds with its defaults
        if spec.learned:
            assert spec.algorithm_class().__name__ in ("PPO", "RecurrentPPO")
            assert spec.recurrent == (spec.algorithm_class().__name__ == "RecurrentPPO")
        else:
            assert spec.make_predictor().predict
    assert registry.names("heuristic")[:3] == ("random", "acmommt", "aco")
    assert registry.names("learned", variants=False) == ("ippo", "rippo", "mappo", "rmappo")
    for name in registry.names():  # a variant's base is registered before it, and of its kind
        base = registry.get(name).variant_of
        if base is not None:
            assert registry.names().index(base) < registry.names().index(name)
            assert registry.get(base).kind == registry.get(name).kind
    assert {n for n in registry.names(variants=False) if registry.get(n).centralised} == {"mappo", "rmappo"}


@pytest.fixture
def variant():
    registry.register("mappo-x", variant_of="mappo", defaults={"ent_coef": 0.02},
                      overrides={"tracking_reward": "shared", "obs_summary": True, "n_targets": 3})
    registry.register("mappo-xx", variant_of="mappo-x", defaults={"hidden": 32}, overrides={"w_overlap": 1.0})
    yield registry.get("mappo-xx")
    registry.unregister("mappo-xx")
    registry.unregister("mappo-x")


def test_a_variant_is_one_registration_over_its_base(variant):
    from uav_marl.bench.harness import EpisodeTask
    from uav_marl.learn.train import RunSpec

    base = registry.get("mappo")
    assert (variant.algorithm, variant.policy, variant.centralised, variant.recurrent, variant.sampler) == \
        (base.algorithm, base.policy, base.centralised, base.recurrent, base.sampler)
    assert dict(variant.defaults) == {"ent_coef": 0.02, "hidden": 32}
    params = variant.make_params({"hidden": 128})
    assert (params.ent_coef, params.hidden) == (0.02, 128)
    assert "mappo-xx" in registry.names("learned") and "mappo-xx" not in registry.names("learned", variants=False)
    # Trained under every override; evaluated with what it observes, but the scenario's reward.
    train = RunSpec("mappo-xx", "train", overrides={"max_steps": 10}).config()
    assert (train.tracking_reward, train.obs_summary, train.w_overlap, train.max_steps) == ("shared", True, 1.0, 10)
    run = EpisodeTask("mappo-xx", "30x30", 4, 1).config()
    assert (run.tracking_reward, run.obs_summary, run.w_overlap) == ("per_uav", True, 0.5)
    assert (run.width, run.n_uavs, run.n_targets) == (30, 4, 15) and train.n_targets == 3


@pytest.mark.parametrize("name", [n for n in registry.names() if registry.get(n).sampler is not None])
def test_every_sampler_draws_parameters_its_method_accepts(name):
    """Ten random trials of the method's search space, laid over its defaults, build its parameter
    class (and re-derive from the trial's values, as ``tune`` replays a finished trial)."""
    import optuna

    from tuning.samplers import params_of

    spec = registry.get(name)
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    for _ in range(10):
        trial = study.ask()
        values = spec.sample(trial)
        spec.make_params(values)
        study.tell(trial, 0.0)
        assert params_of(study.trials[-1], name) == values


def test_bad_registrations_are_refused():
    with pytest.raises(TypeError, match="method 'x3': overrides: .*tracking_rewards"):
        registry.register("x3", variant_of="mappo", overrides={"tracking_rewards": "shared"})
    with pytest.raises(ValueError, match="method 'x4': overrides: .*tracking_reward must be one of"):
        registry.register("x4", variant_of="mappo", overrides={"tracking_reward": "all"})
    with pytest.raises(ValueError, match="unknown method 'nope'"):
        registry.register("x5", variant_of="nope")
    assert not {"x3", "x4", "x5"} & set(registry.names())
    with pytest.raises(ValueError, match="already registered"):
        registry.register("aco", kind="heuristic", predictor=object, params=object, sampler=print)
    with pytest.raises(ValueError, match="kind must be one of"):
        registry.register("x1", kind="neural", predictor=object, params=object, sampler=print)
    with pytest.raises(ValueError, match="needs an algorithm"):
        registry.register("x2", kind="learned", params=object, sampler=print)
    with pytest.raises(ValueError, match="unknown method 'nope'"):
        registry.get("nope")
    assert "x1" not in registry.names() and "x2" not in registry.names()


def test_outside_method_runs_through_evaluate_benchmark_and_tune(toy, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert toy in registry.names("heuristic")
    assert main(["evaluate", "--method", toy, "--scenario", "train", "--uavs", "3", "--episodes", "2",
                 "--jobs", "1", "--out", "eval.csv"]) == 0
    rows = pd.read_csv("eval.csv")
    assert list(rows.method) == [toy, toy] and (rows.action_mode == "native").all()
    assert main(["benchmark", "--methods", toy, "random", "--scales", "20x20", "--uavs", "2", "--episodes", "2",
                 "--jobs", "2", "--out-dir", "bench"]) == 0  # forked workers see the registration
    summary = pd.read_csv("bench/summary.csv")
    assert set(summary.method) == {toy, "random"}
    assert main(["tune", "--method", toy, "--trials", "2", "--jobs", "1", "--storage",
                 f"sqlite:///{tmp_path}/s.db", "--scenario", "train", "--uavs", "2", "--episodes", "1",
                 "--out", "tuned"]) == 0
    best = json.loads((tmp_path / "tuned" / "best_params.json").read_text())
    assert best["method"] == toy and set(best["params"]) == {"stay_probability"}


def test_plugin_reaches_a_fresh_command_line(toy, tmp_path):
    import os

    env = dict(os.environ, UAV_MARL_PLUGINS="toy_plugin", PYTHONPATH=str(tmp_path))
    result = subprocess.run([sys.executable, "-m", "uav_marl", "evaluate", "--method", toy, "--scenario", "train",
                             "--uavs", "2", "--episodes", "1", "--jobs", "1", "--out", str(tmp_path / "e.csv")],
                            capture_output=True, text=True, env=env, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert pd.read_csv(tmp_path / "e.csv").method.tolist() == [toy]


def test_the_tuned_method_carries_the_committed_studys_best_parameters():
    from uav_marl.common.paths import results_dir

    best = json.loads((results_dir() / "tuning" / "mappo-shared-refresh__train__sum" / "best_params.json").read_text())
    spec = registry.get("mappo-tuned")
    assert best["method"] == spec.variant_of == "mappo-shared-refresh"
    assert dict(spec.defaults) == best["params"]
    assert dict(spec.overrides) == {"tracking_reward": "shared", "exploration_reward": "refresh"}


PLUGIN_CASES = {  # module text -> what the one line says
    "raise RuntimeError('boom')": "failed to load: RuntimeError: boom",
    "from uav_marl.methods.registry import register\nfrom baselines.base import RandomController, NoParams\n"
    "register('acmommt', kind='heuristic', predictor=RandomController, params=NoParams)":
        "'acmommt' is already registered",
    None: "is not found",
}


@pytest.mark.parametrize("text", list(PLUGIN_CASES), ids=["raises", "duplicate", "missing"])
def test_a_broken_plugin_is_one_line_and_help_still_answers(text, tmp_path):
    """Console script, plugin in the current folder and no PYTHONPATH (the README's example)."""
    import os
    import shutil

    if text is not None:
        (tmp_path / "broken_plugin.py").write_text(text + "\n")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["UAV_MARL_PLUGINS"] = "broken_plugin"
    exe = shutil.which("uav-marl") or pytest.skip("uav-marl console script not installed")
    out = tmp_path / "e.csv"
    run = subprocess.run([exe, "evaluate", "--method", "random", "--episodes", "1", "--out", str(out)],
                         capture_output=True, text=True, env=env, cwd=tmp_path)
    assert run.returncode == 2 and not out.exists()
    assert run.stderr.count("\n") == 1 and PLUGIN_CASES[text] in run.stderr, run.stderr
    for flag in ("--version", "--help"):
        ok = subprocess.run([exe, flag], capture_output=True, text=True, env=env, cwd=tmp_path)
        assert ok.returncode == 0 and ok.stdout and "warning: UAV_MARL_PLUGINS" in ok.stderr


def test_a_plugin_in_the_current_folder_needs_no_pythonpath_and_no_sampler(tmp_path):
    import os
    import shutil

    (tmp_path / "cwd_plugin.py").write_text(
        "from uav_marl.methods.registry import register\nfrom baselines.base import RandomController, NoParams\n"
        "register('cwd-random', kind='heuristic', predictor=RandomController, params=NoParams)\n")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["UAV_MARL_PLUGINS"] = "cwd_plugin"
    exe = shutil.which("uav-marl") or pytest.skip("uav-marl console script not installed")
    run = subprocess.run([exe, "evaluate", "--method", "cwd-random", "--uavs", "2", "--episodes", "1",
                          "--out", "e.csv"], capture_output=True, text=True, env=env, cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    tune = subprocess.run([exe, "tune", "--method", "cwd-random", "--trials", "1", "--storage",
                           f"sqlite:///{tmp_path}/s.db"], capture_output=True, text=True, env=env, cwd=tmp_path)
    assert tune.returncode == 2 and "has no Optuna sampler" in tune.stderr and tune.stderr.count("\n") == 1


def test_the_quick_benchmark_runs_a_fixed_set_whatever_else_is_registered(monkeypatch):
    from uav_marl.bench.commands import benchmark_tasks
    from uav_marl.bench.harness import available_methods

    def quick():
        return [m for m in available_methods() if registry.get(m).in_quick_benchmark]

    before = quick()
    assert {"random", "acmommt", "aco", "ippo", "mappo", "ref-bound", "mappo-fpi-aco"} <= set(before)
    assert "mappo-tuned" not in before and "ref-indisc" not in before and "aco-filter" not in before
    try:
        registry.register("aco-quick-probe", variant_of="aco", defaults={"rho": 0.5})
        flagged = registry.register("aco-quick-flagged", variant_of="aco", quick=True)
        assert not registry.register("aco-quick-child", variant_of="aco-quick-flagged").quick  # not inherited
        assert quick() == before + ["aco-quick-flagged"] and flagged.in_quick_benchmark
    finally:
        for name in ("aco-quick-probe", "aco-quick-flagged", "aco-quick-child"):
            registry.unregister(name)
    tasks = benchmark_tasks(["mappo"], ["20x20"], (4,), 2, 10000, {}, one_model=True)
    assert len(tasks) == 2 and {t.model.split("/")[-1] for t in tasks} == {"seed_0.json"}


def test_every_tuned_setting_is_the_trial_its_study_recorded():
    """``uav_marl/methods/tuned.json`` names the study and trial of each tuned method; the values
    are that trial's, as the study's committed ``trials.csv`` has them."""
    import pandas as pd

    from uav_marl.common.paths import PACKAGE_ROOT
    from uav_marl.methods.catalogue import TUNED

    entries = json.loads((PACKAGE_ROOT / "uav_marl" / "methods" / "tuned.json").read_text())
    assert set(entries) == set(TUNED) and {"planner-filter", "mappo-tuned"} <= set(entries)
    for method, entry in entries.items():
        trials = pd.read_csv(PACKAGE_ROOT / entry["study"] / "trials.csv")
        row = trials[trials.number == entry["trial"]].iloc[0]
        sampled = {k: v for k, v in entry["params"].items() if f"params_{k}" in row}
        assert sampled, method
        assert {k: row[f"params_{k}"] for k in sampled} == sampled, method
        assert dict(registry.get(method).defaults).items() >= sampled.items(), method
