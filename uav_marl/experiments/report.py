"""``results/README.md``: every figure and table of the paper beside ours, with a verdict.

``uav-marl experiment report`` reads the committed CSVs (``results/convergence``,
``results/benchmark``, ``results/paper``) and writes the entry point of the results; every number
in it comes from those files. Verdict rules, stated in the page itself:

- a number of the paper is **reproduced** when it lies inside our 95% interval, **differs** otherwise;
- a qualitative claim is checked on our means as written beside it (e.g. "rises with R_s": every
  step up in R_s raises the mean);
- **not comparable** where the paper gives no number or we did not run the setting.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from uav_marl.bench.stats import markdown_table
from uav_marl.common.paths import results_dir
from uav_marl.methods import registry

#: ``docs/model.md``'s "Results the paper reports": Fig. 4's end values, Table 4.
PAPER_FIG4 = {
    "mappo": {"mean_uav_return": 110, "observation_rate": 0.28, "exploration_rate": 0.81},
    "ippo": {"mean_uav_return": 110, "observation_rate": 0.28, "exploration_rate": 0.81},
    "rmappo": {"mean_uav_return": 80, "observation_rate": 0.27, "exploration_rate": 0.75},
    "rippo": {"mean_uav_return": 80, "observation_rate": 0.27, "exploration_rate": 0.75},
}
PAPER_TABLE4 = {
    "mappo": (0.143, 0.174, 0.176, 0.185),
    "acmommt": (0.228, 0.237, 0.231, 0.239),
    "aco": (0.226, 0.254, 0.220, 0.193),
    "random": (0.119, 0.152, 0.148, 0.168),
}
METRIC_NAMES = {"mean_uav_return": "reward per UAV", "observation_rate": "observation rate",
                "exploration_rate": "exploration rate"}


def _verdict(paper: float, lo: float, hi: float) -> str:
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return "not comparable"
    return "reproduced" if lo <= paper <= hi else "differs"


def _fmt(v: float, digits: int = 3) -> str:
    return "-" if v is None or not np.isfinite(v) else f"{v:.{digits}f}"




def _ci(row, metric: str, digits: int = 3) -> str:
    return (f"{row[f'{metric}_mean']:.{digits}f} [{row[f'{metric}_ci_low']:.{digits}f}, "
            f"{row[f'{metric}_ci_high']:.{digits}f}]")


def convergence_tables(root: Path) -> list[str]:
    """The final evaluation per algorithm and action mode (mean [95% interval over seeds]), and
    the lockstep diagnostics; from ``convergence/summary.csv``."""
    import pandas as pd

    s = pd.read_csv(root / "convergence" / "summary.csv")
    rows = [[r.algo, r.action_mode, int(r.seeds), _ci(r, "observation_rate"), _ci(r, "exploration_rate"),
             _ci(r, "mean_uav_return", 0)] for _, r in s.iterrows()]
    diag = [[r.algo, r.action_mode, _ci(r, "colocated_fraction"), _ci(r, "distinct_cells", 2),
             _ci(r, "uavs_per_observed_target", 2)] for _, r in s.iterrows()]
    return (["Final evaluation, 10 fresh seeds per run, mean over the 5 training seeds [95% interval over seeds]:",
             ""] + markdown_table(rows, ["algorithm", "actions", "seeds", "observation rate", "exploration rate",
                                         "reward per UAV"])
            + ["", "How the team spreads (same episodes): fraction of steps with two UAVs in one cell, distinct "
               "UAV cells (of 5), UAVs within R_s of each observed target:", ""]
            + markdown_table(diag, ["algorithm", "actions", "steps with co-located UAVs", "distinct cells",
                                    "UAVs per observed target"]))


def _label(method: str, mode: str) -> str:
    return method if mode == "native" else f"{method} [{mode}]"


def benchmark_tables(root: Path) -> list[str]:
    """Observation and exploration rate per scale and UAV count for every method (mean [95%
    interval; learned methods pooled over their training seeds]) and Table 4's std."""
    import pandas as pd

    s = pd.read_csv(root / "benchmark" / "summary.csv")
    s["label"] = [_label(m, a) for m, a in zip(s.method, s.action_mode)]
    labels = list(dict.fromkeys(s.sort_values("observation_rate_mean", ascending=False).label))
    out = []
    for metric, title in (("observation_rate", "Average observation rate"),
                          ("exploration_rate", "Average exploration rate"),
                          ("observation_rate_std", "Table 4: std over targets of the per-target observation rate")):
        rows = []
        for (scale, n), g in s.groupby(["scenario", "n_uavs"]):
            if metric == "observation_rate_std" and scale != "20x20":
                continue
            by = {r.label: r for _, r in g.iterrows()}
            rows.append([scale, n] + [_ci(by[lab], metric) if lab in by else "-" for lab in labels])
        out += [f"### {title}", ""] + markdown_table(rows, ["scale", "UAVs", *labels]) + [""]
    runs = s.groupby("label").runs.max()
    out.append("Runs (training seeds) per learned method: " + ", ".join(
        f"{lab} {int(r)}" for lab, r in runs.items() if "[" in lab) + ".")
    return out


