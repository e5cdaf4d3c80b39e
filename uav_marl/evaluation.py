"""One evaluation harness for every controller, heuristic or learned.

Methods come from ``uav_marl.registry``. A heuristic's predictor is its controller; a learned
method's is its trained policy (``uav_marl.policies``: the shipped ``models/<method>/seed_<k>``
files, or a model given with ``--model``). Episodes run through the one team-level rollout
(``uav_marl.rollout``): a learned method's episodes of one setting go in lockstep, one forward pass
per step; each worker process keeps one predictor per method and model.

Episodes are identified by their seed: every method meets the same initial positions and target
paths on the same seed (target motion has its own generator, see ``uav_marl.world``). One CSV row
per episode, appended and flushed as it finishes; a rerun skips the rows already there, so an
interrupted run resumes. A damaged row (cut short, merged with another, unparsable) is reported
by its line number and never counted as done; a second writer on the same file is refused (a lock
file). Aggregates are computed from the rows (``summarize``), written atomically.
"""

from __future__ import annotations

import csv
import fcntl
import functools
import hashlib
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from uav_marl import registry
from uav_marl.config import SCENARIOS, ScenarioConfig, get_scenario
from uav_marl.metrics import DIAGNOSTICS, PAPER_METRICS, RETURNS
from uav_marl.paths import shipped_models
from uav_marl.rollout import ACTION_MODES, NATIVE_MODE, controller_seed, run_episodes
from uav_marl.threads import worker_initializer

#: Evaluation episodes use seeds ``SEED_BASE + k``: disjoint from the training runs' seeds.
SEED_BASE = 10_000
#: The action mode learned methods are evaluated with unless told otherwise (README: why).
DEFAULT_ACTION_MODE = "sample"

METRICS = (*PAPER_METRICS, *RETURNS, *DIAGNOSTICS)
ROW_FIELDS = (
    "method", "params", "run", "action_mode", "scenario", "width", "height", "n_uavs", "n_targets",
    "sensing_radius", "comm_radius", "seed", *METRICS, "steps", "wall_seconds",
)
KEY_FIELDS = ("method", "params", "run", "action_mode", "scenario", "n_uavs", "sensing_radius", "comm_radius",
              "seed")
#: Columns a summary row is grouped by (learned methods: over their runs, i.e. training seeds).
GROUP_FIELDS = ("method", "params", "action_mode", "scenario", "n_uavs", "sensing_radius", "comm_radius")

#: The paper's Fig. 7 / Table 4 grid (Section 6.4).
PAPER_SCALES = ("20x20", "30x30", "40x40")
PAPER_UAVS = (4, 6, 8, 10)
PAPER_EPISODES = 10

#: Episodes per unit of work: a learned method's chunk runs in lockstep.
CHUNK = {"learned": 16, "heuristic": 16}


class HarnessError(ValueError):
    """Bad harness input (unknown method, missing or mismatched model, bad parameter file, a
    damaged results file)."""


# ---------------------------------------------------------------------------------- predictors
def params_tag(params: dict[str, Any] | None) -> str:
    """``default`` or a short stable hash of the parameter dict (a CSV key column)."""
    if not params:
        return "default"
    text = json.dumps(params, sort_keys=True, default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:10]


def model_identity(path: str | Path) -> tuple[str, str]:
    """``(params, run)`` columns of a learned model. ``params`` names the training configuration
    (``train-<hash of its TrainParams>``; an SB3 zip without its JSON: ``zip-<hash of the file>``),
    so a method's training seeds pool in the summaries; ``run`` names the model itself
    (``seed_<k>@<hash of the weights>``), so a retrained model gets new rows."""
    path = Path(path)
    if not path.exists():
        return "model-missing", path.stem
    if path.suffix == ".json":
        try:
            info = json.loads(path.read_text())
            config = {**info["params"], **{f"scenario.{k}": v for k, v in (info.get("overrides") or {}).items()}}
            return "train-" + params_tag(config), f"{path.stem}@{str(info['sha256'])[:8]}"
        except (OSError, ValueError, KeyError, TypeError):
            return "model-unreadable", path.stem
    stat = path.stat()
    digest = _file_hash(str(path.resolve()), stat.st_mtime_ns, stat.st_size)
    return f"zip-{digest}", f"{path.stem}@{digest[:8]}"


