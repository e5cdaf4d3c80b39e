"""One evaluation harness for every controller, heuristic or learned.

A *predictor* is anything with ``reset(config, seed)`` and SB3's
``predict(observation, state=None, episode_start=None, deterministic=False) -> (actions, state)``,
where the observation is the team's ``TeamKnowledge`` and ``actions`` has one entry per UAV.
Heuristics (``baselines``) are predictors; trained SB3 models are wrapped into one
(``uav_marl.learning.ModelPredictor``).

Episodes are identified by their seed: every method meets the same initial positions and target
paths on the same seed (target motion has its own generator, see ``uav_marl.world``). One CSV row
per episode, appended and flushed as it finishes; a rerun skips the rows already there, so an
interrupted run resumes. Aggregates are computed from the rows (``summarize``), written atomically.
"""

from __future__ import annotations

import csv
import functools
import hashlib
import json
import os
import time
import zlib
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from uav_marl.config import SCENARIOS, ScenarioConfig, get_scenario
from uav_marl.errors import UsageError

HEURISTIC_METHODS = ("random", "acmommt", "aco", "lawnmower", "greedy")
LEARNED_METHODS = ("ippo", "rippo", "mappo", "rmappo")
METHODS = HEURISTIC_METHODS + LEARNED_METHODS

#: Evaluation episodes use seeds ``SEED_BASE + k``: disjoint from the training runs' seeds.
SEED_BASE = 10_000

ROW_FIELDS = (
    "method", "params", "scenario", "width", "height", "n_uavs", "n_targets", "sensing_radius",
    "comm_radius", "seed", "observation_rate", "exploration_rate", "observation_rate_std",
    "mean_uav_return", "team_return", "steps", "wall_seconds",
)
KEY_FIELDS = ("method", "params", "scenario", "n_uavs", "seed")
METRICS = ("observation_rate", "exploration_rate", "observation_rate_std", "mean_uav_return", "team_return")

#: The paper's Fig. 7 / Table 4 grid (Section 6.4).
PAPER_SCALES = ("20x20", "30x30", "40x40")
PAPER_UAVS = (4, 6, 8, 10)
PAPER_EPISODES = 10


class HarnessError(UsageError, ValueError):
    """Bad harness input (unknown method, missing model, bad parameter file)."""


# ---------------------------------------------------------------------------------- predictors
def params_tag(params: dict[str, Any] | None) -> str:
    """``default`` or a short stable hash of the parameter dict (a CSV key column)."""
    if not params:
        return "default"
    text = json.dumps(params, sort_keys=True, default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:10]


def model_tag(path: Path) -> str:
    """``model-`` and a short hash of the model file: a retrained model gets new rows."""
    if not path.exists():
        return "model-missing"
    stat = path.stat()
    return _file_hash(str(path.resolve()), stat.st_mtime_ns, stat.st_size)


@functools.lru_cache(maxsize=32)
def _file_hash(path: str, mtime_ns: int, size: int) -> str:
    return "model-" + hashlib.sha1(Path(path).read_bytes()).hexdigest()[:10]


def default_model_path(method: str) -> Path:
    return Path("results") / "models" / f"{method}.zip"


def make_predictor(method: str, params: dict[str, Any] | None = None, model: str | Path | None = None):
    """The predictor called ``method`` (a heuristic with ``params``, or a trained model)."""
    if method in HEURISTIC_METHODS:
        from baselines import make_controller

        try:
            return make_controller(method, params)
        except (TypeError, ValueError) as exc:
            raise HarnessError(str(exc)) from exc
    if method in LEARNED_METHODS:
        path = Path(model) if model else default_model_path(method)
        if not path.exists():
            raise HarnessError(
                f"no trained model for {method} at {path}; train one with "
                f"'uav-marl train --algo {method}' or pass --model PATH"
            )
        from uav_marl.learning import ModelPredictor

        return ModelPredictor.load(path, method)
    raise HarnessError(f"unknown method {method!r}; choose from {', '.join(METHODS)}")


def available_methods() -> list[str]:
    """Heuristics always; learned methods whose shipped model exists."""
    return list(HEURISTIC_METHODS) + [m for m in LEARNED_METHODS if default_model_path(m).exists()]


