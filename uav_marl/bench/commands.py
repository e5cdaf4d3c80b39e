"""The ``evaluate`` and ``benchmark`` commands and parameter files, over the harness's parts
(``harness``: predictors and tasks; ``store``: the episodes CSV; ``runner``: processes and Dask;
``stats``: aggregates; ``plots``: Fig. 7), one evaluation for every controller, heuristic or learned.

Episodes are identified by their seed: every method meets the same initial positions and target
paths on the same seed (target motion has its own generator, see ``uav_marl.sim.world``). One CSV row
per episode, appended and flushed as it finishes; a rerun skips the rows already there, so an
interrupted run resumes. A damaged row (cut short, merged with another, unparsable, undecodable) is
reported by its line number and never counted as done; a second writer on the same file is refused
(a lock file). Aggregates are computed from the rows (``summarize``), written atomically.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any, Sequence

from uav_marl.bench.harness import (
    DEFAULT_ACTION_MODE,
    PAPER_EPISODES,
    PAPER_SCALES,
    PAPER_UAVS,
    SEED_BASE,
    EpisodeTask,
    HarnessError,
    available_methods,
    cached_predictor,
    default_models,
    make_predictor,
    run_episode,
    set_device,
)
from uav_marl.bench.plots import (
    method_label,
    plot_fig7,
)
from uav_marl.bench.runner import (
    run_tasks,
)
from uav_marl.bench.stats import (
    summarize,
)
from uav_marl.bench.store import (
    MAX_EPISODES,
    MAX_SEED,
    read_rows,
    rows_of,
    write_atomic,
)
from uav_marl.methods import registry
from uav_marl.sim.config import SCENARIOS
from uav_marl.sim.rollout import ACTION_MODES, controller_seed


# ---------------------------------------------------------------------------------- commands
def load_params_file(path: str | Path | None, methods: Sequence[str]) -> dict[str, dict[str, Any]]:
    """``--params FILE``: JSON ``{method: {param: value}}`` (or the parameters of one method, as
    ``uav-marl tune`` writes them: ``{"method": ..., "params": {...}}``). Keys and values are
    checked against each method's parameter class; a file naming none of ``methods`` is refused."""
    if path is None:
        return {}
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise HarnessError(f"cannot read parameter file {path}: {exc}") from None
    if isinstance(data, dict) and "method" in data and "params" in data:
        data = {data["method"]: data["params"]}
    if not isinstance(data, dict) or not all(isinstance(v, dict) for v in data.values()):
        raise HarnessError(f"{path}: expected {{method: {{param: value}}}}")
    unknown = sorted(set(data) - set(registry.names()))
    if unknown:
        raise HarnessError(f"{path}: unknown method(s) {unknown}; choose from {', '.join(registry.names())}")
    for method, params in data.items():
        check_method_params(method, params, source=str(path))
    if methods and not set(data) & set(methods):
        raise HarnessError(f"{path} holds parameters for {sorted(data)}, none of {sorted(methods)}")
    return {m: p for m, p in data.items() if m in methods}


def check_method_params(method: str, params: dict[str, Any], source: str = "parameters") -> None:
    """Build the method's parameter class from ``params``; errors name the method and the field."""
    try:
        registry.get(method).make_params(params)
    except (TypeError, ValueError) as exc:
        raise HarnessError(f"{source}: {method}: {exc}") from None


def _check_common(args) -> None:
    if args.uavs is not None and any(u < 1 for u in args.uavs):
        raise HarnessError(f"--uavs must all be >= 1, got {args.uavs}")
    check_episode_flags(args.episodes, args.seed, args.jobs)


def check_episode_flags(episodes: int | None, seed: int, jobs: int) -> None:
    """``--episodes``, ``--seed`` and ``--jobs`` of every command that plans episodes (evaluate,
    benchmark, fig6, tune): one line naming the flag and what is allowed."""
    if episodes is not None and not 1 <= episodes <= MAX_EPISODES:
        raise HarnessError(f"--episodes must be in 1..{MAX_EPISODES} per setting (split a larger study over "
                           f"--seed ranges), got {episodes}")
    if jobs < 1:
        raise HarnessError(f"--jobs must be >= 1, got {jobs}")
    last = seed + (episodes or PAPER_EPISODES) - 1
    if seed < 0 or last > MAX_SEED:
        raise HarnessError(f"--seed must be >= 0 and the last episode's seed (--seed + --episodes - 1) at most "
                           f"2^63 - 1 = {MAX_SEED}, got --seed {seed}")