@functools.lru_cache(maxsize=64)
def _file_hash(path: str, mtime_ns: int, size: int) -> str:
    return hashlib.sha1(Path(path).read_bytes()).hexdigest()[:10]


def default_models(method: str) -> list[Path]:
    """The shipped policies of a learned method (one per training seed)."""
    return shipped_models(method)


def make_predictor(method: str, params: dict[str, Any] | None = None, model: str | Path | None = None):
    """The predictor called ``method``: a heuristic with ``params``, or a trained model (``model``:
    a shipped ``.json`` policy or a trusted SB3 ``.zip``; default: the first shipped seed)."""
    try:
        spec = registry.get(method)
    except ValueError as exc:
        raise HarnessError(str(exc)) from None
    if not spec.learned:
        if model is not None:
            raise HarnessError(f"--model is for learned methods; {method} is a heuristic")
        try:
            return spec.make_predictor(params)
        except (TypeError, ValueError) as exc:
            raise HarnessError(f"{method}: {exc}") from None
    if params:
        raise HarnessError(f"{method}: parameters of a learned method are its model's; pass --model instead")
    from uav_marl.policies import load_policy, load_sb3_policy

    if model is None:
        found = default_models(method)
        if not found:
            raise HarnessError(
                f"no shipped model for {method} in {shipped_models.__module__} models folder; train one with "
                f"'uav-marl train --algo {method} --ship' or pass --model PATH")
        model = found[0]
    path = Path(model)
    if not path.exists():
        raise HarnessError(f"no model file {path}")
    try:
        if path.suffix == ".json":
            return load_policy(path, expect_method=method, device=DEVICE["name"])
        return load_sb3_policy(path, method, device=DEVICE["name"])
    except ValueError as exc:
        raise HarnessError(str(exc)) from None


_PREDICTORS: dict[tuple, Any] = {}
#: Torch device of learned predictors in this process (``--device``; worker processes inherit it).
DEVICE = {"name": "cpu"}


def set_device(device: str) -> None:
    from uav_marl.policies import resolve_device

    resolve_device(device)  # fails here on a bad or missing device
    DEVICE["name"] = device
    _PREDICTORS.clear()


def cached_predictor(method: str, params: dict[str, Any] | None, model: str | None):
    """One predictor per (method, parameters, model) in this process (models load once)."""
    key = (method, json.dumps(params, sort_keys=True, default=str), str(model))
    if key not in _PREDICTORS:
        _PREDICTORS[key] = make_predictor(method, params, model)
    return _PREDICTORS[key]


def available_methods() -> list[str]:
    """Heuristics always; learned methods that have shipped models."""
    return [m for m in registry.names() if not registry.get(m).learned or default_models(m)]


# ---------------------------------------------------------------------------------- episodes
@dataclass(frozen=True)
class EpisodeTask:
    method: str
    scenario: str
    n_uavs: int
    seed: int
    params: dict[str, Any] | None = None
    model: str | None = None
    action_mode: str | None = None  # learned: one of ACTION_MODES (default DEFAULT_ACTION_MODE)
    overrides: dict[str, Any] = field(default_factory=dict)

    @property
    def learned(self) -> bool:
        return registry.get(self.method).learned

    @property
    def mode(self) -> str:
        if not self.learned:
            return NATIVE_MODE
        return self.action_mode or DEFAULT_ACTION_MODE

    @property
    def identity(self) -> tuple[str, str]:
        """The ``params`` and ``run`` columns."""
        if self.learned:
            return model_identity(self.model) if self.model else ("model-missing", "-")
        return params_tag(self.params), "-"

    def config(self) -> ScenarioConfig:
        """The scenario, then what the method observes under its variant (``eval_overrides``), then
        the task's ``overrides``."""
        overrides = {**registry.get(self.method).eval_overrides(), **self.overrides}
        config = get_scenario(self.scenario, self.n_uavs)
        return config.replace(**overrides) if overrides else config

    @property
    def key(self) -> tuple[str, ...]:
        c = self.config()
        tag, run = self.identity
        return (self.method, tag, run, self.mode, self.scenario, str(c.n_uavs), str(float(c.sensing_radius)),
                str(float(c.comm_radius)), str(self.seed))

    def setting(self) -> tuple:
        """Tasks with the same setting differ only by seed: they run as one chunk."""
        return (self.method, json.dumps(self.params, sort_keys=True, default=str), self.model, self.mode,
                self.scenario, self.n_uavs, json.dumps(self.overrides, sort_keys=True, default=str))