def fig6_tables(root: Path) -> list[str]:
    import pandas as pd

    s = pd.read_csv(root / "paper" / "fig6" / "summary.csv")
    rows = [[_label(r.method, r.action_mode), f"{r.sensing_radius:g}", "Com" if r.comm_radius > 0 else "NoCom",
             _ci(r, "mean_uav_return", 0), _ci(r, "observation_rate"), _ci(r, "exploration_rate")]
            for _, r in s.sort_values(["method", "comm_radius", "sensing_radius"]).iterrows()]
    return markdown_table(rows, ["method", "R_s", "communication", "reward per UAV", "observation rate",
                                 "exploration rate"])


def fig4_section(root: Path) -> list[str]:
    import pandas as pd

    from uav_marl.bench.stats import stratified_interval

    summary, curves = root / "convergence" / "summary.csv", root / "convergence" / "curves.csv"
    if not summary.exists() or not curves.exists():
        return ["## Fig. 4: convergence", "", "Not run yet (`uav-marl experiment convergence`).", ""]
    s = pd.read_csv(summary)
    c = pd.read_csv(curves)
    lines = ["## Fig. 4: convergence (training scenario, 5 seeds x 10^5 environment steps)", "",
             "The paper's end values (read off its Fig. 4) beside ours: the **training rollouts** (the last "
             "rollout rows of each seed: sampled actions, what we think the paper plotted) and the final "
             "evaluation on 10 fresh seeds in each action mode; mean over seeds [95% bootstrap interval over "
             "seeds].", "",
             "| algorithm | metric | paper | rollouts (sampled) | verdict | argmax | sample | spread |",
             "|---|---|---|---|---|---|---|---|"]
    rollout = c[c.source == "rollout"]
    for algo, paper in PAPER_FIG4.items():
        sub = rollout[rollout.algo == algo]
        if sub.empty:
            continue
        last = sub[sub.env_steps >= sub.env_steps.max() - 10_000]  # the last 10^4 env steps of each seed
        for metric, value in paper.items():
            per_seed = last.groupby("seed")[metric].mean().to_numpy()
            lo, hi = stratified_interval([per_seed[k:k + 1] for k in range(len(per_seed))])
            cells = []
            for mode in ("argmax", "sample", "spread"):
                row = s[(s.algo == algo) & (s.action_mode == mode)]
                cells.append("-" if row.empty else
                             f"{_fmt(row[f'{metric}_mean'].iloc[0], 0 if metric == 'mean_uav_return' else 3)}")
            d = 0 if metric == "mean_uav_return" else 3
            lines.append(f"| {algo} | {METRIC_NAMES[metric]} | {value} | {_fmt(per_seed.mean(), d)} "
                         f"[{_fmt(lo, d)}, {_fmt(hi, d)}] | {_verdict(value, lo, hi)} | " + " | ".join(cells) + " |")
    lines += ["", *_details(root, "convergence/README.md", "Details, curves and the lockstep measurements")]
    return lines


