"""``uav-marl experiment``: the paper's experiments as commands (convergence = Fig. 4, fig5, fig6,
ablation, paper, report), each a module of its own (``uav_marl.experiments.convergence``, ``figures``,
``ablation``); ``experiment paper`` runs them all as resumable steps."""

from __future__ import annotations

import time
from pathlib import Path

from uav_marl.bench.commands import add_scheduler_flag
from uav_marl.experiments.ablation import ABLATION_VARIANTS, ablation_command  # noqa: F401
from uav_marl.experiments.convergence import FIG4_TITLE, convergence_command, plot_fig4  # noqa: F401
from uav_marl.experiments.figures import FIG6_RADII, fig5_command, fig6_command  # noqa: F401
from uav_marl.methods import registry
from uav_marl.sim.rollout import ACTION_MODES

# ---------------------------------------------------------------------------------- the whole paper
PAPER_STEPS = ("fig4", "fig5", "fig6", "fig7", "report")


def paper_fig4(args, out: Path) -> None:
    """``experiment paper``'s Fig. 4: the convergence runs trained anew (``--train``) or the
    committed runs' curves copied."""
    import argparse
    import shutil

    from uav_marl.common.paths import results_dir

    quick, committed = args.quick, results_dir() / "convergence"
    if args.train:
        paper_algos = list(registry.names("learned", variants=False))
        ns = argparse.Namespace(algos=paper_algos if not quick else ["ippo", "mappo"],
                                seeds=[0, 1, 2, 3, 4] if not quick else [0],
                                timesteps=100_000 if not quick else 3_200,
                                eval_every=10_000 if not quick else 1_600,
                                eval_episodes=5 if not quick else 2, jobs=args.jobs, params=None,
                                out=str(out / "convergence"), ship=not quick, scheduler=args.scheduler,
                                keep_checkpoints=None, title=FIG4_TITLE)
        convergence_command(ns)
    else:  # the committed runs of the shipped models
        if not (committed / "summary.csv").exists():
            raise ValueError(f"no committed convergence results in {committed}; pass --train")
        (out / "convergence").mkdir(parents=True, exist_ok=True)
        for name in ("curves.csv", "final_eval.csv", "summary.csv", "fig4.png"):
            if (committed / name).exists():
                shutil.copyfile(committed / name, out / "convergence" / name)


def _paper(args) -> None:
    """Every figure and table of the paper as resumable steps; a summary of what ran."""
    import argparse

    from uav_marl.bench.commands import benchmark_command
    from uav_marl.bench.harness import DEFAULT_ACTION_MODE, SEED_BASE
    from uav_marl.experiments.report import write_report

    out = Path(args.out or ("runs/paper-quick" if args.quick else "runs/paper-all"))
    force = set(args.force or ())
    quick = args.quick

    def fig4() -> None:
        paper_fig4(args, out)

    def fig5() -> None:
        fig5_command(argparse.Namespace(method="mappo", model=None, action_mode=None, seed=SEED_BASE,
                                        out=str(out / "paper")))

    def fig6() -> None:
        fig6_command(argparse.Namespace(methods=None, radii=[1, 3, 5] if quick else list(FIG6_RADII),
                                 episodes=2 if quick else 10, seed=SEED_BASE, action_modes=[DEFAULT_ACTION_MODE],
                                 jobs=args.jobs, out=str(out / "paper" / "fig6"), scheduler=args.scheduler))

    def fig7() -> None:
        benchmark_command(argparse.Namespace(quick=quick, methods=None, scales=["20x20", "30x30", "40x40"], uavs=None,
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
    c.set_defaults(func=convergence_command)

    from uav_marl.bench.harness import DEFAULT_ACTION_MODE, SEED_BASE

    f5 = esub.add_parser("fig5", help="Fig. 5: the team's maps at t = 30 and t = 180 of one episode",
                         description="Fig. 5: one episode of a method on the training scenario; the team's "
                                     "probability and search-status maps at t = 30 and t = 180.",
                         epilog="example: uav-marl experiment fig5 --method mappo --out results/paper")
    f5.add_argument("--method", default="mappo", choices=registry.names(), help="method name (the registry)")
    f5.add_argument("--model", default=None, help="learned: a policy .json (default: the first shipped seed)")
    f5.add_argument("--action-mode", default=None, choices=ACTION_MODES,
                    help=f"learned (default {DEFAULT_ACTION_MODE})")
    f5.add_argument("--seed", type=int, default=SEED_BASE, help="episode seed")
    f5.add_argument("--out", default="runs/paper", help="output folder")
    f5.set_defaults(func=fig5_command)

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
    f6.set_defaults(func=fig6_command)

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
    ab.set_defaults(func=ablation_command)

    from uav_marl.experiments.ceiling import add_arguments as add_ceiling_arguments

    add_ceiling_arguments(esub.add_parser(
        "ceiling", help="every method beside the privileged references and the per-step bound (beyond the paper)",
        description="The training scenario and Fig. 7's points on seeds no tuning has seen, every heuristic and "
                    "reference and the chosen learned methods; tables of rates, headroom closed and paired "
                    "differences against A-CMOMMT and ACO; resumable.",
        epilog="example: uav-marl experiment ceiling --jobs 2 --out results/ceiling"))

    from uav_marl.experiments.report import report_command

    rp = esub.add_parser("report", help="results/README.md: the paper's figures and tables beside ours",
                         description="Write results/README.md from the committed CSVs (every number generated).",
                         epilog="example: uav-marl experiment report")
    rp.add_argument("--results", default=None, help="the results folder (default: the package's results/)")
    rp.set_defaults(func=report_command)