def run_chunk(tasks: Sequence[EpisodeTask], predictor=None) -> list[dict[str, Any]]:
    """Run tasks of one setting (same method, model, scenario, UAV count; their seeds differ)."""
    first = tasks[0]
    if any(t.setting() != first.setting() for t in tasks):
        raise ValueError("run_chunk: the tasks must share one setting")
    config = first.config()
    if predictor is None:
        predictor = cached_predictor(first.method, first.params, first.model)
    results = run_episodes(predictor, config, [t.seed for t in tasks], method=first.method,
                           action_mode=first.mode, batch=CHUNK["learned"])
    tag, run = first.identity
    rows = []
    for task, result in zip(tasks, results):
        rows.append({
            "method": task.method, "params": tag, "run": run, "action_mode": task.mode, "scenario": task.scenario,
            "width": config.width, "height": config.height, "n_uavs": config.n_uavs, "n_targets": config.n_targets,
            "sensing_radius": float(config.sensing_radius), "comm_radius": float(config.comm_radius),
            "seed": task.seed, **{k: result[k] for k in METRICS}, "steps": result["steps"],
            "wall_seconds": result["wall_seconds"],
        })
    return rows


def run_episode(task: EpisodeTask, predictor=None) -> dict[str, Any]:
    """One episode's CSV row."""
    return run_chunk([task], predictor)[0]


def chunks(tasks: Sequence[EpisodeTask]) -> list[list[EpisodeTask]]:
    """Tasks grouped by setting, in order of first appearance, cut into ``CHUNK``-sized pieces."""
    groups: dict[tuple, list[EpisodeTask]] = {}
    for t in tasks:
        groups.setdefault(t.setting(), []).append(t)
    out = []
    for group in groups.values():
        size = CHUNK["learned" if group[0].learned else "heuristic"]
        out += [group[k:k + size] for k in range(0, len(group), size)]
    return out


# ---------------------------------------------------------------------------------- CSV files
def _check_header(path: Path) -> None:
    """``HarnessError`` naming ``path`` unless its first line is the harness's header (read as
    bytes: nothing is changed in a file that is not an episodes file)."""
    with open(path, "rb") as f:
        first = f.readline(4096).rstrip(b"\r\n")
    if first != ",".join(ROW_FIELDS).encode():
        raise HarnessError(f"{path} is not an episodes file of this version (its first line is not the harness's "
                           "header); write to a new file")


def _repair_tail(path: Path) -> None:
    """Drop a partial last line left by an interrupted write (of a file whose header is checked;
    a first write cut inside the header leaves a prefix of it, which is emptied)."""
    with open(path, "rb") as f:
        start = f.read(4096)
    if b"\n" not in start and ",".join(ROW_FIELDS).encode().startswith(start):
        with open(path, "rb+") as f:
            f.truncate(0)
        return
    _check_header(path)
    with open(path, "rb+") as f:
        data = f.read()
        if data and not data.endswith(b"\n"):
            f.truncate(data.rfind(b"\n") + 1)


_INTEGER = ("width", "height", "n_uavs", "n_targets", "seed", "steps")  # parsed as int: seeds up to 2^63 - 1
_NUMERIC = {"sensing_radius", "comm_radius", "wall_seconds", *METRICS}
#: Episode seeds are integers in 0..MAX_SEED (the CSV's int64 column).
MAX_SEED = 2**63 - 1
#: Episodes per setting one command plans (larger studies: several --seed ranges).
MAX_EPISODES = 100_000