def fig6_section(root: Path) -> list[str]:
    import pandas as pd

    path = root / "paper" / "fig6" / "summary.csv"
    lines = ["## Fig. 6: sensing radius, with (Com, R_c = 6) and without (NoCom, R_c = 0) communication", ""]
    if not path.exists():
        return lines + ["Not run yet (`uav-marl experiment fig6`).", ""]
    s = pd.read_csv(path)
    lines += ["The paper's claims: reward, observation rate and exploration rate all rise with R_s; Com above "
              "NoCom. **Rises**: every step up in R_s raises the mean (Com). **Com above NoCom**: at how many "
              "radii the Com mean is above the NoCom mean.", "",
              "| method | rises with R_s: reward / observation / exploration | Com above NoCom (radii): reward / "
              "observation / exploration |", "|---|---|---|"]
    for (method, mode), g in s.groupby(["method", "action_mode"], sort=False):
        rises, above = [], []
        for metric in ("mean_uav_return", "observation_rate", "exploration_rate"):
            com = g[g.comm_radius > 0].sort_values("sensing_radius")[f"{metric}_mean"].to_numpy()
            nocom = g[g.comm_radius == 0].sort_values("sensing_radius")[f"{metric}_mean"].to_numpy()
            rises.append("yes" if len(com) > 1 and (np.diff(com) > 0).all() else "no")
            above.append(f"{int((com > nocom).sum())}/{len(com)}" if len(com) == len(nocom) else "-")
        lines.append(f"| {_label(method, mode)} | {' / '.join(rises)} | {' / '.join(above)} |")
    lines += ["", "![Fig. 6](paper/fig6/fig6.png)", "", *_details(root, "paper/README.md")]
    return lines


def table4_lines(s) -> list[str]:
    """Table 4 of the paper against ours (the std over targets of the per-target observation rate,
    20x20 / 10 targets) from the benchmark's summary ``s``."""
    lines = []
    lines += ["", "Table 4 (std over targets of the per-target observation rate, 20x20 / 10 targets), paper / ours "
              "[95% interval]:", "", "| method | 4 UAVs | 6 UAVs | 8 UAVs | 10 UAVs |", "|---|---|---|---|---|"]
    for method, paper in PAPER_TABLE4.items():
        rows = s[(s.method == method) & (s.scenario == "20x20")]
        if method == "mappo":
            rows = rows[rows.action_mode == rows.action_mode.iloc[0]] if not rows.empty else rows
        cells = []
        for n, p in zip((4, 6, 8, 10), paper):
            r = rows[rows.n_uavs == n]
            if r.empty:
                cells.append(f"{p} / -")
                continue
            lo, hi = r.observation_rate_std_ci_low.iloc[0], r.observation_rate_std_ci_high.iloc[0]
            cells.append(f"{p} / {_fmt(r.observation_rate_std_mean.iloc[0])} [{_fmt(lo)}, {_fmt(hi)}] "
                         f"({_verdict(p, lo, hi)})")
        mode = "native" if rows.empty else rows.action_mode.iloc[0]
        lines.append(f"| {_label(method, mode)} | " + " | ".join(cells) + " |")
    return lines


def fig7_section(root: Path) -> list[str]:
    import pandas as pd

    path = root / "benchmark" / "summary.csv"
    lines = ["## Fig. 7 and Table 4: three scales x 4-10 UAVs", ""]
    if not path.exists():
        return lines + ["Not run yet (`uav-marl benchmark --out-dir results/benchmark`).", ""]
    s = pd.read_csv(path)
    s["label"] = [_label(m, a) for m, a in zip(s.method, s.action_mode)]
    points = s.groupby(["scenario", "n_uavs"])
    n_points = points.ngroups
    obs = s.pivot_table(index=["scenario", "n_uavs"], columns="label", values="observation_rate_mean")
    expl = s.pivot_table(index=["scenario", "n_uavs"], columns="label", values="exploration_rate_mean")
    learned = [c for c in obs.columns if "[" in c]
    lines += [f"Claims of the paper checked on our means at the {n_points} points:", "",
              "| claim | ours | verdict |", "|---|---|---|"]
    rising = [c for c in obs.columns if all((np.diff(obs[c].xs(sc).to_numpy()) > 0).all()
                                            for sc in obs.index.get_level_values(0).unique())]
    lines.append(f"| observation rate rises with the UAV count, for all methods | rises for "
                 f"{len(rising)} of {len(obs.columns)} "
                 f"(not: {', '.join(c for c in obs.columns if c not in rising) or '-'}) | "
                 f"{'reproduced' if len(rising) == len(obs.columns) else 'differs'} |")
    paper_methods = [c for c in obs.columns if c.split(" ")[0] in ("random", "acmommt", "aco", "mappo")]
    for m in [c for c in learned if c.startswith("mappo ")]:
        rivals = [c for c in paper_methods if not c.startswith("mappo")] + [m]
        wins = int((obs[rivals].idxmax(axis=1) == m).sum())
        lines.append(f"| {m}: highest observation rate among the paper's methods in most cases | highest at "
                     f"{wins} of {n_points} | {'reproduced' if wins > n_points / 2 else 'differs'} |")
    if {"random", "acmommt", "aco"} <= set(obs.columns):
        ratio = float(np.mean([obs[m] / obs["random"] for m in ("acmommt", "aco")]))
        lines.append(f"| A-CMOMMT and ACO far above Random in observation rate | {ratio:.2f}x Random on average | "
                     f"{'reproduced' if ratio > 1.3 else 'differs'} |")
        rank = expl[[c for c in expl.columns if c.split(" ")[0] in ("random", "acmommt", "aco", "mappo")]]
        top = rank.idxmax(axis=1)
        lines.append(f"| Random explores most | Random highest at {int((top == 'random').sum())} of {n_points} "
                     f"(most often highest: {top.value_counts().idxmax()}) | "
                     f"{'reproduced' if (top == 'random').sum() > n_points / 2 else 'differs'} |")
    variants = [c for c in learned if _is_variant(c.split(" ")[0])]
    if variants and {"acmommt", "aco"} <= set(obs.columns):
        lines += ["", "Beyond the paper: the registered variants against the paper's heuristics at the "
                  f"{n_points} points (points where the variant's mean is at or above the heuristic's):", "",
                  "| method | observation >= A-CMOMMT | observation >= ACO | exploration >= A-CMOMMT | "
                  "exploration >= ACO |", "|---|---|---|---|---|"]
        for v in variants:
            lines.append(f"| {v} | " + " | ".join(
                f"{int((table[v] >= table[h]).sum())} of {n_points}"
                for table in (obs, expl) for h in ("acmommt", "aco")) + " |")
    lines += table4_lines(s)
    lines += ["", "![Fig. 7](benchmark/fig7.png)", "", *_details(root, "benchmark/README.md")]
    return lines