def controller_seed(method: str, seed: int) -> np.random.SeedSequence:
    return np.random.SeedSequence([seed, zlib.crc32(method.encode())])


# ---------------------------------------------------------------------------------- episodes
@dataclass(frozen=True)
class EpisodeTask:
    method: str
    scenario: str
    n_uavs: int
    seed: int
    params: dict[str, Any] | None = None
    model: str | None = None
    deterministic: bool = True
    overrides: dict[str, Any] = field(default_factory=dict)

    @property
    def tag(self) -> str:
        """The ``params`` column: the parameter tag, or for a learned method its model's hash."""
        if self.method in LEARNED_METHODS:
            return model_tag(Path(self.model) if self.model else default_model_path(self.method))
        return params_tag(self.params)

    @property
    def key(self) -> tuple[str, ...]:
        return (self.method, self.tag, self.scenario, str(self.n_uavs), str(self.seed))

    def config(self) -> ScenarioConfig:
        config = get_scenario(self.scenario, self.n_uavs)
        return config.replace(**self.overrides) if self.overrides else config


def run_episode(task: EpisodeTask, predictor=None, config: ScenarioConfig | None = None) -> dict[str, Any]:
    """Run one episode (on ``config`` if given, else the task's scenario); returns its CSV row."""
    import uav_marl

    config = config or task.config()
    if predictor is None:
        predictor = make_predictor(task.method, task.params, task.model)
    env = uav_marl.parallel_env(config)
    start = time.perf_counter()
    env.reset(seed=task.seed)
    predictor.reset(config, seed=controller_seed(task.method, task.seed))
    returns = np.zeros(config.n_uavs)
    state = None
    episode_start = np.ones(config.n_uavs, dtype=bool)
    while env.agents:
        actions, state = predictor.predict(
            env.knowledge(), state=state, episode_start=episode_start, deterministic=task.deterministic
        )
        episode_start[:] = False
        _, rewards, _, _, _ = env.step(dict(zip(env.agents, np.asarray(actions).tolist())))
        returns += np.fromiter(rewards.values(), dtype=np.float64, count=config.n_uavs)
    m = env.metrics()
    return {
        "method": task.method,
        "params": task.tag,
        "scenario": task.scenario,
        "width": config.width,
        "height": config.height,
        "n_uavs": config.n_uavs,
        "n_targets": config.n_targets,
        "sensing_radius": config.sensing_radius,
        "comm_radius": config.comm_radius,
        "seed": task.seed,
        "observation_rate": m["observation_rate"],
        "exploration_rate": m["exploration_rate"],
        "observation_rate_std": m["observation_rate_std"],
        "mean_uav_return": float(returns.mean()),
        "team_return": float(returns.sum()),
        "steps": env.t,
        "wall_seconds": time.perf_counter() - start,
    }


def _worker(task: EpisodeTask) -> dict[str, Any]:
    if task.method in LEARNED_METHODS:  # one thread per worker process
        import torch

        torch.set_num_threads(1)
    return run_episode(task)


# ---------------------------------------------------------------------------------- CSV files
def _repair_tail(path: Path) -> None:
    """Drop a partial last line left by an interrupted write."""
    with open(path, "rb+") as f:
        data = f.read()
        if data and not data.endswith(b"\n"):
            f.truncate(data.rfind(b"\n") + 1)


def read_rows(path: str | Path):
    """The episode rows of ``path`` as a DataFrame (empty with the right columns if absent)."""
    import pandas as pd

    path = Path(path)
    if not path.exists() or path.stat().st_size == 0:
        return pd.DataFrame(columns=list(ROW_FIELDS))
    _repair_tail(path)
    df = pd.read_csv(path, dtype={"method": str, "params": str, "scenario": str})
    missing = set(ROW_FIELDS) - set(df.columns)
    if missing:
        raise HarnessError(f"{path} is not an episodes file (missing columns {sorted(missing)})")
    return df


def rows_of(tasks: Sequence[EpisodeTask], df):
    """The rows of ``df`` that belong to ``tasks`` (a file may hold other runs' rows too)."""
    keys = {t.key for t in tasks}
    return df[[tuple(str(v) for v in r) in keys for r in df[list(KEY_FIELDS)].itertuples(index=False)]]