def read_rows(path: str | Path, warn: bool = True):
    """The valid episode rows of ``path`` as a DataFrame (empty with the right columns if absent).

    Keys stay as written (strings), numbers are parsed; a row that does not parse (cut short,
    merged with another, garbage) is left out and reported by its line number; a repeated key
    keeps its first row. A file whose header is not the harness's raises ``HarnessError``.
    """
    import pandas as pd

    path = Path(path)
    if not path.exists() or path.stat().st_size == 0:
        return pd.DataFrame(columns=list(ROW_FIELDS))
    if path.is_dir():
        raise HarnessError(f"{path} is a directory, not an episodes file")
    _check_header(path)
    # Bytes that are not UTF-8 stay as surrogates, so that such a row is reported like any damage.
    with open(path, newline="", errors="surrogateescape") as f:
        reader = csv.reader(f)
        next(reader, [])
        rows, bad, seen = [], [], set()
        while True:
            try:
                values = next(reader)
            except StopIteration:
                break
            except csv.Error:  # e.g. a field past csv's size limit: garbage
                bad.append(reader.line_num)
                continue
            line = reader.line_num
            if len(values) != len(ROW_FIELDS) or any(_undecodable(v) for v in values):
                if values:
                    bad.append(line)
                continue
            row = dict(zip(ROW_FIELDS, values))
            try:
                if not all(row[k] for k in KEY_FIELDS):  # the raw strings: no key may be empty
                    raise ValueError
                for name in _NUMERIC:
                    row[name] = float(row[name])
                for name in _INTEGER:
                    row[name] = int(row[name])
                    if not -MAX_SEED - 1 <= row[name] <= MAX_SEED:
                        raise ValueError
            except ValueError:
                bad.append(line)
                continue
            key = tuple(values[ROW_FIELDS.index(k)] for k in KEY_FIELDS)
            if key in seen:
                continue
            seen.add(key)
            rows.append(row)
    if bad and warn:
        shown = ", ".join(map(str, bad[:10])) + (" ..." if len(bad) > 10 else "")
        print(f"{path}: {len(bad)} damaged row(s) ignored (line {shown}); their episodes are run again",
              file=sys.stderr)
    df = pd.DataFrame(rows, columns=list(ROW_FIELDS))
    for name in ("width", "height", "n_uavs", "n_targets", "seed", "steps"):
        df[name] = df[name].astype("int64")
    return df


def _undecodable(text: str) -> bool:
    """A field holding bytes that were not UTF-8 (``surrogateescape``)."""
    return any("\udc80" <= c <= "\udcff" for c in text)


def row_key(row) -> tuple[str, ...]:
    values = []
    for k in KEY_FIELDS:
        v = row[k]
        if k in ("sensing_radius", "comm_radius"):
            v = float(v)
        elif k in ("n_uavs", "seed"):
            v = int(v)
        values.append(str(v))
    return tuple(values)


def rows_of(tasks: Sequence[EpisodeTask], df):
    """The rows of ``df`` that belong to ``tasks`` (a file may hold other runs' rows too)."""
    keys = {t.key for t in tasks}
    if df.empty:
        return df
    return df[[row_key(r) in keys for _, r in df.iterrows()]]


def existing_keys(path: str | Path) -> set[tuple[str, ...]]:
    df = read_rows(path)
    return {row_key(r) for _, r in df.iterrows()}