HEURISTIC_RIVALS = ("acmommt", "aco")


def against_heuristics(summary, rivals: tuple[str, ...] = HEURISTIC_RIVALS) -> list[list]:
    """Per learned method and action mode of a benchmark ``summary``: at how many of its points
    (scenario x UAV count) the mean observation AND exploration rates are at or above every one of
    ``rivals``; and which heuristics dominate it (both rates strictly higher) at how many points."""
    s = summary.copy()
    s["label"] = [_label(m, a) for m, a in zip(s.method, s.action_mode)]
    obs = s.pivot_table(index=["scenario", "n_uavs"], columns="label", values="observation_rate_mean")
    expl = s.pivot_table(index=["scenario", "n_uavs"], columns="label", values="exploration_rate_mean")
    heuristics = [c for c in obs.columns if "[" not in c]
    rows = []
    for label in [c for c in obs.columns if "[" in c]:
        ok = np.ones(len(obs), dtype=bool)
        cells = []
        for h in rivals:
            o, e = (obs[label] >= obs[h]).to_numpy(), (expl[label] >= expl[h]).to_numpy()
            cells += [f"{int(o.sum())}", f"{int(e.sum())}"]
            ok &= o & e
        dominated = [f"{h} ({int(n)})" for h in heuristics
                     if (n := ((obs[h] > obs[label]) & (expl[h] > expl[label])).sum())]
        rows.append([label, *cells, f"{int(ok.sum())} of {len(obs)}", ", ".join(dominated) or "none"])
    return rows


