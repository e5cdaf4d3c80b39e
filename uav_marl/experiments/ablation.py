"""Beyond the paper: ``uav-marl experiment ablation``, each learned method trained under reward and
observation variants x seeds, evaluated on fresh seeds beside A-CMOMMT."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from uav_marl.bench.commands import load_params_file
from uav_marl.bench.plots import save_figure
from uav_marl.bench.runner import parallel_map
from uav_marl.bench.stats import stratified_interval
from uav_marl.bench.store import write_atomic
from uav_marl.experiments.convergence import report_run, run_training
from uav_marl.learn.train import RunSpec

# ---------------------------------------------------------------------------------- ablation
#: Beyond the paper: variants of the reward and the observation (``ScenarioConfig`` fields), each
#: alone and in the combinations that looked promising; ``paper`` is the paper's configuration.
ABLATION_VARIANTS: dict[str, dict[str, Any]] = {
    "paper": {},
    "shared": {"tracking_reward": "shared"},
    "refresh": {"exploration_reward": "refresh"},
    "overlap2": {"w_overlap": 2.0},
    "summary": {"obs_summary": True},
    "shared+refresh": {"tracking_reward": "shared", "exploration_reward": "refresh"},
    "shared+refresh+summary": {"tracking_reward": "shared", "exploration_reward": "refresh", "obs_summary": True},
}
ABLATION_METRICS = ("observation_rate", "exploration_rate", "uavs_per_observed_target", "distinct_cells")


def ablation_specs(algos, variants, seeds, timesteps: int, out: Path, eval_every: int = 10_000,
                   params: dict[str, dict] | None = None, eval_episodes: int = 5):
    params = params or {}
    return [(variant, RunSpec(a, "train", s, timesteps, str(out / "runs" / variant), params=dict(params.get(a, {})),
                              eval_every=eval_every, eval_episodes=eval_episodes, checkpoint_every=eval_every,
                              overrides=dict(ABLATION_VARIANTS[variant])))
            for variant in variants for a in algos for s in seeds]


def plot_ablation(summary, reference: dict[str, float], path: Path, mode: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = summary[summary.action_mode == mode]
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.6))
    variants = list(dict.fromkeys(rows.variant))
    algos = list(dict.fromkeys(rows.algo))
    width = 0.8 / max(len(algos), 1)
    for ax, metric in zip(axes, ("observation_rate", "exploration_rate")):
        for k, algo in enumerate(algos):
            sub = rows[rows.algo == algo].set_index("variant").reindex(variants)
            x = np.arange(len(variants)) + (k - (len(algos) - 1) / 2) * width
            mean = sub[f"{metric}_mean"]
            err = np.vstack([mean - sub[f"{metric}_ci_low"], sub[f"{metric}_ci_high"] - mean])
            ax.bar(x, sub[f"{metric}_mean"], width, yerr=err, capsize=3, label=algo)
        if metric in reference:
            ax.axhline(reference[metric], color="k", ls="--", lw=1, label="A-CMOMMT (same seeds)")
        ax.set_xticks(np.arange(len(variants)))
        ax.set_xticklabels(variants, rotation=20, ha="right", fontsize=8)
        ax.set_ylabel(metric.replace("_", " "))
        ax.grid(alpha=0.3, axis="y")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"Ablation (training scenario, {mode} actions): mean over seeds, bars = 95% intervals", fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)


def ablation_command(args) -> None:
    import pandas as pd
    from tqdm import tqdm

    from uav_marl.bench.harness import EpisodeTask
    from uav_marl.bench.runner import run_tasks
    from uav_marl.bench.stats import summarize
    from uav_marl.bench.store import read_rows
    from uav_marl.learn.train import FINAL_SEED_BASE

    out = Path(args.out)
    params = load_params_file(args.params, args.algos) if args.params else {}
    specs = ablation_specs(args.algos, args.variants, args.seeds, args.timesteps, out, args.eval_every, params,
                           args.eval_episodes)
    todo = [spec for _, spec in specs if not (spec.directory / "final_eval.json").exists()]
    if todo and not args.collect_only:
        print(f"{len(specs) - len(todo)} of {len(specs)} runs finished already; running {len(todo)}")
        with tqdm(total=len(todo), desc="ablation runs", unit="run") as bar:
            for _, result in parallel_map(run_training, todo, args.jobs, scheduler=getattr(args, "scheduler", None)):
                report_run(bar, result)
                bar.update()
    rows = []
    for variant, spec in specs:
        path = spec.directory / "final_eval.json"
        if path.exists():
            for mode, m in json.loads(path.read_text()).items():
                m = {("mean_uav_return" if k == "episode_reward" else k): v for k, v in m.items()}  # 0.1 name
                rows.append({"variant": variant, "algo": spec.algo, "seed": spec.seed, "action_mode": mode, **m})
    if not rows:
        print("no finished run yet")
        return
    finals = pd.DataFrame(rows)
    write_atomic(out / "final_eval.csv", finals.to_csv(index=False, float_format="%.6g", lineterminator="\n"))
    summary = []
    for (variant, algo, mode), g in finals.groupby(["variant", "algo", "action_mode"], sort=False):
        row = {"variant": variant, "algo": algo, "action_mode": mode, "seeds": len(g)}
        for metric in ABLATION_METRICS + ("mean_uav_return",):
            v = g[metric].to_numpy(dtype=float)
            lo, hi = stratified_interval([v[k:k + 1] for k in range(len(v))])
            row.update({f"{metric}_mean": v.mean(), f"{metric}_ci_low": lo, f"{metric}_ci_high": hi})
        summary.append(row)
    summary = pd.DataFrame(summary)
    write_atomic(out / "summary.csv", summary.to_csv(index=False, float_format="%.6g", lineterminator="\n"))
    # A-CMOMMT on the same final-evaluation seeds, for reference.
    tasks = [EpisodeTask("acmommt", "train", 5, FINAL_SEED_BASE + k) for k in range(10)]
    run_tasks(tasks, out / "reference.csv", jobs=1, desc="A-CMOMMT reference")
    ref = summarize(read_rows(out / "reference.csv"))
    reference = {m: float(ref[f"{m}_mean"].iloc[0]) for m in ("observation_rate", "exploration_rate")}
    for mode in dict.fromkeys(summary.action_mode):
        plot_ablation(summary, reference, out / f"ablation_{mode}.png", mode)
    cols = ["variant", "algo", "action_mode", "seeds", "observation_rate_mean", "exploration_rate_mean",
            "uavs_per_observed_target_mean"]
    print(summary[cols].to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    print(f"A-CMOMMT on the same seeds: {reference}; wrote {out / 'summary.csv'} and plots")