class RowWriter:
    """Appends rows to a CSV with a header, flushing each one; holds a lock file so that a second
    writer on the same CSV is refused instead of duplicating rows."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if self.path.is_dir():
            raise HarnessError(f"{self.path} is a directory; give a file name")
        if self.path.is_dir():
            raise HarnessError(f"{self.path} is a directory, not an episodes file")
        self._lock_path = self.path.with_name(f".{self.path.name}.lock")
        self._lock = self._take_lock()
        try:
            if self.path.exists() and self.path.stat().st_size:
                _repair_tail(self.path)
        except BaseException:
            self._release_lock()
            raise
        new = not self.path.exists() or self.path.stat().st_size == 0
        self._created = not self.path.exists()
        self.rows = 0
        self._file = open(self.path, "a", newline="")
        self._writer = csv.DictWriter(self._file, fieldnames=ROW_FIELDS, lineterminator="\n")
        if new:
            self._writer.writeheader()
            self._file.flush()

    def _take_lock(self):
        """The lock file, held (``flock``); a lock file removed by the writer before us while we
        waited is not a lock: take the one now at its path."""
        for _ in range(100):
            try:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                lock = open(self._lock_path, "a")
            except OSError as exc:
                raise HarnessError(f"cannot write {self.path}: {exc.strerror}") from None
            try:
                fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                lock.close()
                raise HarnessError(f"{self.path} is being written by another run; wait for it or use another "
                                   "file") from None
            try:
                same = os.stat(self._lock_path).st_ino == os.fstat(lock.fileno()).st_ino
            except FileNotFoundError:
                same = False
            if same:
                return lock
            lock.close()
        raise HarnessError(f"cannot lock {self.path}")  # pragma: no cover

    def _release_lock(self) -> None:
        """Remove the lock file while holding it (nothing is left behind), then release it."""
        try:
            self._lock_path.unlink(missing_ok=True)
        except OSError:
            pass
        self._lock.close()

    def write(self, row: dict[str, Any]) -> None:
        self._writer.writerow(row)
        self._file.flush()
        os.fsync(self._file.fileno())
        self.rows += 1

    def close(self) -> None:
        self._file.close()
        if self._created and not self.rows:  # a header-only file this writer made: not left behind
            self.path.unlink(missing_ok=True)
        self._release_lock()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def write_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` to a temporary file beside ``path`` and rename it into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    tmp.replace(path)


def scheduler_address(scheduler: str | None = None) -> str | None:
    """``--scheduler``, else ``$UAV_MARL_SCHEDULER``, else ``None`` (local processes)."""
    address = scheduler or os.environ.get("UAV_MARL_SCHEDULER") or None
    if address is not None and "://" not in address:
        raise HarnessError(f"--scheduler must be a Dask scheduler address such as tcp://host:8786, got {address!r}")
    return address


def connect_scheduler(scheduler: str | None = None, timeout: float = 15):
    """A ``distributed.Client`` for ``--scheduler`` / ``$UAV_MARL_SCHEDULER``, or ``None``."""
    address = scheduler_address(scheduler)
    if address is None:
        return None
    try:
        from distributed import Client
    except ImportError:
        raise HarnessError("a Dask scheduler needs dask.distributed: pip install 'uav-marl[cluster]'") from None
    try:
        return Client(address, timeout=timeout)
    except OSError as exc:
        raise HarnessError(f"cannot reach the Dask scheduler at {address}: {exc}") from None


def _one_thread_call(fn, item):
    """What a Dask worker runs: the suite's thread discipline, then the task."""
    from uav_marl.threads import limit_threads

    limit_threads(1)
    return fn(item)


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity, where the system reports one)."""
    import os

    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not Linux
        return max(1, os.cpu_count() or 1)


def parallel_map(fn, items: Sequence, jobs: int = 1, initializer=worker_initializer, scheduler=None):
    """``(item, fn(item))`` as each finishes: the one runner of the suite's independent work.

    Local: ``jobs > 1`` runs them in worker processes (one thread each, ended if this process dies),
    at most one per item and per usable core.
    With a Dask scheduler (``scheduler``: an address or a connected client, or ``$UAV_MARL_SCHEDULER``;
    e.g. ``tcp://host:8786``;
    ``dask-jobqueue`` starts such clusters on SLURM / PBS) the items go to its workers instead; the
    results are the same, since every task carries its own seeds. Workers must import this
    package and, for training runs, see the same output folder.
    """
    client = scheduler if not isinstance(scheduler, (str, type(None))) else connect_scheduler(scheduler)
    if client is not None:
        from distributed import as_completed as dask_completed

        try:
            futures = client.map(_one_thread_call, [fn] * len(items), list(items), pure=False)
            index = {f.key: k for k, f in enumerate(futures)}
            for future in dask_completed(futures):
                yield items[index[future.key]], future.result()
        finally:
            client.close()
        return
    jobs = min(jobs, len(items), usable_cores())  # never more workers than work, or than cores
    if jobs <= 1:
        for item in items:
            yield item, fn(item)
        return
    with ProcessPoolExecutor(max_workers=jobs, initializer=initializer) as pool:
        futures = {pool.submit(fn, item): item for item in items}
        try:
            for future in as_completed(futures):
                yield futures[future], future.result()
        except BaseException:
            for f in futures:
                f.cancel()
            raise


def run_tasks(tasks: Sequence[EpisodeTask], out: str | Path, jobs: int = 1, desc: str = "episodes",
              scheduler: str | None = None) -> int:
    """Run the tasks whose rows are not yet in ``out``, appending rows as they finish.

    Returns the number of episodes run now. ``jobs > 1`` runs chunks of episodes in worker processes.
    """
    from tqdm import tqdm

    for task in {t.setting(): t for t in tasks}.values():  # bad settings fail before anything is written
        task.config()
    client = connect_scheduler(scheduler)  # an unreachable scheduler too
    with RowWriter(out) as writer:
        done = existing_keys(out)
        todo = [t for t in tasks if t.key not in done]
        if len(todo) < len(tasks):
            print(f"{out}: {len(tasks) - len(todo)} of {len(tasks)} episodes already there, running {len(todo)}")
        if not todo:
            return 0
        with tqdm(total=len(todo), desc=desc, unit="ep") as bar:
            for _, rows in parallel_map(run_chunk, chunks(todo), jobs, scheduler=client):
                for row in rows:
                    writer.write(row)
                bar.update(len(rows))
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


def stratified_interval(groups: Sequence[np.ndarray], level: float = 0.95, resamples: int = 2000,
                        seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean over runs (training seeds) and their episodes.

    Each resample draws the runs with replacement, then each drawn run's episodes with
    replacement (a two-stage bootstrap), so the interval carries the variance between runs as
    well as between episodes; with one run it is the plain bootstrap over episodes. rliable's
    ``StratifiedBootstrap`` resamples within tasks but has no second stage over runs, and scipy's
    ``bootstrap`` has no hierarchy; this is the few lines that do it, vectorised.
    """
    groups = [np.asarray(g, dtype=np.float64) for g in groups if len(g)]
    if not groups:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    n_runs = len(groups)
    sizes = np.array([len(g) for g in groups])
    width = sizes.max()
    table = np.full((n_runs, width), np.nan)
    for k, g in enumerate(groups):
        table[k, : len(g)] = g
    runs = rng.integers(0, n_runs, (resamples, n_runs))  # (R, n_runs)
    picks = (rng.random((resamples, n_runs, width)) * sizes[runs][..., None]).astype(np.int64)
    values = table[runs[..., None], picks]  # (R, n_runs, width): episodes of each drawn run
    means = values.mean(axis=(1, 2))  # runs weigh equally, whatever their episode counts
    alpha = (1 - level) / 2
    return float(np.quantile(means, alpha)), float(np.quantile(means, 1 - alpha))


