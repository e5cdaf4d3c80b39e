"""The method registry: the one list of methods, and a method registered from outside the package."""

import json
import subprocess
import sys
import textwrap

import pandas as pd
import pytest

from uav_marl import registry
from uav_marl.cli import main

TOY = textwrap.dedent('''
    """A toy controller living outside the package: always heads east, or stays."""
    from dataclasses import dataclass

    import numpy as np

    from baselines.base import Controller
    from uav_marl.registry import register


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
    assert set(registry.names("learned")) == {"ippo", "rippo", "mappo", "rmappo"}
    assert {n for n in registry.names() if registry.get(n).centralised} == {"mappo", "rmappo"}


def test_bad_registrations_are_refused():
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