def kickstart_tables(root: Path) -> list[str]:
    """``results/kickstart``: the held-out comparison on the training scenario and Fig. 7's points."""
    import pandas as pd

    lines = []
    held = root / "kickstart" / "heldout" / "summary.csv"
    if held.exists():
        s = pd.read_csv(held)
        lines += ["Training scenario, held-out seeds (mean [95% interval]; learned methods pool their training "
                  "seeds with the two-stage bootstrap):", ""]
        lines += markdown_table(
            [[_label(r.method, r.action_mode), int(r.runs), int(r.episodes), _ci(r, "observation_rate"),
              _ci(r, "exploration_rate"), _ci(r, "mean_uav_return", 1)] for _, r in s.iterrows()],
            ["method", "seeds", "episodes", "observation rate", "exploration rate", "return per UAV (paper's)"])
        lines += [""]
    runs = sorted((root / "kickstart" / "runs").glob("*/imitation.json"))
    if runs:
        lines += ["Compute per run (this 2-core machine, two runs at a time): demonstrations, behaviour cloning "
                  "and reinforcement learning (the RL column includes its periodic evaluations):", ""]
        table = []
        for path in runs:
            info = json.loads(path.read_text())
            curve = path.parent / "learning_curve.csv"
            rl, steps = float("nan"), 0
            if curve.exists():
                c = pd.read_csv(curve)
                rl = float(c.wall_seconds.max()) if len(c) else float("nan")
                steps = int(c.env_steps.max()) if len(c) else 0
            clone = info["clone"]
            table.append([path.parent.name, info["teacher"], clone["episodes"], f"{info['demo_seconds']:.0f}",
                          f"{clone['seconds']:.0f}", f"{clone.get('val_accuracy', float('nan')):.3f}", steps,
                          "-" if steps == 0 else f"{rl:.0f}"])
        lines += markdown_table(table, ["run", "teacher", "demo episodes", "demos, s", "cloning, s",
                                        "held-out agreement", "RL env steps", "RL, s"])
        lines += [""]
    fig7 = root / "kickstart" / "fig7" / "summary.csv"
    if fig7.exists():
        s = pd.read_csv(fig7)
        lines += ["Fig. 7's points: how often each learned method's means are at or above the heuristics'; "
                  "the last columns count the points where both rates are at or above both A-CMOMMT's and "
                  "ACO's, and the heuristics that beat it on both rates at once:", ""]
        lines += markdown_table(against_heuristics(s), ["method", "obs >= A-CMOMMT", "expl >= A-CMOMMT",
                                                         "obs >= ACO", "expl >= ACO", "both rates >= both",
                                                         "dominated by (points)"])
        lines += [""]
    return lines


def _is_variant(method: str) -> bool:
    try:
        return registry.get(method).variant_of is not None
    except ValueError:  # a plugin's method that is not loaded now
        return False


def _details(root: Path, readme: str, text: str = "Details") -> list[str]:
    """A link to a hand-written README beside the tables, where ``root`` has one (a fresh
    ``experiment paper`` output folder has none: no dead link)."""
    return [f"{text}: [{readme}]({readme}).", ""] if (root / readme).exists() else []


def fig5_section(root: Path) -> list[str]:
    import json

    path = root / "paper" / "fig5.json"
    lines = ["## Fig. 5: the team's maps at t = 30 and t = 180", ""]
    if not path.exists():
        return lines + ["Not run yet (`uav-marl experiment fig5 --out results/paper`).", ""]
    info = json.loads(path.read_text())
    lines += [f"One episode of {info['method']} ({info['run']}, {info['action_mode']} actions), seed {info['seed']}: "
              f"observation rate {info['observation_rate']:.3f}, exploration rate {info['exploration_rate']:.3f} "
              "over the episode. The paper shows the same two maps for its MAPPO; a picture of one episode, "
              "**not comparable** by number.", "", "![Fig. 5](paper/fig5.png)", ""]
    return lines


def ceiling_part(root: Path) -> list[str]:
    """Beyond the paper: every method beside the references (``uav_marl.experiments.ceiling``)."""
    from uav_marl.experiments.ceiling import ceiling_section

    return ceiling_section(root) + _details(root, "ceiling/README.md")


def write_report(root: Path | None = None) -> Path:
    from uav_marl.bench.store import write_atomic

    root = Path(root or results_dir())
    lines = ["# Results: the paper's figures and tables beside ours", "",
             "Generated by `uav-marl experiment report` from the CSVs in this folder; do not edit by hand. "
             "Verdicts: a number of the paper is **reproduced** when it lies inside our 95% interval and "
             "**differs** otherwise; a qualitative claim is checked on our means as stated beside it; **not "
             "comparable** where the paper gives no number.", ""]
    for section in (fig4_section, fig5_section, fig6_section, fig7_section, ceiling_part):
        lines += section(root)
    path = root / "README.md"
    write_atomic(path, "\n".join(lines) + "\n")
    for csv, target, make in (("convergence/summary.csv", "convergence/tables.md", convergence_tables),
                              ("benchmark/summary.csv", "benchmark/tables.md", benchmark_tables),
                              ("paper/fig6/summary.csv", "paper/fig6/tables.md", fig6_tables),
                              ("kickstart/heldout/summary.csv", "kickstart/tables.md", kickstart_tables)):
        if (root / csv).exists():
            write_atomic(root / target, "\n".join(["<!-- generated by uav-marl experiment report -->", ""]
                                                    + make(root)) + "\n")
    return path


def report_command(args) -> None:
    print(f"wrote {write_report(Path(args.results) if args.results else None)}")