def bootstrap_ci(values: np.ndarray, level: float = 0.95, resamples: int = 2000, seed: int = 0):
    """Percentile bootstrap interval of the mean (one run)."""
    return stratified_interval([np.asarray(values)], level, resamples, seed)


def summarize(df, metrics: Iterable[str] = METRICS):
    """One row per setting (``GROUP_FIELDS``): episodes, runs, then mean / std / ci_low / ci_high /
    iqm per metric. A learned method's rows are pooled over its runs (training seeds), the interval
    from the two-stage bootstrap; action modes are never mixed."""
    import pandas as pd

    groups = list(GROUP_FIELDS)
    out = []
    if df.empty:
        return pd.DataFrame(columns=groups + ["episodes", "runs"])
    for key, g in df.groupby(groups, sort=True):
        row = dict(zip(groups, key))
        row["episodes"] = len(g)
        row["runs"] = g["run"].nunique()
        by_run = [r for _, r in g.groupby("run")]
        for metric in metrics:
            v = g[metric].to_numpy(dtype=np.float64)
            ok = ~np.isnan(v)
            lo, hi = stratified_interval([r[metric].to_numpy(dtype=np.float64)[~np.isnan(r[metric].to_numpy(
                dtype=np.float64))] for r in by_run])
            row[f"{metric}_mean"] = v[ok].mean() if ok.any() else float("nan")
            row[f"{metric}_std"] = v[ok].std(ddof=1) if ok.sum() > 1 else 0.0
            row[f"{metric}_ci_low"] = lo
            row[f"{metric}_ci_high"] = hi
            row[f"{metric}_iqm"] = iqm(v[ok])
        out.append(row)
    return pd.DataFrame(out)


def write_summary(df, path: str | Path) -> None:
    write_atomic(path, summarize(df).to_csv(index=False, float_format="%.6g", lineterminator="\n"))


def method_label(method: str, params: str, action_mode: str) -> str:
    """``method``, ``method [mode]`` for learned methods; tuned parameters add their tag."""
    shipped = params.startswith(("train-", "zip-", "model-"))
    label = method if params == "default" or shipped else f"{method} ({params})"
    return label if action_mode == NATIVE_MODE else f"{label} [{action_mode}]"


