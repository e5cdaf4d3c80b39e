"""Fig. 5 (the team's maps at two steps of one episode) and Fig. 6 (the metrics against the sensing
radius, with and without communication): ``uav-marl experiment fig5 / fig6``."""

from __future__ import annotations

import json
from pathlib import Path

from uav_marl.bench.plots import save_figure
from uav_marl.bench.store import write_atomic
from uav_marl.methods import registry

# ---------------------------------------------------------------------------------- Fig. 5
FIG5_STEPS = (30, 180)


def fig5_snapshots(method: str, seed: int, model: str | None = None, action_mode: str | None = None,
                   steps: tuple[int, ...] = FIG5_STEPS) -> tuple[dict, dict]:
    """One episode of ``method`` on the training scenario: the team's maps and the true positions at
    each step of ``steps`` (through the harness's rollout), and the episode's result row."""
    from uav_marl.bench.harness import EpisodeTask, cached_predictor, default_models
    from uav_marl.sim.config import get_scenario
    from uav_marl.sim.render import team_maps
    from uav_marl.sim.rollout import run_episodes

    if model is None and registry.get(method).learned and default_models(method):
        model = str(default_models(method)[0])  # the first shipped seed, recorded in fig5.json
    task = EpisodeTask(method, "train", get_scenario("train").n_uavs, seed, model=model, action_mode=action_mode)
    shots: dict[int, dict] = {}

    def grab(_, world):
        if world.t in steps:
            prob, status = team_maps(world)
            shots[world.t] = {"probability": prob, "search_status": status, "uavs": world.uav_positions.copy(),
                              "targets": world.target_cells.copy(), **world.metrics()}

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


def fig5_command(args) -> None:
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
    from uav_marl.bench.commands import method_tasks
    from uav_marl.sim.config import get_scenario

    n = get_scenario("train").n_uavs
    return [t for m in methods for r in radii for comm in FIG6_COMM.values()
            for t in method_tasks(m, "train", [n], episodes, seed, action_modes=action_modes,
                                  overrides={"sensing_radius": float(r), "comm_radius": comm})]


def plot_fig6(summary, path: Path) -> Path:
    """Reward, observation rate and exploration rate against R_s, Com (solid) and NoCom (dashed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from uav_marl.bench.plots import method_label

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


def fig6_command(args) -> None:
    from uav_marl.bench.commands import check_episode_flags
    from uav_marl.bench.harness import available_methods
    from uav_marl.bench.runner import run_tasks
    from uav_marl.bench.stats import summarize
    from uav_marl.bench.store import read_rows, rows_of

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
