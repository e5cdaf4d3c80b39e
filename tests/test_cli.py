"""The command line: the main job in miniature, GIF rendering, and bad input."""

import subprocess
import sys

import pandas as pd
import pytest

from uav_marl.cli import main


def run_cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "uav_marl", *args], cwd=cwd, capture_output=True, text=True)


@pytest.mark.parametrize("args,needle", [
    (["evaluate", "--method", "nope", "--out", "x.csv"], "invalid choice: 'nope' (choose from 'random'"),
    (["evaluate", "--method", "aco", "--scenario", "10x10", "--out", "x.csv"],
     "invalid choice: '10x10' (choose from 'train'"),
    (["evaluate", "--method", "aco", "--uavs", "0", "--out", "x.csv"], "--uavs must all be >= 1"),
    (["evaluate", "--method", "aco", "--episodes", "0", "--out", "x.csv"], "--episodes must be in 1..100000"),
    (["benchmark", "--methods", "random", "zzz", "--out-dir", "bench"], "invalid choice: 'zzz'"),
    (["benchmark", "--scales", "20x20", "50x50", "--out-dir", "bench"], "invalid choice: '50x50'"),
    (["benchmark", "--episodes", "0", "--out-dir", "bench"], "--episodes must be in 1..100000"),
    (["evaluate", "--method", "mappo", "--model", "missing.zip", "--out", "x.csv"], "no model file missing.zip"),
    (["evaluate", "--method", "aco", "--seed", "-5", "--out", "x.csv"], "--seed must be >= 0"),
    (["evaluate", "--method", "aco", "--model", "m.json", "--out", "x.csv"], "--model is for learned methods"),
    (["render", "--policy", "nope", "--out", "x.gif"], "invalid choice: 'nope'"),
    (["render", "--policy", "aco", "--fps", "0", "--out", "x.gif"], "--fps must be >= 1"),
    (["render", "--policy", "aco", "--seed", "-1", "--out", "x.gif"], "--seed must be >= 0"),
    (["render", "--policy", "aco", "--agent", "uav_99", "--out", "x.gif"], "--agent must be one of"),
    (["render", "--policy", "aco", "--out", "x.png"], "--out must name a .gif file"),
    (["train", "--algo", "ippo", "--seed", "-1", "--out", "runs"], "seed must be an integer in 0..2^32 - 1"),
    (["train", "--algo", "ippo", "--eval-every", "0", "--out", "runs"], "eval-every must be an integer >= 1"),
    (["train", "--algo", "ippo", "--checkpoint-every", "0", "--out", "runs"], "checkpoint-every must be an integer"),
    (["train", "--algo", "ippo", "--eval-episodes", "0", "--out", "runs"], "eval-episodes must be an integer >= 1"),
    (["train", "--algo", "ippo", "--threads", "0", "--out", "runs"], "threads must be an integer >= 1"),
    (["tune", "--method", "aco", "--eval-every", "0"], "--eval-every must be >= 1"),
    (["tune", "--method", "ippo", "--timesteps", "0"], "--timesteps must be >= 1"),
    (["tune", "--method", "aco", "--heldout", "-2"], "--heldout must be >= 0"),
    (["tune", "--method", "aco", "--heartbeat", "0"], "--heartbeat must be >= 1"),
    (["tune", "--method", "aco", "--storage", "sqlite:///"], "--storage must be an Optuna/SQLAlchemy URL"),
    (["tune", "--method", "aco", "--storage", "garbage"], "got 'garbage'"),
    (["evaluate", "--method", "aco", "--params", "/nonexistent.json", "--out", "x.csv"], "cannot read parameter file"),
    (["benchmark", "--methods", "aco", "--scales", "20x20", "--uavs", "2", "--episodes", "1", "--out-dir",
      "/proc/no/such"], "cannot write"),
    (["experiment", "fig6", "--methods", "aco", "--radii", "0", "--out", "f6"], "sensing_radius must be in"),
    (["train", "--algo", "ippo", "--timesteps", "16", "--out", "/proc/no/such"], "cannot write /proc/no"),
    (["render", "--policy", "aco", "--steps", "2", "--out", "/proc/no/such.gif"], "cannot write or read /proc/no"),
    (["experiment", "fig5", "--method", "aco", "--out", "/proc/no/such"], "cannot write or read /proc/no"),
    (["evaluate", "--method", "aco", "--episodes", "100000000", "--out", "x.csv"], "--episodes must be in 1..100000"),
    (["benchmark", "--episodes", "100000000", "--out-dir", "bench"], "--episodes must be in 1..100000"),
    (["evaluate", "--method", "aco", "--seed", "99999999999999999999", "--out", "x.csv"],
     "at most 2^63 - 1"),
    (["train", "--algo", "ippo", "--timesteps", "0", "--out", "runs"], "imitation only, which needs a teacher"),
    (["train", "--algo", "ippo", "--teacher", "mappo", "--out", "runs"], "invalid choice: 'mappo'"),
    (["train", "--algo", "ippo", "--resume", "--out", "runs"], "holds no run (no run.json)"),
    (["train", "--algo", "ippo", "--keep-checkpoints", "0", "--out", "runs"], "keep-checkpoints must be an integer"),
    (["train", "--algo", "ippo", "--seed", str(2**32), "--out", "runs"], "seed must be an integer in 0..2^32 - 1"),
    (["experiment", "convergence", "--algos", "ippo", "--timesteps", "0", "--out", "c"], "--timesteps must be >= 1"),
    (["experiment", "fig6", "--methods", "aco", "--episodes", "100000000", "--out", "f6"], "--episodes must be in"),
    (["experiment", "fig6", "--methods", "aco", "--seed", "-3", "--out", "f6"], "--seed must be >= 0"),
    (["tune", "--method", "aco", "--episodes", "100000000"], "--episodes must be in 1..100000"),
    (["tune", "--method", "aco", "--storage", "sqlite:////nonexistent/dir/s.db"],
     "folder /nonexistent/dir does not exist"),
])
def test_bad_input_one_line_exit_2_nothing_written(tmp_path, args, needle):
    result = run_cli(*args, cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], result.stderr
    assert list(tmp_path.iterdir()) == []