def plot_fig7(summary, path: str | Path, scales: Sequence[str] = PAPER_SCALES) -> Path:
    """Fig. 7: observation and exploration rate against UAV count, one line per method (and
    action mode), 95% interval bands, ticks at the UAV counts that were run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scales = [s for s in scales if s in set(summary["scenario"])]
    fig, axes = plt.subplots(2, max(len(scales), 1), figsize=(4.2 * max(len(scales), 1) + 2.2, 6.6), squeeze=False)
    handles: dict[str, Any] = {}
    # One colour per line across the panels (tab20 beyond ten); heuristics solid squares, learned dashed circles.
    labels = list(dict.fromkeys(method_label(m, p, a) for m, p, a in
                                zip(summary["method"], summary["params"], summary["action_mode"])))
    cmap = plt.get_cmap("tab10" if len(labels) <= 10 else "tab20")
    colors = {label: cmap(k % cmap.N) for k, label in enumerate(labels)}
    for col, scale in enumerate(scales):
        sub = summary[summary["scenario"] == scale]
        for row, metric in enumerate(("observation_rate", "exploration_rate")):
            ax = axes[row, col]
            for (method, params, mode), g in sub.groupby(["method", "params", "action_mode"], sort=False):
                g = g.sort_values("n_uavs")
                label = method_label(method, params, mode)
                learned = method in registry.REGISTRY and registry.get(method).learned
                (line,) = ax.plot(g["n_uavs"], g[f"{metric}_mean"], marker="o" if learned else "s",
                                  linestyle="--" if learned else "-", label=label, color=colors[label])
                ax.fill_between(g["n_uavs"], g[f"{metric}_ci_low"], g[f"{metric}_ci_high"], alpha=0.15,
                                color=line.get_color())
                handles.setdefault(label, line)
            cfg = SCENARIOS[scale]
            ax.set_title(f"{cfg.width}x{cfg.height}, {cfg.n_targets} targets", fontsize=10)
            ax.set_xticks(sorted(set(sub["n_uavs"])))
            ax.set_xlabel("number of UAVs")
            ax.set_ylabel("average observation rate" if row == 0 else "average exploration rate")
            ax.grid(alpha=0.3)
    fig.legend(list(handles.values()), list(handles), loc="center right", fontsize=8, frameon=False,
               handlelength=3, title="solid: heuristics\ndashed: learned", title_fontsize=8)
    fig.suptitle("Fig. 7: mean over episodes (and training seeds), bands = 95% bootstrap intervals", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1 - 2.0 / fig.get_figwidth(), 0.96))
    return save_figure(fig, path, dpi=110)


def save_figure(fig, path: str | Path, dpi: int = 100) -> Path:
    """Save a matplotlib figure to a temporary file beside ``path``, rename it into place, close it."""
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=dpi)
    plt.close(fig)
    tmp.replace(path)
    return path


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


def _evaluate(args) -> None:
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
                    action_modes: Sequence[str] = (DEFAULT_ACTION_MODE,)) -> list[EpisodeTask]:
    return [t for m in methods for s in scales
            for t in method_tasks(m, s, uavs, episodes, seed, params_by_method.get(m), None, action_modes)]


def _benchmark(args) -> None:
    _check_common(args)
    set_device(args.device)
    methods = args.methods or available_methods()
    params = load_params_file(args.params, methods) if args.params else {}
    for m in methods:
        if registry.get(m).learned and not default_models(m):
            raise HarnessError(f"no shipped model for {m}; train one with 'uav-marl train --algo {m} --ship'")
        cached_predictor(m, params.get(m), None)  # fail early: bad params, unreadable model
    quick = args.quick
    uavs = args.uavs or ((4, 8) if quick else PAPER_UAVS)
    episodes = args.episodes or (2 if quick else PAPER_EPISODES)
    out_dir = Path(args.out_dir or ("runs/benchmark/quick" if quick else "runs/benchmark"))
    tasks = benchmark_tasks(methods, args.scales, uavs, episodes, args.seed, params, args.action_modes)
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
    p.add_argument("--method", required=True, choices=methods, help="method name (uav_marl.registry)")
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
    p.set_defaults(func=_evaluate)

    b = sub.add_parser("benchmark", help="the paper's Fig. 7 / Table 4 grid for every available method",
                       description="The paper's Fig. 7 / Table 4 grid: every method, three scales, 4-10 UAVs.",
                       epilog="example: uav-marl benchmark --quick --out-dir my_bench")
    b.add_argument("--quick", action="store_true", help="a small version (2 UAV counts, 2 episodes)")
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
    b.set_defaults(func=_benchmark)


__all__ = ["EpisodeTask", "HarnessError", "controller_seed", "run_episode", "run_tasks", "summarize"]
