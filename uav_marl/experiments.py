"""Paper experiments built from training runs: ``uav-marl experiment convergence`` (Fig. 4).

Each (algorithm, seed) is one resumable training run (``uav_marl.learning.train``); runs go to
worker processes (``--jobs``, one torch thread each) and a rerun skips finished runs and continues
interrupted ones from their last checkpoint. The tables and panels are computed from the runs'
learning curves and final evaluations, and written atomically.
"""

from __future__ import annotations

import json
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any


from uav_marl.errors import UsageError
from uav_marl.learning import ALGORITHMS, RunSpec, check_train_params, train

#: Longest first, so that two workers finish together.
ORDER = ("rmappo", "mappo", "rippo", "ippo")


def _run(spec: RunSpec) -> dict[str, Any]:
    start = time.perf_counter()
    final = train(spec, resume=True, progress=False, threads=1)
    return {"algo": spec.algo, "seed": spec.seed, "seconds": time.perf_counter() - start, **final}


def collect_curves(specs: list[RunSpec]):
    import pandas as pd

    frames = []
    for spec in specs:
        path = spec.directory / "learning_curve.csv"
        if path.exists():
            df = pd.read_csv(path)
            df.insert(0, "seed", spec.seed)
            df.insert(0, "algo", spec.algo)
            frames.append(df)
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def collect_finals(specs: list[RunSpec]):
    """Final evaluations of the finished runs (adding the sampled-action one where a run predates it)."""
    import pandas as pd

    from uav_marl.evaluation import write_atomic
    from uav_marl.learning import ModelPredictor, final_evaluation

    rows = []
    for spec in specs:
        path = spec.directory / "final_eval.json"
        if not path.exists():
            continue
        final = json.loads(path.read_text())
        if "stochastic_observation_rate" not in final:
            model = ModelPredictor.load(spec.directory / "model.zip", spec.algo).model
            final = final_evaluation(model, spec.algo, spec.config(), spec.final_eval_episodes)
            write_atomic(path, json.dumps(final, indent=2))
        rows.append({"algo": spec.algo, "seed": spec.seed, **final})
    return pd.DataFrame(rows)


def plot_fig4(curves, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [("episode_reward", "episode reward per UAV"), ("observation_rate", "average observation rate"),
              ("exploration_rate", "average exploration rate")]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    for ax, (metric, label) in zip(axes, panels):
        for algo in ALGORITHMS:
            sub = curves[curves["algo"] == algo]
            if sub.empty:
                continue
            g = sub.groupby("env_steps")[metric]
            mean, std = g.mean(), g.std(ddof=0).fillna(0.0)
            ax.plot(mean.index, mean.values, label=f"{algo} ({sub.seed.nunique()} seeds)")
            ax.fill_between(mean.index, (mean - std).values, (mean + std).values, alpha=0.2)
        ax.set_xlabel("environment steps")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)
    return path


def _convergence(args) -> None:
    from tqdm import tqdm

    from uav_marl.evaluation import write_atomic

    for algo in args.algos:
        if algo not in ALGORITHMS:
            raise UsageError(f"unknown algorithm {algo!r}; choose from {', '.join(ALGORITHMS)}")
    if args.jobs < 1 or args.timesteps < 1 or not args.seeds:
        raise UsageError("--jobs and --timesteps must be >= 1 and --seeds non-empty")
    from uav_marl.evaluation import load_params_file

    params = load_params_file(args.params, args.algos) if args.params else {}
    for algo in args.algos:
        check_train_params(algo, params.get(algo, {}))
    out = Path(args.out)
    runs_dir = out / "runs"
    algos = sorted(args.algos, key=ORDER.index)
    specs = [RunSpec(a, "train", s, args.timesteps, str(runs_dir), params=dict(params.get(a, {})),
                     eval_every=args.eval_every, eval_episodes=args.eval_episodes, checkpoint_every=args.eval_every)
             for a in algos for s in args.seeds]
    todo = [s for s in specs if not (s.directory / "model.zip").exists()]
    start = time.perf_counter()
    if todo:
        print(f"{len(specs) - len(todo)} of {len(specs)} runs finished already; running {len(todo)} "
              f"with {args.jobs} jobs")
        with tqdm(total=len(todo), desc="convergence runs", unit="run") as bar:
            if args.jobs == 1:
                for spec in todo:
                    r = _run(spec)
                    bar.write(f"{r['algo']} seed {r['seed']}: {r['seconds']:.0f} s, observation rate "
                              f"{r['observation_rate']:.3f}, exploration rate {r['exploration_rate']:.3f}")
                    bar.update()
            else:
                with ProcessPoolExecutor(max_workers=args.jobs) as pool:
                    futures = [pool.submit(_run, spec) for spec in todo]
                    for f in as_completed(futures):
                        r = f.result()
                        bar.write(f"{r['algo']} seed {r['seed']}: {r['seconds']:.0f} s, observation rate "
                                  f"{r['observation_rate']:.3f}, exploration rate {r['exploration_rate']:.3f}")
                        bar.update()
        elapsed = time.perf_counter() - start
        write_atomic(out / "timing.json", json.dumps(
            {"runs": len(todo), "jobs": args.jobs, "wall_seconds": elapsed, "timesteps_env": args.timesteps}, indent=2))
    curves = collect_curves(specs)
    finals = collect_finals(specs)
    write_atomic(out / "curves.csv", curves.to_csv(index=False, float_format="%.6g"))
    write_atomic(out / "final_eval.csv", finals.to_csv(index=False, float_format="%.6g"))
    metrics = ["episode_reward", "observation_rate", "exploration_rate"]
    summary = finals.groupby("algo")[metrics + [f"stochastic_{m}" for m in metrics]].agg(["mean", "std", "count"])
    summary.columns = [f"{m}_{s}" for m, s in summary.columns]
    write_atomic(out / "summary.csv", summary.reset_index().to_csv(index=False, float_format="%.6g"))
    plot = plot_fig4(curves, out / "fig4.png")
    print(summary.to_string(float_format=lambda v: f"{v:.3f}"))
    print(f"wrote {out / 'curves.csv'}, {out / 'final_eval.csv'}, {out / 'summary.csv'}, {plot}")


def add_commands(sub) -> None:
    e = sub.add_parser("experiment", help="paper experiments (convergence = Fig. 4)")
    esub = e.add_subparsers(dest="experiment", required=True)
    c = esub.add_parser("convergence", help="Fig. 4: four algorithms x seeds on the training scenario")
    c.add_argument("--algos", nargs="+", default=list(ALGORITHMS))
    c.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    c.add_argument("--timesteps", type=int, default=100_000, help="environment steps per run")
    c.add_argument("--eval-every", type=int, default=10_000, help="environment steps between evaluations")
    c.add_argument("--eval-episodes", type=int, default=5)
    c.add_argument("--jobs", type=int, default=2)
    c.add_argument("--params", default=None, help="JSON file {algo: {TrainParams field: value}}")
    c.add_argument("--out", default="results/convergence")
    c.set_defaults(func=_convergence)
