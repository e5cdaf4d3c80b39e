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
from pathlib import Path
from typing import Any

import numpy as np

from uav_marl import registry
from uav_marl.evaluation import (
    add_scheduler_flag,
    load_params_file,
    parallel_map,
    save_figure,
    stratified_interval,
    write_atomic,
)
from uav_marl.learning import RunSpec, check_train_params, ship_run, train
from uav_marl.rollout import ACTION_MODES

CURVE_METRICS = (("mean_uav_return", "episode reward per UAV"), ("observation_rate", "average observation rate"),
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
    fig.legend(list(handles.values()), list(handles), loc="upper center", ncol=max(len(handles), 1), fontsize=8,
               frameon=False, bbox_to_anchor=(0.5, 0.985))
    fig.suptitle(title, fontsize=10, y=0.999)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    return save_figure(fig, path)


def _report(bar, r: dict[str, Any]) -> None:
    parts = [f"{mode} {m['observation_rate']:.3f}/{m['exploration_rate']:.3f}" for mode, m in r["final"].items()]
    bar.write(f"{r['algo']} seed {r['seed']}: {r['seconds']:.0f} s; observation/exploration rate " + ", ".join(parts))


def _convergence(args) -> None:
    from tqdm import tqdm

    from uav_marl.errors import UsageError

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
            for _, result in parallel_map(_run, todo, args.jobs, scheduler=getattr(args, "scheduler", None)):
                _report(bar, result)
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


# ---------------------------------------------------------------------------------- Fig. 5
FIG5_STEPS = (30, 180)


def fig5_snapshots(method: str, seed: int, model: str | None = None, action_mode: str | None = None,
                   steps: tuple[int, ...] = FIG5_STEPS) -> tuple[dict, dict]:
    """One episode of ``method`` on the training scenario: the team's maps and the true positions at
    each step of ``steps`` (through the harness's rollout), and the episode's result row."""
    from uav_marl.config import get_scenario
    from uav_marl.evaluation import EpisodeTask, cached_predictor, default_models
    from uav_marl.render import team_maps
    from uav_marl.rollout import run_episodes

    if model is None and registry.get(method).learned and default_models(method):
        model = str(default_models(method)[0])  # the first shipped seed, recorded in fig5.json
    task = EpisodeTask(method, "train", get_scenario("train").n_uavs, seed, model=model, action_mode=action_mode)
    shots: dict[int, dict] = {}

    def grab(_, env):
        if env.t in steps:
            prob, status = team_maps(env.world)
            shots[env.t] = {"probability": prob, "search_status": status, "uavs": env.world.uav_positions.copy(),
                            "targets": env.world.target_cells.copy(), **env.metrics()}

    (result,) = run_episodes(cached_predictor(method, None, model), task.config(), [seed], method=method,
                             action_mode=task.mode, on_step=grab)
    return shots, {**result, "method": method, "seed": seed, "action_mode": task.mode, "run": task.identity[1]}


def plot_fig5(shots: dict, info: dict, path: Path) -> Path:
    """The paper's Fig. 5 layout: rows t = 30 and t = 180, columns the team's target-probability map
    and search-status map, UAVs and targets marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    steps = sorted(shots)
    fig, axes = plt.subplots(len(steps), 2, figsize=(10.4, 4.6 * len(steps)), squeeze=False)
    for r, t in enumerate(steps):
        shot = shots[t]
        for c, (key, title, cmap) in enumerate((("probability", "target probability P", "viridis"),
                                                ("search_status", "search status E / t", "magma"))):
            ax = axes[r, c]
            w, h = shot[key].shape
            img = ax.imshow(shot[key].T, origin="lower", extent=(-0.5, w - 0.5, -0.5, h - 0.5), vmin=0, vmax=1,
                            cmap=cmap)
            fig.colorbar(img, ax=ax, fraction=0.046, pad=0.03)
            ax.plot(shot["uavs"][:, 0], shot["uavs"][:, 1], "w^", ms=9, mec="k")
            ax.plot(shot["targets"][:, 0], shot["targets"][:, 1], "rx", ms=9, mew=2.5)
            ax.set_title(f"t = {t}: {title}", fontsize=10)
            ax.set_xlabel("x (cells)")
            ax.set_ylabel("y (cells)")
    handles = [Line2D([], [], marker="^", color="w", mec="k", ls="", ms=9, label="UAV"),
               Line2D([], [], marker="x", color="r", mew=2.5, ls="", ms=9, label="target (true cell)")]
    fig.legend(handles=handles, loc="lower center", ncol=2, frameon=False, fontsize=9)
    fig.suptitle(f"Fig. 5: {info['method']} ({info['run']}, {info['action_mode']} actions), training scenario, "
                 f"episode seed {info['seed']}: team view of the fused maps", fontsize=10)
    fig.tight_layout(rect=(0, 0.04, 1, 0.97))
    return save_figure(fig, path)


def _fig5(args) -> None:
    shots, info = fig5_snapshots(args.method, args.seed, args.model, args.action_mode)
    out = Path(args.out)
    plot = plot_fig5(shots, info, out / "fig5.png")
    meta = {k: info[k] for k in ("method", "run", "seed", "action_mode", "observation_rate", "exploration_rate")}
    meta["snapshots"] = {t: {k: shots[t][k] for k in ("observation_rate", "exploration_rate")} for t in shots}
    write_atomic(out / "fig5.json", json.dumps(meta, indent=2) + "\n")
    print(f"wrote {plot} and {out / 'fig5.json'} ({info['method']} {info['run']}, seed {args.seed})")


# ---------------------------------------------------------------------------------- Fig. 6
FIG6_RADII = (1, 2, 3, 4, 5)
FIG6_COMM = {"Com": 6.0, "NoCom": 0.0}


def fig6_tasks(methods, radii, episodes: int, seed: int, action_modes):
    from uav_marl.config import get_scenario
    from uav_marl.evaluation import method_tasks

    n = get_scenario("train").n_uavs
    return [t for m in methods for r in radii for comm in FIG6_COMM.values()
            for t in method_tasks(m, "train", [n], episodes, seed, action_modes=action_modes,
                                  overrides={"sensing_radius": float(r), "comm_radius": comm})]


def plot_fig6(summary, path: Path) -> Path:
    """Reward, observation rate and exploration rate against R_s, Com (solid) and NoCom (dashed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from uav_marl.evaluation import method_label

    panels = (("mean_uav_return", "episode reward per UAV"), ("observation_rate", "average observation rate"),
              ("exploration_rate", "average exploration rate"))
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.4))
    labels = list(dict.fromkeys(method_label(m, p, a) for m, p, a in
                                zip(summary.method, summary.params, summary.action_mode)))
    handles = {}
    for ax, (metric, ylabel) in zip(axes, panels):
        for (method, params, mode, comm), g in summary.groupby(["method", "params", "action_mode", "comm_radius"]):
            label = method_label(method, params, mode)
            g = g.sort_values("sensing_radius")
            color = f"C{labels.index(label) % 10}"
            style = "-" if comm > 0 else "--"
            (line,) = ax.plot(g.sensing_radius, g[f"{metric}_mean"], style, marker="o", color=color)
            ax.fill_between(g.sensing_radius, g[f"{metric}_ci_low"], g[f"{metric}_ci_high"], color=color, alpha=0.12)
            handles.setdefault(f"{label}, {'Com' if comm > 0 else 'NoCom'}", line)
        ax.set_xlabel("sensing radius R_s (cells)")
        ax.set_ylabel(ylabel)
        ax.set_xticks(sorted(set(summary.sensing_radius)))
        ax.grid(alpha=0.3)
    # Below the panels, in columns, with long handles so that solid (Com) and dashed (NoCom) differ.
    ncol = min(len(handles), 4)
    rows = -(-len(handles) // ncol)
    fig.legend(list(handles.values()), list(handles), loc="lower center", ncol=ncol, fontsize=8, frameon=False,
               handlelength=3.5)
    fig.set_size_inches(15, 4.4 + 0.22 * rows)
    fig.suptitle("Fig. 6: training scenario (20x20, 5 UAVs, 7 targets); solid = Com (R_c = 6), dashed = NoCom "
                 "(R_c = 0); bands = 95% bootstrap intervals", fontsize=10)
    fig.tight_layout(rect=(0, (0.22 * rows + 0.15) / fig.get_figheight(), 1, 0.94))
    return save_figure(fig, path)


def _fig6(args) -> None:
    from uav_marl.evaluation import available_methods, check_episode_flags, read_rows, rows_of, run_tasks, summarize

    check_episode_flags(args.episodes, args.seed, args.jobs)

    methods = args.methods or [m for m in available_methods() if m in ("acmommt", "aco") or registry.get(m).learned]
    out = Path(args.out)
    tasks = fig6_tasks(methods, args.radii, args.episodes, args.seed, args.action_modes)
    run_tasks(tasks, out / "episodes.csv", jobs=args.jobs, desc="fig6", scheduler=getattr(args, "scheduler", None))
    summary = summarize(rows_of(tasks, read_rows(out / "episodes.csv")))
    write_atomic(out / "summary.csv", summary.to_csv(index=False, float_format="%.6g", lineterminator="\n"))
    plot = plot_fig6(summary, out / "fig6.png")
    cols = ["method", "action_mode", "sensing_radius", "comm_radius", "runs", "episodes", "mean_uav_return_mean",
            "observation_rate_mean", "exploration_rate_mean"]
    print(summary[cols].to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    print(f"wrote {out / 'episodes.csv'}, {out / 'summary.csv'}, {plot}")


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


def _ablation(args) -> None:
    import pandas as pd
    from tqdm import tqdm

    from uav_marl.evaluation import EpisodeTask, read_rows, run_tasks, summarize
    from uav_marl.learning import FINAL_SEED_BASE

    out = Path(args.out)
    params = load_params_file(args.params, args.algos) if args.params else {}
    specs = ablation_specs(args.algos, args.variants, args.seeds, args.timesteps, out, args.eval_every, params,
                           args.eval_episodes)
    todo = [spec for _, spec in specs if not (spec.directory / "final_eval.json").exists()]
    if todo and not args.collect_only:
        print(f"{len(specs) - len(todo)} of {len(specs)} runs finished already; running {len(todo)}")
        with tqdm(total=len(todo), desc="ablation runs", unit="run") as bar:
            for _, result in parallel_map(_run, todo, args.jobs, scheduler=getattr(args, "scheduler", None)):
                _report(bar, result)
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


# ---------------------------------------------------------------------------------- the whole paper
PAPER_STEPS = ("fig4", "fig5", "fig6", "fig7", "report")


def _paper(args) -> None:
    """Every figure and table of the paper as resumable steps; a summary of what ran."""
    import argparse
    import shutil

    from uav_marl.evaluation import DEFAULT_ACTION_MODE, SEED_BASE, _benchmark
    from uav_marl.paths import results_dir
    from uav_marl.report import write_report

    out = Path(args.out or ("runs/paper-quick" if args.quick else "runs/paper-all"))
    force = set(args.force or ())
    quick = args.quick
    committed = results_dir() / "convergence"

    def fig4() -> None:
        if args.train:
            paper_algos = list(registry.names("learned", variants=False))
            ns = argparse.Namespace(algos=paper_algos if not quick else ["ippo", "mappo"],
                                    seeds=[0, 1, 2, 3, 4] if not quick else [0],
                                    timesteps=100_000 if not quick else 3_200,
                                    eval_every=10_000 if not quick else 1_600,
                                    eval_episodes=5 if not quick else 2, jobs=args.jobs, params=None,
                                    out=str(out / "convergence"), ship=not quick, scheduler=args.scheduler,
                                    keep_checkpoints=None, title=FIG4_TITLE)
            _convergence(ns)
        else:  # the committed runs of the shipped models
            if not (committed / "summary.csv").exists():
                raise ValueError(f"no committed convergence results in {committed}; pass --train")
            (out / "convergence").mkdir(parents=True, exist_ok=True)
            for name in ("curves.csv", "final_eval.csv", "summary.csv", "fig4.png"):
                if (committed / name).exists():
                    shutil.copyfile(committed / name, out / "convergence" / name)

    def fig5() -> None:
        _fig5(argparse.Namespace(method="mappo", model=None, action_mode=None, seed=SEED_BASE, out=str(out / "paper")))

    def fig6() -> None:
        _fig6(argparse.Namespace(methods=None, radii=[1, 3, 5] if quick else list(FIG6_RADII),
                                 episodes=2 if quick else 10, seed=SEED_BASE, action_modes=[DEFAULT_ACTION_MODE],
                                 jobs=args.jobs, out=str(out / "paper" / "fig6"), scheduler=args.scheduler))

    def fig7() -> None:
        _benchmark(argparse.Namespace(quick=quick, methods=None, scales=["20x20", "30x30", "40x40"], uavs=None,
                                      episodes=None, seed=SEED_BASE, jobs=args.jobs, params=None,
                                      action_modes=[DEFAULT_ACTION_MODE], device="cpu",
                                      out_dir=str(out / "benchmark"), scheduler=args.scheduler))

    def report() -> None:
        write_report(out)

    steps = {"fig4": (fig4, out / "convergence" / "summary.csv"), "fig5": (fig5, out / "paper" / "fig5.png"),
             "fig6": (fig6, out / "paper" / "fig6" / "fig6.png"), "fig7": (fig7, out / "benchmark" / "fig7.png"),
             "report": (report, None)}
    done = []
    for name in PAPER_STEPS:
        run, marker = steps[name]
        if marker is not None and marker.exists() and name not in force:
            done.append((name, "already there", 0.0))
            continue
        print(f"== {name}", flush=True)
        start = time.perf_counter()
        run()
        done.append((name, "ran", time.perf_counter() - start))
    print("\n| step | status | seconds |\n|---|---|---|")
    for name, status, seconds in done:
        print(f"| {name} | {status} | {seconds:.0f} |")
    print(f"total {sum(d[2] for d in done):.0f} s; entry point {out / 'README.md'}")


def add_commands(sub) -> None:
    e = sub.add_parser("experiment", help="paper experiments (convergence = Fig. 4)")
    esub = e.add_subparsers(dest="experiment", required=True)
    c = esub.add_parser("convergence", help="Fig. 4: the learned methods x seeds on the training scenario",
                        description="Fig. 4: train each learned method on several seeds, collect the curves.",
                        epilog="example: uav-marl experiment convergence --jobs 2 --ship")
    learned = registry.names("learned")
    c.add_argument("--algos", nargs="+", default=list(registry.names("learned", variants=False)), choices=learned,
                   help="learned methods (default: those that are no variant, the paper's four)")
    c.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4], help="training seeds")
    c.add_argument("--timesteps", type=int, default=None,
                   help="environment steps per run (default: each method's, 100000 for the paper's four)")
    c.add_argument("--eval-every", type=int, default=10_000, help="environment steps between evaluations")
    c.add_argument("--keep-checkpoints", type=int, default=None,
                   help="keep only each run's newest N checkpoints (run folders small enough to commit)")
    c.add_argument("--title", default=FIG4_TITLE, help="the figure's title")
    c.add_argument("--eval-episodes", type=int, default=5, help="episodes per periodic evaluation")
    c.add_argument("--jobs", type=int, default=2, help="worker processes (capped at the cores)")
    c.add_argument("--params", default=None, help="JSON file {algo: {TrainParams field: value}}")
    c.add_argument("--out", default="runs/convergence", help="the committed results: results/convergence")
    c.add_argument("--ship", action="store_true", help="copy the finished policies to results/models/")
    add_scheduler_flag(c)
    c.set_defaults(func=_convergence)

    from uav_marl.evaluation import DEFAULT_ACTION_MODE, SEED_BASE

    f5 = esub.add_parser("fig5", help="Fig. 5: the team's maps at t = 30 and t = 180 of one episode",
                         description="Fig. 5: one episode of a method on the training scenario; the team's "
                                     "probability and search-status maps at t = 30 and t = 180.",
                         epilog="example: uav-marl experiment fig5 --method mappo --out results/paper")
    f5.add_argument("--method", default="mappo", choices=registry.names(), help="method name (uav_marl.registry)")
    f5.add_argument("--model", default=None, help="learned: a policy .json (default: the first shipped seed)")
    f5.add_argument("--action-mode", default=None, choices=ACTION_MODES,
                    help=f"learned (default {DEFAULT_ACTION_MODE})")
    f5.add_argument("--seed", type=int, default=SEED_BASE, help="episode seed")
    f5.add_argument("--out", default="runs/paper", help="output folder")
    f5.set_defaults(func=_fig5)

    f6 = esub.add_parser("fig6", help="Fig. 6: metrics against the sensing radius, with and without communication",
                         description="Fig. 6: every shipped learned method (and A-CMOMMT, ACO) run at sensing radii "
                                     "1-5, communication on (R_c = 6) and off (R_c = 0), on the training scenario.",
                         epilog="example: uav-marl experiment fig6 --episodes 10 --out results/paper/fig6")
    f6.add_argument("--methods", nargs="+", default=None, choices=registry.names(),
                    help="default: every shipped learned method, acmommt and aco")
    f6.add_argument("--radii", type=float, nargs="+", default=list(FIG6_RADII), help="sensing radii R_s")
    f6.add_argument("--episodes", type=int, default=10, help="episodes per point (and per training seed)")
    f6.add_argument("--seed", type=int, default=SEED_BASE, help="first episode seed")
    f6.add_argument("--action-modes", nargs="+", default=[DEFAULT_ACTION_MODE], choices=ACTION_MODES,
                    help="action modes of learned methods")
    f6.add_argument("--jobs", type=int, default=2, help="worker processes (capped at the cores)")
    f6.add_argument("--out", default="runs/paper/fig6", help="output folder")
    add_scheduler_flag(f6)
    f6.set_defaults(func=_fig6)

    pp = esub.add_parser("paper", help="every figure and table of the paper, as resumable steps",
                         description="Fig. 4 (the shipped models' convergence runs, or --train), Fig. 5, Fig. 6, "
                                     "Fig. 7 / Table 4 and the README beside the paper; finished steps are skipped.",
                         epilog="example: uav-marl experiment paper --quick")
    pp.add_argument("--quick", action="store_true", help="a minutes-long miniature")
    pp.add_argument("--train", action="store_true", help="retrain the learned methods (Fig. 4) instead of using "
                    "the committed runs; the full version ships the new models")
    pp.add_argument("--force", nargs="+", choices=PAPER_STEPS, default=None, help="redo these steps")
    pp.add_argument("--jobs", type=int, default=2, help="worker processes (capped at the cores)")
    pp.add_argument("--out", default=None, help="default runs/paper-all (quick: runs/paper-quick)")
    add_scheduler_flag(pp)
    pp.set_defaults(func=_paper)

    ab = esub.add_parser("ablation", help="reward and observation variants (beyond the paper) x seeds",
                         description="Train each learned method under each variant of the reward / observation "
                                     "(ScenarioConfig fields) and compare on fresh seeds; resumable.",
                         epilog="example: uav-marl experiment ablation --algos ippo mappo --jobs 2 "
                                "--out results/ablations")
    ab.add_argument("--algos", nargs="+", default=["ippo", "mappo"], choices=learned, help="learned methods")
    ab.add_argument("--variants", nargs="+", default=list(ABLATION_VARIANTS), choices=list(ABLATION_VARIANTS),
                    help="reward / observation variants")
    ab.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="training seeds")
    ab.add_argument("--timesteps", type=int, default=100_000, help="environment steps per run")
    ab.add_argument("--eval-every", type=int, default=10_000, help="environment steps between evaluations")
    ab.add_argument("--eval-episodes", type=int, default=5, help="episodes per periodic evaluation")
    ab.add_argument("--params", default=None, help="JSON file {algo: {TrainParams field: value}}")
    ab.add_argument("--jobs", type=int, default=2, help="worker processes (capped at the cores)")
    ab.add_argument("--collect-only", action="store_true", help="tables and plots from the finished runs only")
    ab.add_argument("--out", default="runs/ablations", help="the committed results: results/ablations")
    add_scheduler_flag(ab)
    ab.set_defaults(func=_ablation)

    from uav_marl.report import _report

    rp = esub.add_parser("report", help="results/README.md: the paper's figures and tables beside ours",
                         description="Write results/README.md from the committed CSVs (every number generated).",
                         epilog="example: uav-marl experiment report")
    rp.add_argument("--results", default=None, help="the results folder (default: the package's results/)")
    rp.set_defaults(func=_report)
