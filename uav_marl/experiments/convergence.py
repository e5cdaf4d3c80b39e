"""Paper experiments built from training runs: ``uav-marl experiment convergence`` (Fig. 4).

Each (algorithm, seed) is one resumable training run (``uav_marl.learn.train.train``); runs go to
worker processes (``--jobs``, one torch and one BLAS thread each, the most expensive first) and a
rerun skips finished runs and continues interrupted ones from their last checkpoint. The tables and
panels are computed from the runs' learning curves and final evaluations, and written atomically.
``--ship`` copies every finished run's policy to ``results/models/<algo>/seed_<k>``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from uav_marl.bench.commands import load_params_file
from uav_marl.bench.plots import save_figure
from uav_marl.bench.runner import parallel_map
from uav_marl.bench.stats import stratified_interval
from uav_marl.bench.store import write_atomic
from uav_marl.learn.train import RunSpec, check_train_params, ship_run, train
from uav_marl.methods import registry
from uav_marl.sim.rollout import ACTION_MODES

CURVE_METRICS = (("mean_uav_return", "episode reward per UAV"), ("observation_rate", "average observation rate"),
                 ("exploration_rate", "average exploration rate"))


def run_training(spec: RunSpec) -> dict[str, Any]:
    start = time.perf_counter()
    final = train(spec, resume=True, progress=False, threads=1)
    return {"algo": spec.algo, "seed": spec.seed, "seconds": time.perf_counter() - start, "final": final}


def collect_curves(specs: list[RunSpec]):
    import pandas as pd

    frames = []
    for spec in specs:
        path = spec.directory / "learning_curve.csv"
        if path.exists() and path.stat().st_size:
            df = pd.read_csv(path).rename(columns={"episode_reward": "mean_uav_return"})  # 0.1 name
            df.insert(0, "seed", spec.seed)
            df.insert(0, "algo", spec.algo)
            frames.append(df)
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def collect_finals(specs: list[RunSpec]):
    """Final evaluations of the finished runs, one row per (algo, seed, action mode)."""
    import pandas as pd

    rows = []
    for spec in specs:
        path = spec.directory / "final_eval.json"
        if not path.exists():
            continue
        final = json.loads(path.read_text())
        for mode, metrics in final.items():
            if isinstance(metrics, dict):
                metrics = {("mean_uav_return" if k == "episode_reward" else k): v for k, v in metrics.items()}
                rows.append({"algo": spec.algo, "seed": spec.seed, "action_mode": mode, **metrics})
    return pd.DataFrame(rows)


def summarize_finals(finals):
    """Per (algo, action mode): mean over seeds and a 95% bootstrap interval over seeds."""
    import pandas as pd

    out = []
    for (algo, mode), g in finals.groupby(["algo", "action_mode"], sort=False):
        row = {"algo": algo, "action_mode": mode, "seeds": len(g)}
        for metric, _ in CURVE_METRICS + (("colocated_fraction", ""), ("distinct_cells", ""),
                                          ("uavs_per_observed_target", "")):
            if metric not in g:
                continue
            values = g[metric].to_numpy(dtype=np.float64)
            lo, hi = stratified_interval([values[k:k + 1] for k in range(len(values))])
            row.update({f"{metric}_mean": values.mean(), f"{metric}_ci_low": lo, f"{metric}_ci_high": hi})
        out.append(row)
    return pd.DataFrame(out)


FIG4_TITLE = "Fig. 4 (training scenario): mean and one standard deviation over seeds"


def plot_fig4(curves, path: Path, title: str = FIG4_TITLE) -> Path:
    """One row of panels per curve source: the training rollouts (what the paper plotted, we
    think) and the periodic evaluation in each action mode; mean and one std over seeds. Runs that
    start from a teacher (``source == "teacher"``) get the teacher on the same evaluation seeds and
    reward as a dashed line in every panel."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sources = [("rollout", "sample", "training rollouts (sampled)")]
    sources += [("eval", m, f"evaluation, {m} actions") for m in ACTION_MODES
                if ((curves["source"] == "eval") & (curves["action_mode"] == m)).any()]
    fig, axes = plt.subplots(len(sources), 3, figsize=(13, 3.2 * len(sources)), squeeze=False)
    algos = [a for a in registry.names("learned") if a in set(curves["algo"])]
    handles: dict[str, Any] = {}
    for r, (source, mode, panel) in enumerate(sources):
        rows = curves[(curves["source"] == source) & (curves["action_mode"] == mode)]
        for c, (metric, label) in enumerate(CURVE_METRICS):
            ax = axes[r, c]
            for algo in algos:
                sub = rows[rows["algo"] == algo]
                if sub.empty:
                    continue
                g = sub.groupby("env_steps")[metric]
                mean, std = g.mean(), g.std(ddof=0).fillna(0.0)
                (line,) = ax.plot(mean.index, mean.values, color=f"C{algos.index(algo)}")
                ax.fill_between(mean.index, (mean - std).values, (mean + std).values, alpha=0.2,
                                color=line.get_color())
                handles.setdefault(f"{algo} ({sub.seed.nunique()} seeds)", line)
            for k, (teacher, t_rows) in enumerate(curves[curves["source"] == "teacher"].groupby("algo", sort=False)):
                line = ax.axhline(t_rows[metric].mean(), color=f"C{algos.index(teacher) if teacher in algos else k}",
                                  linestyle="--", linewidth=1)
                handles.setdefault(f"teacher of {teacher} (evaluation seeds)", line)
            ax.set_title(panel, fontsize=9)
            ax.set_xlabel("environment steps")
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
    ncol = min(max(len(handles), 1), 4)
    rows = -(-len(handles) // ncol)
    top = 1 - (0.35 + 0.2 * rows) / fig.get_figheight()  # room for the title and the legend's rows
    fig.legend(list(handles.values()), list(handles), loc="upper center", ncol=ncol, fontsize=8,
               frameon=False, bbox_to_anchor=(0.5, 1 - 0.3 / fig.get_figheight()))
    fig.suptitle(title, fontsize=10, y=0.999)
    fig.tight_layout(rect=(0, 0, 1, top))
    return save_figure(fig, path)


def report_run(bar, r: dict[str, Any]) -> None:
    parts = [f"{mode} {m['observation_rate']:.3f}/{m['exploration_rate']:.3f}" for mode, m in r["final"].items()]
    bar.write(f"{r['algo']} seed {r['seed']}: {r['seconds']:.0f} s; observation/exploration rate " + ", ".join(parts))


def convergence_command(args) -> None:
    from tqdm import tqdm

    from uav_marl.common.errors import UsageError

    if args.jobs < 1 or not args.seeds or min(args.seeds) < 0:
        raise UsageError("--jobs must be >= 1 and --seeds non-negative integers")
    if args.keep_checkpoints is not None and args.keep_checkpoints < 1:
        raise UsageError(f"--keep-checkpoints must be >= 1, got {args.keep_checkpoints}")
    params = load_params_file(args.params, args.algos) if args.params else {}
    budgets = {}
    for algo in args.algos:
        p = check_train_params(algo, params.get(algo, {}))
        default = registry.get(algo).timesteps
        budgets[algo] = args.timesteps if args.timesteps is not None else (100_000 if default is None else default)
        if budgets[algo] < (0 if p.teacher is not None else 1):
            raise UsageError(f"--timesteps must be >= 1 (0 = imitation only, for a method with a teacher); "
                             f"got {budgets[algo]} for {algo}")
    out = Path(args.out)
    runs_dir = out / "runs"
    algos = sorted(dict.fromkeys(args.algos), key=lambda a: -registry.get(a).cost)  # longest first
    specs = [RunSpec(a, "train", s, budgets[a], str(runs_dir), params=dict(params.get(a, {})),
                     eval_every=args.eval_every, eval_episodes=args.eval_episodes, checkpoint_every=args.eval_every,
                     keep_checkpoints=args.keep_checkpoints)
             for a in algos for s in args.seeds]
    todo = [s for s in specs if not (s.directory / "final_eval.json").exists()]
    start = time.perf_counter()
    if todo:
        print(f"{len(specs) - len(todo)} of {len(specs)} runs finished already; running {len(todo)} "
              f"with {args.jobs} jobs")
        with tqdm(total=len(todo), desc="convergence runs", unit="run") as bar:
            for _, result in parallel_map(run_training, todo, args.jobs, scheduler=getattr(args, "scheduler", None)):
                report_run(bar, result)
                bar.update()
        elapsed = time.perf_counter() - start
        write_atomic(out / "timing.json", json.dumps(
            {"runs": len(todo), "jobs": args.jobs, "wall_seconds": elapsed, "timesteps_env": budgets}, indent=2))
    curves = collect_curves(specs)
    finals = collect_finals(specs)
    if finals.empty:
        print("no finished run yet")
        return
    write_atomic(out / "curves.csv", curves.to_csv(index=False, float_format="%.6g", lineterminator="\n"))
    write_atomic(out / "final_eval.csv", finals.to_csv(index=False, float_format="%.6g", lineterminator="\n"))
    summary = summarize_finals(finals)
    write_atomic(out / "summary.csv", summary.to_csv(index=False, float_format="%.6g", lineterminator="\n"))
    plot = plot_fig4(curves, out / "fig4.png", title=args.title)
    cols = ["algo", "action_mode", "seeds", "mean_uav_return_mean", "observation_rate_mean", "exploration_rate_mean"]
    print(summary[cols].to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    print(f"wrote {out / 'curves.csv'}, {out / 'final_eval.csv'}, {out / 'summary.csv'}, {plot}")
    if args.ship:
        for spec in specs:
            if (spec.directory / "final_eval.json").exists():
                ship_run(spec.directory, spec.algo, spec.seed)
        print("shipped the finished runs' policies to results/models/")
