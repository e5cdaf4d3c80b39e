"""The command line: the main job in miniature, GIF rendering, and bad input."""

import subprocess
import sys

import pandas as pd
import pytest

from uav_marl.cli import main


def run_cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "uav_marl", *args], cwd=cwd, capture_output=True, text=True)


@pytest.mark.parametrize("args,needle", [
    (["evaluate", "--method", "nope", "--out", "x.csv"], "unknown method 'nope'; choose from random"),
    (["evaluate", "--method", "aco", "--scenario", "10x10", "--out", "x.csv"], "unknown scenario '10x10'; choose from train"),
    (["evaluate", "--method", "aco", "--uavs", "0", "--out", "x.csv"], "--uavs must all be >= 1"),
    (["evaluate", "--method", "aco", "--episodes", "0", "--out", "x.csv"], "--episodes must be >= 1"),
    (["benchmark", "--methods", "random", "zzz", "--out-dir", "bench"], "unknown method 'zzz'"),
    (["benchmark", "--scales", "20x20", "50x50", "--out-dir", "bench"], "unknown scenario '50x50'"),
    (["benchmark", "--episodes", "0", "--out-dir", "bench"], "--episodes must be >= 1"),
    (["evaluate", "--method", "mappo", "--model", "missing.zip", "--out", "x.csv"], "no trained model"),
    (["render", "--policy", "nope", "--out", "x.gif"], "unknown method 'nope'"),
])
def test_bad_input_one_line_exit_2_nothing_written(tmp_path, args, needle):
    result = run_cli(*args, cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], result.stderr
    assert list(tmp_path.iterdir()) == []


def test_evaluate_writes_rows(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "e.csv"
    assert main(["evaluate", "--method", "greedy", "--scenario", "train", "--uavs", "2", "3",
                 "--episodes", "2", "--jobs", "1", "--out", str(out)]) == 0
    df = pd.read_csv(out)
    assert len(df) == 4 and set(df.n_uavs) == {2, 3} and set(df.method) == {"greedy"}


def test_benchmark_quick_writes_tables_and_plot(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["benchmark", "--quick", "--methods", "random", "acmommt", "--scales", "20x20",
                 "--uavs", "2", "--episodes", "2", "--jobs", "1"]) == 0
    out = tmp_path / "results" / "benchmark" / "quick"
    episodes = pd.read_csv(out / "episodes.csv")
    summary = pd.read_csv(out / "summary.csv")
    assert len(episodes) == 4 and len(summary) == 2
    assert (out / "fig7.png").stat().st_size > 10_000


def test_render_gif(tmp_path):
    from PIL import Image

    out = tmp_path / "episode.gif"
    assert main(["render", "--policy", "aco", "--steps", "4", "--out", str(out)]) == 0
    with Image.open(out) as im:
        assert im.n_frames == 5
