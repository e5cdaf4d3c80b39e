"""Paper experiments built from training runs: ``uav-marl experiment convergence`` (Fig. 4).

Each (algorithm, seed) is one resumable training run (``uav_marl.learning.train``); runs go to
worker processes (``--jobs``, one torch and one BLAS thread each, the most expensive first) and a
rerun skips finished runs and continues interrupted ones from their last checkpoint. The tables and
panels are computed from the runs' learning curves and final evaluations, and written atomically.
``--ship`` copies every finished run's policy to ``results/models/<algo>/seed_<k>``.
"""

from __future__ import annotations

import json
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from uav_marl import registry
from uav_marl.evaluation import load_params_file, stratified_interval, write_atomic
from uav_marl.learning import RunSpec, check_train_params, ship_run, train
from uav_marl.rollout import ACTION_MODES
from uav_marl.threads import worker_initializer

CURVE_METRICS = (("episode_reward", "episode reward per UAV"), ("observation_rate", "average observation rate"),
                 ("exploration_rate", "average exploration rate"))


def _run(spec: RunSpec) -> dict[str, Any]:
    start = time.perf_counter()
    final = train(spec, resume=True, progress=False, threads=1)
    return {"algo": spec.algo, "seed": spec.seed, "seconds": time.perf_counter() - start, "final": final}


def collect_curves(specs: list[RunSpec]):
    import pandas as pd

    frames = []
    for spec in specs:
        path = spec.directory / "learning_curve.csv"
        if path.exists() and path.stat().st_size:
            df = pd.read_csv(path)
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
                rows.append({"algo": spec.algo, "seed": spec.seed, "action_mode": mode, **metrics})
    return pd.DataFrame(rows)


def summarize_finals(finals):
    """Per (algo, action mode): mean over seeds and a 95% bootstrap interval over seeds."""
    import numpy as np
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


def plot_fig4(curves, path: Path) -> Path:
    """One row of panels per curve source: the training rollouts (what the paper plotted, we
    think) and the periodic evaluation in each action mode; mean and one std over seeds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sources = [("rollout", "sample", "training rollouts (sampled)")]
    sources += [("eval", m, f"evaluation, {m} actions") for m in ACTION_MODES
                if ((curves["source"] == "eval") & (curves["action_mode"] == m)).any()]
    fig, axes = plt.subplots(len(sources), 3, figsize=(13, 3.2 * len(sources)), squeeze=False)
    algos = [a for a in registry.names("learned") if a in set(curves["algo"])]
    handles: dict[str, Any] = {}
    for r, (source, mode, title) in enumerate(sources):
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
            ax.set_title(title, fontsize=9)
            ax.set_xlabel("environment steps")
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
    fig.legend(list(handles.values()), list(handles), loc="upper center", ncol=max(len(handles), 1), fontsize=8,
               frameon=False, bbox_to_anchor=(0.5, 0.985))
    fig.suptitle("Fig. 4 (training scenario): mean and one standard deviation over seeds", fontsize=10, y=0.999)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    tmp.replace(path)
    return path


def _report(bar, r: dict[str, Any]) -> None:
    parts = [f"{mode} {m['observation_rate']:.3f}/{m['exploration_rate']:.3f}" for mode, m in r["final"].items()]
    bar.write(f"{r['algo']} seed {r['seed']}: {r['seconds']:.0f} s; observation/exploration rate " + ", ".join(parts))


def _convergence(args) -> None:
    from tqdm import tqdm

    from uav_marl.errors import UsageError

    if args.jobs < 1 or args.timesteps < 1 or not args.seeds or min(args.seeds) < 0:
        raise UsageError("--jobs and --timesteps must be >= 1 and --seeds non-negative integers")
    params = load_params_file(args.params, args.algos) if args.params else {}
    for algo in args.algos:
        check_train_params(algo, params.get(algo, {}))
    out = Path(args.out)
    runs_dir = out / "runs"
    algos = sorted(dict.fromkeys(args.algos), key=lambda a: -registry.get(a).cost)  # longest first
    specs = [RunSpec(a, "train", s, args.timesteps, str(runs_dir), params=dict(params.get(a, {})),
                     eval_every=args.eval_every, eval_episodes=args.eval_episodes, checkpoint_every=args.eval_every)
             for a in algos for s in args.seeds]
    todo = [s for s in specs if not (s.directory / "final_eval.json").exists()]
    start = time.perf_counter()
    if todo:
        print(f"{len(specs) - len(todo)} of {len(specs)} runs finished already; running {len(todo)} "
              f"with {args.jobs} jobs")
        with tqdm(total=len(todo), desc="convergence runs", unit="run") as bar:
            if args.jobs == 1:
                for spec in todo:
                    _report(bar, _run(spec))
                    bar.update()
            else:
                with ProcessPoolExecutor(max_workers=args.jobs, initializer=worker_initializer) as pool:
                    futures = [pool.submit(_run, spec) for spec in todo]
                    for f in as_completed(futures):
                        _report(bar, f.result())
                        bar.update()
        elapsed = time.perf_counter() - start
        write_atomic(out / "timing.json", json.dumps(
            {"runs": len(todo), "jobs": args.jobs, "wall_seconds": elapsed, "timesteps_env": args.timesteps}, indent=2))
    curves = collect_curves(specs)
    finals = collect_finals(specs)
    if finals.empty:
        print("no finished run yet")
        return
    write_atomic(out / "curves.csv", curves.to_csv(index=False, float_format="%.6g", lineterminator="\n"))
    write_atomic(out / "final_eval.csv", finals.to_csv(index=False, float_format="%.6g", lineterminator="\n"))
    summary = summarize_finals(finals)
    write_atomic(out / "summary.csv", summary.to_csv(index=False, float_format="%.6g", lineterminator="\n"))
    plot = plot_fig4(curves, out / "fig4.png")
    cols = ["algo", "action_mode", "seeds", "episode_reward_mean", "observation_rate_mean", "exploration_rate_mean"]
    print(summary[cols].to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    print(f"wrote {out / 'curves.csv'}, {out / 'final_eval.csv'}, {out / 'summary.csv'}, {plot}")
    if args.ship:
        for spec in specs:
            if (spec.directory / "final_eval.json").exists():
                ship_run(spec.directory, spec.algo, spec.seed)
        print("shipped the finished runs' policies to results/models/")


def add_commands(sub) -> None:
    e = sub.add_parser("experiment", help="paper experiments (convergence = Fig. 4)")
    esub = e.add_subparsers(dest="experiment", required=True)
    c = esub.add_parser("convergence", help="Fig. 4: the learned methods x seeds on the training scenario",
                        description="Fig. 4: train each learned method on several seeds, collect the curves.",
                        epilog="example: uav-marl experiment convergence --jobs 2 --ship")
    learned = registry.names("learned")
    c.add_argument("--algos", nargs="+", default=list(learned), choices=learned)
    c.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    c.add_argument("--timesteps", type=int, default=100_000, help="environment steps per run")
    c.add_argument("--eval-every", type=int, default=10_000, help="environment steps between evaluations")
    c.add_argument("--eval-episodes", type=int, default=5)
    c.add_argument("--jobs", type=int, default=2)
    c.add_argument("--params", default=None, help="JSON file {algo: {TrainParams field: value}}")
    c.add_argument("--out", default="runs/convergence", help="the committed results: results/convergence")
    c.add_argument("--ship", action="store_true", help="copy the finished policies to results/models/")
    c.set_defaults(func=_convergence)
