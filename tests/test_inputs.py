"""Bad input answered in one line: seeds, render modes, study names, plugins that exit."""

import sys
import warnings

import pytest

import uav_marl
from uav_marl import registry
from uav_marl.cli import main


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