def method_tasks(method: str, scenario: str, uavs: Sequence[int], episodes: int, seed: int,
                 params: dict[str, Any] | None = None, model: str | None = None,
                 action_modes: Sequence[str] = (DEFAULT_ACTION_MODE,),
                 overrides: dict[str, Any] | None = None) -> list[EpisodeTask]:
    """The episodes of one method on one scenario: a learned method's for each of its models
    (``model``, or every shipped seed) and each action mode."""
    overrides = dict(overrides or {})
    if not registry.get(method).learned:
        return [EpisodeTask(method, scenario, n, seed + k, params, overrides=overrides)
                for n in uavs for k in range(episodes)]
    models = [str(model)] if model else [str(p) for p in default_models(method)]
    if not models:
        raise HarnessError(f"no shipped model for {method}; train one with 'uav-marl train --algo {method} "
                           "--ship' or pass --model PATH")
    return [EpisodeTask(method, scenario, n, seed + k, None, m, mode, overrides)
            for m in models for mode in action_modes for n in uavs for k in range(episodes)]


def evaluate_command(args) -> None:
    _check_common(args)
    set_device(args.device)
    params = load_params_file(args.params, [args.method]).get(args.method)
    make_predictor(args.method, params, args.model)  # fail early: missing model, bad params
    uavs = args.uavs or [SCENARIOS[args.scenario].n_uavs]
    tasks = method_tasks(args.method, args.scenario, uavs, args.episodes, args.seed, params, args.model,
                         args.action_modes)
    run_tasks(tasks, args.out, jobs=args.jobs, desc=f"evaluate {args.method}", scheduler=args.scheduler)
    summary = summarize(rows_of(tasks, read_rows(args.out)))
    cols = ["method", "action_mode", "scenario", "n_uavs", "runs", "episodes", "observation_rate_mean",
            "exploration_rate_mean", "observation_rate_std_mean", "mean_uav_return_mean"]
    print(summary[cols].to_string(index=False, float_format=lambda v: f"{v:.4f}"))
    print(f"rows in {args.out}")


def benchmark_tasks(methods, scales, uavs, episodes, seed, params_by_method,
                    action_modes: Sequence[str] = (DEFAULT_ACTION_MODE,), one_model: bool = False) -> list[EpisodeTask]:
    """Every method on every scale; learned methods with every shipped seed (``one_model``: the
    first only, as ``benchmark --quick`` does)."""
    def model(m):
        return str(default_models(m)[0]) if one_model and registry.get(m).learned else None

    return [t for m in methods for s in scales
            for t in method_tasks(m, s, uavs, episodes, seed, params_by_method.get(m), model(m), action_modes)]


def benchmark_command(args) -> None:
    _check_common(args)
    set_device(args.device)
    quick = args.quick
    methods = args.methods or [m for m in available_methods() if not quick or registry.get(m).in_quick_benchmark]
    params = load_params_file(args.params, methods) if args.params else {}
    for m in methods:
        if registry.get(m).learned and not default_models(m):
            raise HarnessError(f"no shipped model for {m}; train one with 'uav-marl train --algo {m} --ship'")
        cached_predictor(m, params.get(m), None)  # fail early: bad params, unreadable model
    uavs = args.uavs or ((4, 8) if quick else PAPER_UAVS)
    episodes = args.episodes or (2 if quick else PAPER_EPISODES)
    out_dir = Path(args.out_dir or ("runs/benchmark/quick" if quick else "runs/benchmark"))
    tasks = benchmark_tasks(methods, args.scales, uavs, episodes, args.seed, params, args.action_modes,
                            one_model=quick)
    episodes_csv = out_dir / "episodes.csv"
    start = time.perf_counter()
    ran = run_tasks(tasks, episodes_csv, jobs=args.jobs, desc="benchmark", scheduler=getattr(args, "scheduler", None))
    elapsed = time.perf_counter() - start
    summary = summarize(rows_of(tasks, read_rows(episodes_csv)))
    write_atomic(out_dir / "summary.csv", summary.to_csv(index=False, float_format="%.6g", lineterminator="\n"))
    plot = plot_fig7(summary, out_dir / "fig7.png", scales=args.scales)
    if ran:
        print(f"{ran} episodes in {elapsed:.1f} s ({ran / elapsed:.2f} episodes/s, {args.jobs} jobs)")
    summary = summary.assign(label=[method_label(m, p, a) for m, p, a in
                                    zip(summary.method, summary.params, summary.action_mode)])
    for metric in ("observation_rate_mean", "exploration_rate_mean"):
        table = summary.pivot_table(index=["scenario", "n_uavs"], columns="label", values=metric)
        print(f"\n{metric}:\n" + table.to_string(float_format=lambda v: f"{v:.3f}"))
    print(f"wrote {episodes_csv}, {out_dir / 'summary.csv'}, {plot}")


