"""The Fig. 4 experiment command in miniature: runs, resume, tables and panels."""

import json

import pandas as pd

from uav_marl.cli import main

TINY = {"n_envs": 2, "n_steps": 8, "batch_size": 40, "n_epochs": 1, "features_dim": 16, "channels": 4,
        "hidden": 8, "lstm_hidden": 8}


def test_convergence_writes_curves_summary_and_panels(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "p.json").write_text(json.dumps({"ippo": TINY, "mappo": TINY}))
    args = ["experiment", "convergence", "--algos", "ippo", "mappo", "--seeds", "0", "1", "--timesteps", "32",
            "--eval-every", "16", "--eval-episodes", "1", "--jobs", "2", "--params", "p.json", "--out", "conv"]
    assert main(args) == 0
    out = tmp_path / "conv"
    curves = pd.read_csv(out / "curves.csv")
    assert set(curves.algo) == {"ippo", "mappo"} and set(curves.seed) == {0, 1}
    assert {"env_steps", "agent_steps", "source", "action_mode", "mean_uav_return", "observation_rate",
            "exploration_rate", "entropy"} <= set(curves.columns)
    summary = pd.read_csv(out / "summary.csv")
    assert set(summary.algo) == {"ippo", "mappo"}
    assert set(summary.action_mode) == {"argmax", "sample", "spread"} and len(summary) == 6
    assert (summary["seeds"] == 2).all()
    assert (summary.observation_rate_ci_low <= summary.observation_rate_mean).all()
    assert (out / "fig4.png").stat().st_size > 10_000
    assert json.loads((out / "timing.json").read_text())["runs"] == 4
    capsys.readouterr()
    assert main(args) == 0  # everything finished: nothing is rerun
    assert "running" not in capsys.readouterr().out