def existing_keys(path: str | Path) -> set[tuple[str, ...]]:
    df = read_rows(path)
    return {tuple(str(v) for v in row) for row in df[list(KEY_FIELDS)].itertuples(index=False)}


class RowWriter:
    """Appends rows to a CSV with a header, flushing each one."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        new = not self.path.exists() or self.path.stat().st_size == 0
        if not new:
            _repair_tail(self.path)
        self._file = open(self.path, "a", newline="")
        self._writer = csv.DictWriter(self._file, fieldnames=ROW_FIELDS)
        if new:
            self._writer.writeheader()
            self._file.flush()

    def write(self, row: dict[str, Any]) -> None:
        self._writer.writerow(row)
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self) -> None:
        self._file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def write_atomic(path: str | Path, text: str) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    tmp.replace(path)


def run_tasks(tasks: Sequence[EpisodeTask], out: str | Path, jobs: int = 1, desc: str = "episodes") -> int:
    """Run the tasks whose rows are not yet in ``out``, appending rows as they finish.

    Returns the number of episodes run now. ``jobs > 1`` runs episodes in worker processes.
    """
    from tqdm import tqdm

    done = existing_keys(out)
    todo = [t for t in tasks if t.key not in done]
    if len(todo) < len(tasks):
        print(f"{out}: {len(tasks) - len(todo)} of {len(tasks)} episodes already there, running {len(todo)}")
    if not todo:
        return 0
    with RowWriter(out) as writer, tqdm(total=len(todo), desc=desc, unit="ep") as bar:
        if jobs <= 1:
            for task in todo:
                writer.write(_worker(task))
                bar.update()
        else:
            with ProcessPoolExecutor(max_workers=jobs) as pool:
                futures = [pool.submit(_worker, t) for t in todo]
                try:
                    for future in as_completed(futures):
                        writer.write(future.result())
                        bar.update()
                except BaseException:
                    for f in futures:
                        f.cancel()
                    raise
    return len(todo)


# ---------------------------------------------------------------------------------- aggregates
def iqm(values: np.ndarray) -> float:
    """Interquartile mean: the mean of the middle 50% (rliable's recommendation)."""
    values = np.sort(np.asarray(values, dtype=np.float64))
    n = len(values)
    if n == 0:
        return float("nan")
    lo, hi = int(np.floor(0.25 * n)), int(np.ceil(0.75 * n))
    return float(values[lo:hi].mean()) if hi > lo else float(values.mean())


def bootstrap_ci(values: np.ndarray, level: float = 0.95, resamples: int = 2000, seed: int = 0):
    """Percentile bootstrap interval of the mean."""
    values = np.asarray(values, dtype=np.float64)
    if len(values) == 0:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    means = values[rng.integers(0, len(values), (resamples, len(values)))].mean(axis=1)
    alpha = (1 - level) / 2
    return float(np.quantile(means, alpha)), float(np.quantile(means, 1 - alpha))


def summarize(df, metrics: Iterable[str] = METRICS):
    """One row per (method, params, scenario, n_uavs): n, then mean/std/ci_low/ci_high/iqm per metric."""
    import pandas as pd

    groups = ["method", "params", "scenario", "n_uavs"]
    out = []
    for key, g in df.groupby(groups, sort=True):
        row = dict(zip(groups, key))
        row["episodes"] = len(g)
        for metric in metrics:
            v = g[metric].to_numpy(dtype=np.float64)
            lo, hi = bootstrap_ci(v)
            row[f"{metric}_mean"] = v.mean()
            row[f"{metric}_std"] = v.std(ddof=1) if len(v) > 1 else 0.0
            row[f"{metric}_ci_low"] = lo
            row[f"{metric}_ci_high"] = hi
            row[f"{metric}_iqm"] = iqm(v)
        out.append(row)
    return pd.DataFrame(out)


def write_summary(df, path: str | Path) -> None:
    write_atomic(path, summarize(df).to_csv(index=False, float_format="%.6g"))


def plot_fig7(summary, path: str | Path, scales: Sequence[str] = PAPER_SCALES) -> Path:
    """Fig. 7: observation and exploration rate against UAV count, one line per method, CI bands."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scales = [s for s in scales if s in set(summary["scenario"])]
    fig, axes = plt.subplots(2, len(scales), figsize=(4.2 * len(scales), 6.4), squeeze=False)
    for col, scale in enumerate(scales):
        sub = summary[summary["scenario"] == scale]
        for row, metric in enumerate(("observation_rate", "exploration_rate")):
            ax = axes[row, col]
            for (method, params), g in sub.groupby(["method", "params"], sort=False):
                g = g.sort_values("n_uavs")
                label = method if params == "default" or params.startswith("model-") else f"{method} ({params})"
                ax.plot(g["n_uavs"], g[f"{metric}_mean"], marker="o", label=label)
                ax.fill_between(g["n_uavs"], g[f"{metric}_ci_low"], g[f"{metric}_ci_high"], alpha=0.2)
            cfg = SCENARIOS[scale]
            ax.set_title(f"{cfg.width}x{cfg.height}, {cfg.n_targets} targets", fontsize=10)
            ax.set_xlabel("number of UAVs")
            ax.set_ylabel("average observation rate" if row == 0 else "average exploration rate")
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)
    return path


# ---------------------------------------------------------------------------------- commands
def load_params_file(path: str | Path | None, methods: Sequence[str]) -> dict[str, dict[str, Any]]:
    """``--params FILE``: JSON ``{method: {param: value}}`` (or the parameters of one method, as
    ``uav-marl tune`` writes them: ``{"method": ..., "params": {...}}``). Keys are checked against
    each method's parameters."""
    if path is None:
        return {}
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise HarnessError(f"cannot read parameter file {path}: {exc}") from exc
    if isinstance(data, dict) and "method" in data and "params" in data:
        data = {data["method"]: data["params"]}
    if not isinstance(data, dict) or not all(isinstance(v, dict) for v in data.values()):
        raise HarnessError(f"{path}: expected {{method: {{param: value}}}}")
    unknown = sorted(set(data) - set(METHODS))
    if unknown:
        raise HarnessError(f"{path}: unknown method(s) {unknown}; choose from {', '.join(METHODS)}")
    for method, params in data.items():
        check_method_params(method, params)
    return {m: p for m, p in data.items() if m in methods}


def check_method_params(method: str, params: dict[str, Any]) -> None:
    if method in HEURISTIC_METHODS:
        from baselines import CONTROLLERS
        from baselines.base import check_params

        try:
            check_params(CONTROLLERS[method].Params, params, method)
        except (TypeError, ValueError) as exc:
            raise HarnessError(str(exc)) from exc
    else:
        from uav_marl.learning import check_train_params

        check_train_params(method, params)


def _check_common(args, methods: Sequence[str], scenarios: Sequence[str]) -> None:
    for m in methods:
        if m not in METHODS:
            raise UsageError(f"unknown method {m!r}; choose from {', '.join(METHODS)}")
    for s in scenarios:
        if s not in SCENARIOS:
            raise UsageError(f"unknown scenario {s!r}; choose from {', '.join(SCENARIOS)}")
    if args.uavs is not None and any(u < 1 for u in args.uavs):
        raise UsageError(f"--uavs must all be >= 1, got {args.uavs}")
    if args.episodes is not None and args.episodes < 1:
        raise UsageError(f"--episodes must be >= 1, got {args.episodes}")
    if args.jobs < 1:
        raise UsageError(f"--jobs must be >= 1, got {args.jobs}")


def _evaluate(args) -> None:
    _check_common(args, [args.method], [args.scenario])
    params = load_params_file(args.params, [args.method]).get(args.method)
    make_predictor(args.method, params, args.model)  # fail early: missing model, bad params
    uavs = args.uavs or [SCENARIOS[args.scenario].n_uavs]
    tasks = [
        EpisodeTask(args.method, args.scenario, n, args.seed + k, params, args.model)
        for n in uavs
        for k in range(args.episodes)
    ]
    run_tasks(tasks, args.out, jobs=args.jobs, desc=f"evaluate {args.method}")
    summary = summarize(rows_of(tasks, read_rows(args.out)))
    cols = ["method", "scenario", "n_uavs", "episodes", "observation_rate_mean", "exploration_rate_mean",
            "observation_rate_std_mean", "mean_uav_return_mean"]
    print(summary[cols].to_string(index=False, float_format=lambda v: f"{v:.4f}"))
    print(f"rows in {args.out}")


def benchmark_tasks(methods, scales, uavs, episodes, seed, params_by_method) -> list[EpisodeTask]:
    return [
        EpisodeTask(m, s, n, seed + k, params_by_method.get(m))
        for m in methods
        for s in scales
        for n in uavs
        for k in range(episodes)
    ]


def _benchmark(args) -> None:
    methods = args.methods or available_methods()
    _check_common(args, methods, args.scales)
    params = load_params_file(args.params, methods)
    for m in methods:
        make_predictor(m, params.get(m))  # fail early: missing model, bad params
    quick = args.quick
    uavs = args.uavs or ((4, 8) if quick else PAPER_UAVS)
    episodes = args.episodes or (2 if quick else PAPER_EPISODES)
    out_dir = Path(args.out_dir or ("results/benchmark/quick" if quick else "results/benchmark"))
    tasks = benchmark_tasks(methods, args.scales, uavs, episodes, args.seed, params)
    episodes_csv = out_dir / "episodes.csv"
    start = time.perf_counter()
    ran = run_tasks(tasks, episodes_csv, jobs=args.jobs, desc="benchmark")
    elapsed = time.perf_counter() - start
    summary = summarize(rows_of(tasks, read_rows(episodes_csv)))
    write_atomic(out_dir / "summary.csv", summary.to_csv(index=False, float_format="%.6g"))
    plot = plot_fig7(summary, out_dir / "fig7.png", scales=args.scales)
    if ran:
        print(f"{ran} episodes in {elapsed:.1f} s ({ran / elapsed:.2f} episodes/s, {args.jobs} jobs)")
    table = summary.pivot_table(index=["scenario", "n_uavs"], columns="method",
                                values=["observation_rate_mean", "exploration_rate_mean"])
    print(table.to_string(float_format=lambda v: f"{v:.3f}"))
    print(f"wrote {episodes_csv}, {out_dir / 'summary.csv'}, {plot}")


def add_commands(sub) -> None:
    default_jobs = min(2, os.cpu_count() or 1)
    p = sub.add_parser("evaluate", help="run one method on a scenario for several UAV counts")
    p.add_argument("--method", required=True, help=f"one of {', '.join(METHODS)}")
    p.add_argument("--scenario", default="20x20", help=f"one of {', '.join(SCENARIOS)}")
    p.add_argument("--uavs", type=int, nargs="+", default=None, help="UAV counts (default: the scenario's)")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=SEED_BASE, help="first episode seed")
    p.add_argument("--jobs", type=int, default=default_jobs)
    p.add_argument("--params", default=None, help="JSON file of parameters (e.g. from uav-marl tune)")
    p.add_argument("--model", default=None, help="trained model .zip (learned methods)")
    p.add_argument("--out", default="results/evaluate/episodes.csv")
    p.set_defaults(func=_evaluate)

    b = sub.add_parser("benchmark", help="the paper's Fig. 7 / Table 4 grid for every available method")
    b.add_argument("--quick", action="store_true", help="a small version (2 UAV counts, 2 episodes)")
    b.add_argument("--methods", nargs="+", default=None, help="default: every available method")
    b.add_argument("--scales", nargs="+", default=list(PAPER_SCALES), help="scenario names")
    b.add_argument("--uavs", type=int, nargs="+", default=None)
    b.add_argument("--episodes", type=int, default=None)
    b.add_argument("--seed", type=int, default=SEED_BASE, help="first episode seed")
    b.add_argument("--jobs", type=int, default=default_jobs)
    b.add_argument("--params", default=None, help="JSON file {method: {param: value}}")
    b.add_argument("--out-dir", default=None, help="default results/benchmark (quick: results/benchmark/quick)")
    b.set_defaults(func=_benchmark)
