"""Bad input answered in one line: seeds, render modes, study names, plugins that exit, damaged files."""

import sys
import warnings

import pytest

import uav_marl
from uav_marl.cli import main
from uav_marl.methods import registry


@pytest.mark.parametrize("seed", [-1, 1.5, "3", True])
def test_reset_seed_is_checked_by_the_env(seed):
    env = uav_marl.parallel_env("train")
    with pytest.raises(ValueError, match="seed must be a non-negative integer"):
        env.reset(seed=seed)
    env.reset(seed=0)  # still usable


def test_render_without_a_render_mode_warns_and_gives_no_frame():
    env = uav_marl.parallel_env("train")
    env.reset(seed=0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert env.render() is None
    assert any("render_mode" in str(w.message) for w in caught)


@pytest.mark.parametrize("name", ["../../escape", "a/b", "..", ".hidden", "a\\b"])
def test_study_names_stay_inside_the_tuning_folder(tmp_path, monkeypatch, capsys, name):
    monkeypatch.chdir(tmp_path)
    assert main(["tune", "--method", "random", "--trials", "1", "--study-name", name]) == 2
    assert "--study-name" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())  # no storage, no folder, nothing outside


def test_a_plugin_that_exits_is_one_line(tmp_path, monkeypatch):
    (tmp_path / "exiting_plugin.py").write_text("import sys\nsys.exit(3)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    sys.modules.pop("exiting_plugin", None)
    errors = registry.load_plugins("exiting_plugin", strict=False)
    assert errors == ["UAV_MARL_PLUGINS module 'exiting_plugin' failed to load: SystemExit: 3"]
    with pytest.raises(registry.PluginError, match="SystemExit"):
        registry.load_plugins("exiting_plugin")


@pytest.mark.skipif(__import__("torch").cuda.is_available(), reason="a CUDA device is there")
def test_train_on_a_missing_device_is_refused_before_anything_is_written(tmp_path, capsys):
    assert main(["train", "--algo", "ippo", "--timesteps", "16", "--device", "cuda", "--out", str(tmp_path / "r")]) == 2
    assert "no CUDA device" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("damage", ["random", "truncated", "a pickle"])
def test_damaged_weights_with_a_matching_hash_are_one_line_and_never_advise_unpickling(tmp_path, damage, capsys):
    import fractions
    import hashlib
    import io
    import json
    import shutil

    import numpy as np
    import torch

    from uav_marl.common.paths import models_dir
    from uav_marl.policy.predictors import load_policy

    def torch_saved(obj):  # a torch file holding an object other than tensors (weights_only refuses it)
        buf = io.BytesIO()
        torch.save(obj, buf)
        return buf.getvalue()

    for suffix in (".json", ".pt"):
        shutil.copy(models_dir() / "ippo" / f"seed_0{suffix}", tmp_path / f"seed_0{suffix}")
    pt, js = tmp_path / "seed_0.pt", tmp_path / "seed_0.json"
    data = {"random": np.random.default_rng(0).bytes(4096), "truncated": pt.read_bytes()[:3000],
            "a pickle": torch_saved({"weights": fractions.Fraction(1, 3)})}[damage]
    pt.write_bytes(data)
    info = json.loads(js.read_text())
    js.write_text(json.dumps({**info, "sha256": hashlib.sha256(data).hexdigest()}))
    with pytest.raises(ValueError) as caught:
        load_policy(pt, expect_method="ippo")
    message = str(caught.value)
    assert str(pt) in message and "\n" not in message and "weights_only" not in message
    assert main(["evaluate", "--method", "ippo", "--model", str(pt), "--episodes", "1", "--uavs", "2",
                 "--out", str(tmp_path / "e.csv")]) == 2
    err = capsys.readouterr().err.strip()
    assert str(pt) in err and "weights_only" not in err and len(err.splitlines()) == 1
    assert not (tmp_path / "e.csv").exists()


def test_a_damaged_normaliser_is_named_not_its_intact_model(tmp_path, capsys):
    """A run folder of an earlier release: an intact SB3 zip beside a damaged ``vecnormalize_*.pkl``."""
    from uav_marl.learn.runs import RunSpec
    from uav_marl.learn.train import _load_checkpoint, check_train_params, make_training_env, train

    tiny = {"n_envs": 2, "n_steps": 8, "batch_size": 16, "n_epochs": 1, "features_dim": 16, "channels": 4,
            "hidden": 8}
    base = dict(algo="ippo", scenario="train", seed=0, out=str(tmp_path), params=tiny, eval_every=16,
                eval_episodes=1, final_eval_episodes=1, checkpoint_every=16, overrides=dict(max_steps=8))
    train(RunSpec(timesteps=32, **base), progress=False)
    run = tmp_path / "train__ippo__0"
    config, params = RunSpec(timesteps=32, **base).config(), check_train_params("ippo", tiny)
    for steps in (16, 32):  # both checkpoints as an earlier release wrote them
        model, _, venv = _load_checkpoint(run, "ippo", make_training_env(config, "ippo", params), params, "cpu", 0)
        model.save(run / "checkpoints" / f"model_{steps:09d}.zip")
        venv.save(run / "checkpoints" / f"vecnormalize_{steps:09d}.pkl")
    for p in (run / "checkpoints").glob("state_*"):
        p.unlink()
    (run / "model.zip").unlink()
    (run / "final_eval.json").unlink()
    (run / "checkpoints" / "vecnormalize_000000032.pkl").write_bytes(b"\x80\x04" + b"\xff" * 64)
    capsys.readouterr()
    train(RunSpec(timesteps=32, **base), resume=True, progress=False)
    err = capsys.readouterr().err
    assert "normaliser vecnormalize_000000032.pkl does not load" in err
    assert "model_000000032.zip does not load" not in err and "resuming from model_000000016.zip" in err


def test_an_output_that_cannot_be_synced_is_refused_before_any_episode(tmp_path, monkeypatch, capsys):
    import errno
    import os

    from uav_marl.bench import store

    link = tmp_path / "null.csv"
    link.symlink_to("/dev/null")
    args = ["evaluate", "--method", "random", "--episodes", "2", "--uavs", "2", "--out"]
    assert main([*args, str(link)]) == 2
    err = capsys.readouterr().err
    assert str(link) in err and "not a regular file" in err and len(err.strip().splitlines()) == 1
    ran = []
    monkeypatch.setattr(store, "read_rows", lambda *a, **k: ran.append(1))  # never reached

    def no_sync(fd):
        raise OSError(errno.EINVAL, os.strerror(errno.EINVAL))

    monkeypatch.setattr(store.os, "fsync", no_sync)
    out = tmp_path / "e.csv"
    assert main([*args, str(out)]) == 2
    err = capsys.readouterr().err
    assert f"cannot write {out}: Invalid argument" in err and not ran
    assert sorted(p.name for p in tmp_path.iterdir()) == ["null.csv"]  # no header-only file, no lock left


def test_a_run_folder_has_one_writer_and_a_stale_lock_is_taken_over(tmp_path, capsys):
    import json
    import os

    from uav_marl.common.locks import FileLock

    tiny = json.dumps({"ippo": {"n_envs": 2, "n_steps": 8, "batch_size": 16, "n_epochs": 1, "features_dim": 16,
                       "channels": 4, "hidden": 8}})
    (tmp_path / "p.json").write_text(tiny)
    args = ["train", "--algo", "ippo", "--timesteps", "16", "--out", str(tmp_path), "--params",
            str(tmp_path / "p.json"), "--eval-episodes", "1"]
    lock_path = tmp_path / ".train__ippo__0.lock"
    with FileLock(lock_path, "held by the test"):  # another process training this folder
        assert main(args) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "train__ippo__0 is being trained by another process" in err
        assert f"process {os.getpid()}" in err
        assert not (tmp_path / "train__ippo__0").exists()  # nothing written
    lock_path.write_text(json.dumps({"pid": 999999, "host": "gone", "command": "uav-marl train"}))  # stale
    assert main(args) == 0
    assert (tmp_path / "train__ippo__0" / "final_eval.json").exists() and not lock_path.exists()
    commit = json.loads((tmp_path / "train__ippo__0" / "run.json").read_text())["commit"]  # the code's commit
    assert commit is None or len(commit.split("+")[0]) == 40


def test_sizes_are_bounded_by_the_memory_budget_not_fixed_maxima(monkeypatch):
    from uav_marl.common.memory import MEMORY_ENV, memory_budget
    from uav_marl.sim.config import make_config
    from uav_marl.sim.world import World

    monkeypatch.setenv(MEMORY_ENV, "4")
    assert memory_budget() == 4 * 2**30
    big = make_config("train", n_uavs=10000)  # a config allocates nothing; its world is refused
    with pytest.raises(ValueError, match=r"ScenarioConfig\.n_uavs: a world of 10,000 UAVs .* GiB budget"):
        World(big)
    with pytest.raises(ValueError, match="n_uavs"):
        uav_marl.parallel_env(big)
    monkeypatch.setenv(MEMORY_ENV, "100")  # a bigger machine: the same world would be allowed
    from uav_marl.common.memory import check_world

    check_world(10000, 20, 20)
    monkeypatch.setenv(MEMORY_ENV, "4")
    config = make_config("train", n_uavs=1000)  # one copy fits, 64 do not
    with pytest.raises(ValueError, match="World batch"):
        World(config, 64)
    for bad in ("0", "-1", "lots", "inf"):
        monkeypatch.setenv(MEMORY_ENV, bad)
        with pytest.raises(ValueError, match=MEMORY_ENV):
            memory_budget()


def test_a_chunk_of_episodes_holds_as_many_world_copies_as_fit(monkeypatch):
    from uav_marl.bench.harness import EpisodeTask, chunks
    from uav_marl.common.memory import MEMORY_ENV, world_bytes

    tasks = [EpisodeTask("random", "train", 5, seed) for seed in range(16)]
    assert [len(c) for c in chunks(tasks)] == [16]
    monkeypatch.setenv(MEMORY_ENV, str(3 * world_bytes(5, 20, 20) / 0.25 / 2**30))  # a quarter holds 3
    assert [len(c) for c in chunks(tasks)] == [3, 3, 3, 3, 3, 1]


@pytest.mark.parametrize("params, field", [({"n_steps": 10**7}, "n_steps"), ({"n_envs": 10**5}, "n_envs"),
                                           ({"hidden": 10**12}, "hidden"), ({"hidden": 20000}, "hidden"),
                                           ({"batch_size": 10**7, "n_steps": 10**5}, "batch_size"),
                                           ({"bc_episodes": 100000, "teacher": "aco"}, "bc_episodes")])
def test_training_sizes_that_cannot_fit_are_one_line_before_anything_is_written(tmp_path, monkeypatch, capsys,
                                                                                params, field):
    import collections
    import json
    import shutil

    from uav_marl.common.memory import MEMORY_ENV

    monkeypatch.setenv(MEMORY_ENV, "8")
    usage = collections.namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda path: usage(2**40, 2**40 - 2**33, 2**33))  # 8 GiB free
    (tmp_path / "p.json").write_text(json.dumps({"ippo": params}))
    assert main(["train", "--algo", "ippo", "--out", str(tmp_path / "runs"), "--params", str(tmp_path / "p.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and field in err and ("GiB" in err or "cannot be built" in err)
    assert not (tmp_path / "runs").exists()


def test_evaluate_with_more_uavs_than_fit_is_refused_before_any_episode(tmp_path, monkeypatch, capsys):
    from uav_marl.common.memory import MEMORY_ENV

    monkeypatch.setenv(MEMORY_ENV, "4")
    out = tmp_path / "e.csv"
    assert main(["evaluate", "--method", "random", "--uavs", "10000", "--episodes", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "n_uavs" in err and "GiB" in err and len(err.splitlines()) == 1 and not out.exists()


def test_a_policy_file_edited_to_another_size_is_refused_before_it_is_built(tmp_path):
    import json
    import shutil

    from uav_marl.common.paths import models_dir
    from uav_marl.policy.predictors import load_policy

    for suffix in (".json", ".pt"):
        shutil.copy(models_dir() / "ippo" / f"seed_0{suffix}", tmp_path / f"seed_0{suffix}")
    js = tmp_path / "seed_0.json"
    info = json.loads(js.read_text())
    for hidden, match in ((20000, r"weights do not fit .* \(20000, "), (10**12, "cannot be built")):
        js.write_text(json.dumps({**info, "params": {**info["params"], "hidden": hidden}}))
        with pytest.raises(ValueError, match=match):
            load_policy(tmp_path / "seed_0.pt")


def test_a_damaged_labelled_chunk_is_named_with_what_to_do(tmp_path):
    import numpy as np

    from uav_marl.learn.improve import load_chunks

    np.savez_compressed(tmp_path / "chunk_0.npz", a=np.arange(3))
    (tmp_path / "chunk_8.npz").write_bytes(b"PK\x03\x04" + b"\x00" * 40)
    with pytest.raises(ValueError, match=r"chunk_8\.npz does not load .*delete it and rerun"):
        load_chunks(tmp_path)
    np.savez_compressed(tmp_path / "chunk_8.npz", b=np.arange(3))
    with pytest.raises(ValueError, match=r"chunk_8\.npz holds \['b'\]"):
        load_chunks(tmp_path)
    np.savez_compressed(tmp_path / "chunk_8.npz", a=np.arange(2))
    assert load_chunks(tmp_path)["a"].tolist() == [0, 1, 2, 0, 1]


def test_a_bad_memory_budget_never_breaks_import_or_help():
    import os
    import subprocess

    env = {**os.environ, "UAV_MARL_MEMORY_GIB": "abc"}
    help_ = subprocess.run([sys.executable, "-m", "uav_marl", "--help"], env=env, capture_output=True, text=True,
                           timeout=120)
    assert help_.returncode == 0 and "usage" in help_.stdout


def test_a_bad_memory_budget_is_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("UAV_MARL_MEMORY_GIB", "abc")
    assert main(["evaluate", "--method", "random", "--episodes", "1", "--out", str(tmp_path / "e.csv")]) == 2
    assert "UAV_MARL_MEMORY_GIB must be a positive number" in capsys.readouterr().err


def test_the_env_factory_pickles_as_a_function_does():
    import functools
    import pickle

    made = pickle.loads(pickle.dumps(functools.partial(uav_marl.envs.search_track, "train", max_steps=5)))()
    assert made.possible_agents[0] == "uav_0"