def test_fig5_fig6_and_the_generated_report(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    results = tmp_path / "results"
    assert main(["experiment", "fig5", "--method", "aco", "--seed", "3", "--out", str(results / "paper")]) == 0
    assert (results / "paper" / "fig5.png").stat().st_size > 20_000
    info = json.loads((results / "paper" / "fig5.json").read_text())
    assert info["seed"] == 3 and set(info["snapshots"]) == {"30", "180"}
    assert main(["experiment", "fig6", "--methods", "acmommt", "random", "--radii", "1", "3", "--episodes", "2",
                 "--jobs", "1", "--out", str(results / "paper" / "fig6")]) == 0
    summary = pd.read_csv(results / "paper" / "fig6" / "summary.csv")
    assert len(summary) == 2 * 2 * 2 and set(summary.comm_radius) == {0.0, 6.0}
    assert main(["benchmark", "--methods", "random", "acmommt", "aco", "--scales", "20x20", "--uavs", "4", "6",
                 "--episodes", "2", "--jobs", "1", "--out-dir", str(results / "benchmark")]) == 0
    assert main(["experiment", "report", "--results", str(results)]) == 0
    text = (results / "README.md").read_text()
    for heading in ("## Fig. 4", "## Fig. 5", "## Fig. 6", "## Fig. 7 and Table 4"):
        assert heading in text
    assert "| acmommt | " in text and "A-CMOMMT and ACO far above Random" in text
    assert "nan" not in text.lower()
    import re

    for link in re.findall(r"\]\(([^)]+)\)", text):  # no link to a README this folder does not have
        assert (results / link).exists(), link
    (results / "benchmark" / "README.md").write_text("hand-written details\n")
    assert main(["experiment", "report", "--results", str(results)]) == 0
    assert "[benchmark/README.md](benchmark/README.md)" in (results / "README.md").read_text()


def test_ablation_trains_each_variant_and_compares_on_fresh_seeds(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "p.json").write_text(json.dumps({"ippo": TINY}))
    args = ["experiment", "ablation", "--algos", "ippo", "--variants", "paper", "shared", "summary", "--seeds", "0",
            "--timesteps", "16", "--eval-every", "16", "--eval-episodes", "1", "--jobs", "1", "--params", "p.json",
            "--out", "abl"]
    assert main(args) == 0
    summary = pd.read_csv(tmp_path / "abl" / "summary.csv")
    assert set(summary.variant) == {"paper", "shared", "summary"} and set(summary.action_mode) >= {"argmax", "sample"}
    run = json.loads((tmp_path / "abl" / "runs" / "summary" / "train__ippo__0" / "policy.json").read_text())
    assert run["overrides"] == {"obs_summary": True} and run["obs_channels"] == 5
    assert (tmp_path / "abl" / "ablation_sample.png").stat().st_size > 10_000


def test_report_counts_the_points_where_a_variant_reaches_the_heuristics(tmp_path):
    from uav_marl.experiments.report import fig7_section

    rows = []
    for n, obs in ((4, {"acmommt": 0.5, "aco": 0.4, "mappo-tuned": 0.45}),
                   (6, {"acmommt": 0.6, "aco": 0.7, "mappo-tuned": 0.65})):
        for method, o in obs.items():
            rows.append({"method": method, "action_mode": "sample" if method == "mappo-tuned" else "native",
                         "scenario": "20x20", "n_uavs": n, "observation_rate_mean": o,
                         "exploration_rate_mean": 0.9 if method == "mappo-tuned" else 0.8,
                         "observation_rate_std_mean": 0.2, "observation_rate_std_ci_low": 0.1,
                         "observation_rate_std_ci_high": 0.3})
    (tmp_path / "benchmark").mkdir()
    pd.DataFrame(rows).to_csv(tmp_path / "benchmark" / "summary.csv", index=False)
    lines = fig7_section(tmp_path)
    assert "| mappo-tuned [sample] | 1 of 2 | 1 of 2 | 2 of 2 | 2 of 2 |" in lines


def test_kickstart_tables_count_points_at_or_above_both_heuristics_and_who_dominates(tmp_path):
    from uav_marl.experiments.report import against_heuristics, write_report

    def row(method, n, o, e):
        return {"method": method, "action_mode": "native" if method in ("acmommt", "aco", "greedy") else "spread",
                "scenario": "20x20", "n_uavs": n, "observation_rate_mean": o, "exploration_rate_mean": e}

    rows = [row("acmommt", 4, 0.60, 0.86), row("aco", 4, 0.59, 0.88), row("greedy", 4, 0.5, 0.9),
            row("mappo-kick", 4, 0.61, 0.89),  # at or above both on both rates
            row("acmommt", 6, 0.70, 0.90), row("aco", 6, 0.69, 0.92), row("greedy", 6, 0.5, 0.95),
            row("mappo-kick", 6, 0.65, 0.91)]  # above A-CMOMMT in exploration only; ACO beats it on both
    table = against_heuristics(pd.DataFrame(rows))
    assert table == [["mappo-kick [spread]", "1", "2", "1", "1", "1 of 2", "aco (1)"]]
    for sub in ("heldout", "fig7"):
        (tmp_path / "kickstart" / sub).mkdir(parents=True)
    pd.DataFrame(rows).to_csv(tmp_path / "kickstart" / "fig7" / "summary.csv", index=False)
    held = pd.DataFrame([{**row("mappo-kick", 5, 0.6, 0.88), "runs": 3, "episodes": 150, **{
        f"{m}_{k}": 0.5 for m in ("observation_rate", "exploration_rate", "mean_uav_return")
        for k in ("mean", "ci_low", "ci_high")}}])
    held.to_csv(tmp_path / "kickstart" / "heldout" / "summary.csv", index=False)
    run = tmp_path / "kickstart" / "runs" / "train__mappo-kick__0"
    run.mkdir(parents=True)
    (run / "imitation.json").write_text(json.dumps({"teacher": "acmommt", "demo_seconds": 11.2, "clone": {
        "episodes": 160, "seconds": 31.6, "val_accuracy": 0.845}}))
    pd.DataFrame({"env_steps": [0, 300000], "wall_seconds": [1.0, 1389.4]}).to_csv(run / "learning_curve.csv")
    write_report(tmp_path)
    text = (tmp_path / "kickstart" / "tables.md").read_text()
    assert "| mappo-kick [spread] | 3 | 150 |" in text
    assert "| mappo-kick [spread] | 1 | 2 | 1 | 1 | 1 of 2 | aco (1) |" in text
    assert "| train__mappo-kick__0 | acmommt | 160 | 11 | 32 | 0.845 | 300000 | 1389 |" in text