def test_render_gif_is_the_episode_of_the_csv_row(tmp_path, monkeypatch, capsys):
    """``render --seed s`` shows the episode behind the harness's row for that method and seed."""
    from PIL import Image

    monkeypatch.chdir(tmp_path)
    out = tmp_path / "e.csv"
    assert main(["evaluate", "--method", "aco", "--scenario", "train", "--episodes", "1", "--seed", "10003",
                 "--jobs", "1", "--out", str(out)]) == 0
    row = pd.read_csv(out).iloc[0]
    capsys.readouterr()
    assert main(["render", "--policy", "aco", "--seed", "10003", "--out", "ep.gif"]) == 0
    printed = capsys.readouterr().out
    assert f"observation rate {row.observation_rate:.4f}" in printed
    assert f"exploration rate {row.exploration_rate:.4f}" in printed
    assert f"return per UAV {row.mean_uav_return:.4f}" in printed
    with Image.open(tmp_path / "ep.gif") as im:
        assert im.n_frames == row.steps + 1


@pytest.mark.parametrize("content,needle", [
    ('{"aco": {"alpha": NaN}}', "alpha must be a finite number"),
    ('{"aco": {"rho": "abc"}}', "rho must be a finite number"),
    ('{"greedy": {"w_track": 1.0}}', "none of ['aco']"),
    ("[1, 2]", "expected {method: {param: value}}"),
])
def test_bad_parameter_files(tmp_path, content, needle):
    (tmp_path / "p.json").write_text(content)
    result = run_cli("evaluate", "--method", "aco", "--params", "p.json", "--out", "x.csv", cwd=tmp_path)
    assert result.returncode == 2 and needle in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.json"]


def test_an_output_that_is_a_directory_is_refused_and_kept(tmp_path):
    (tmp_path / "out").mkdir()
    result = run_cli("evaluate", "--method", "aco", "--episodes", "1", "--out", "out", cwd=tmp_path)
    assert result.returncode == 2 and "is a directory" in result.stderr
    assert list((tmp_path / "out").iterdir()) == []


def test_version_and_bare_command(tmp_path):
    result = run_cli("--version", cwd=tmp_path)
    assert result.returncode == 0 and result.stdout.startswith("uav-marl ")
    result = run_cli(cwd=tmp_path)
    assert result.returncode == 2 and "COMMAND" in result.stderr and "benchmark" in result.stderr


def test_evaluate_writes_rows(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "e.csv"
    assert main(["evaluate", "--method", "greedy", "--scenario", "train", "--uavs", "2", "3",
                 "--episodes", "2", "--jobs", "1", "--out", str(out)]) == 0
    assert b"\r" not in out.read_bytes()  # plain \n line ends
    df = pd.read_csv(out)
    assert len(df) == 4 and set(df.n_uavs) == {2, 3} and set(df.method) == {"greedy"}


def test_benchmark_quick_writes_tables_and_plot(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["benchmark", "--quick", "--methods", "random", "acmommt", "--scales", "20x20",
                 "--uavs", "2", "--episodes", "2", "--jobs", "1"]) == 0
    out = tmp_path / "runs" / "benchmark" / "quick"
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


def test_shipped_models_are_found_from_any_folder(tmp_path):
    """Results do not depend on the current folder: a folder outside the repository finds them."""
    result = run_cli("evaluate", "--method", "mappo", "--scenario", "train", "--uavs", "3", "--episodes", "1",
                     "--jobs", "1", "--out", "e.csv", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    rows = pd.read_csv(tmp_path / "e.csv")
    assert sorted(r.split("@")[0] for r in rows.run) == [f"seed_{k}" for k in range(5)]
    assert set(rows.action_mode) == {"sample"} and rows.params.nunique() == 1
    result = run_cli("benchmark", "--quick", "--methods", "random", "ippo", "--scales", "20x20", "--jobs", "1",
                     cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    summary = pd.read_csv(tmp_path / "runs" / "benchmark" / "quick" / "summary.csv")
    assert set(summary.method) == {"random", "ippo"} and (summary[summary.method == "ippo"].runs == 1).all()  # one seed