def add_scheduler_flag(parser) -> None:
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="a Dask scheduler (tcp://host:8786) to run the work on instead of local --jobs "
                             "processes; default $UAV_MARL_SCHEDULER")


def add_commands(sub) -> None:
    default_jobs = min(2, os.cpu_count() or 1)
    methods = registry.names()
    p = sub.add_parser("evaluate", help="run one method on a scenario for several UAV counts",
                       description="Run one method through the harness; one CSV row per episode.",
                       epilog="example: uav-marl evaluate --method acmommt --scenario 20x20 --uavs 4 8 "
                              "--episodes 10 --out my_eval/episodes.csv")
    p.add_argument("--method", required=True, choices=methods, help="method name (uav_marl.methods.registry)")
    p.add_argument("--scenario", default="20x20", choices=list(SCENARIOS), help="scenario name")
    p.add_argument("--uavs", type=int, nargs="+", default=None, help="UAV counts (default: the scenario's)")
    p.add_argument("--episodes", type=int, default=10, help="episodes per setting")
    p.add_argument("--seed", type=int, default=SEED_BASE, help="first episode seed")
    p.add_argument("--jobs", type=int, default=default_jobs, help="worker processes (capped at the cores)")
    p.add_argument("--params", default=None, help="JSON file of parameters (e.g. from uav-marl tune)")
    p.add_argument("--model", default=None,
                   help="learned methods: a policy .json (shipped format) or a trusted SB3 .zip; "
                        "default: every shipped seed")
    p.add_argument("--action-modes", nargs="+", default=[DEFAULT_ACTION_MODE], choices=ACTION_MODES,
                   help="learned methods: how actions are picked from the policy")
    p.add_argument("--device", default="cpu", choices=("auto", "cpu", "cuda"),
                   help="torch device of learned policies (auto = CUDA when torch sees it)")
    add_scheduler_flag(p)
    p.add_argument("--out", default="runs/evaluate/episodes.csv", help="episodes CSV (appended; rerun to resume)")
    p.set_defaults(func=evaluate_command)

    b = sub.add_parser("benchmark", help="the paper's Fig. 7 / Table 4 grid for every available method",
                       description="The paper's Fig. 7 / Table 4 grid: every method, three scales, 4-10 UAVs.",
                       epilog="example: uav-marl benchmark --quick --out-dir my_bench")
    b.add_argument("--quick", action="store_true",
                   help="a small version of fixed cost: 2 UAV counts, 2 episodes, one shipped seed, and only the "
                        "methods of their own, the flagged best variants and references (registry 'quick')")
    b.add_argument("--methods", nargs="+", default=None, choices=methods,
                   help="default: every heuristic and every learned method with shipped models")
    b.add_argument("--scales", nargs="+", default=list(PAPER_SCALES), choices=list(SCENARIOS),
                   help="grid scales of Fig. 7")
    b.add_argument("--uavs", type=int, nargs="+", default=None, help="UAV counts")
    b.add_argument("--episodes", type=int, default=None, help="episodes per setting")
    b.add_argument("--seed", type=int, default=SEED_BASE, help="first episode seed")
    b.add_argument("--jobs", type=int, default=default_jobs, help="worker processes (capped at the cores)")
    b.add_argument("--params", default=None, help="JSON file {method: {param: value}}")
    b.add_argument("--action-modes", nargs="+", default=[DEFAULT_ACTION_MODE], choices=ACTION_MODES,
                   help="learned methods: how actions are picked from the policy")
    b.add_argument("--device", default="cpu", choices=("auto", "cpu", "cuda"),
                   help="torch device of learned policies (auto = CUDA when torch sees it)")
    add_scheduler_flag(b)
    b.add_argument("--out-dir", default=None, help="default runs/benchmark (quick: runs/benchmark/quick); "
                   "the committed tables: results/benchmark")
    b.set_defaults(func=benchmark_command)


__all__ = ["EpisodeTask", "HarnessError", "controller_seed", "run_episode", "run_tasks", "summarize"]
