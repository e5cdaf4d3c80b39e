"""Optuna studies for every method, on Optuna's own storage, pruning and retry mechanisms.

- Storage: ``sqlite:///runs/tuning/studies.db`` by default (never a committed file); any Optuna/SQLAlchemy URL with
  ``--storage`` (PostgreSQL for workers on several machines). A password is taken from the
  ``UAV_MARL_DB_PASSWORD`` environment variable when the URL names a user but no password, and
  URLs are only ever printed with the password hidden. ``UAV_MARL_STORAGE`` may hold the whole URL.
- Reruns continue the same study (``load_if_exists``). ``--trials N`` is the total number of
  finished (complete or pruned) trials: workers stop when the study has them, so a rerun completes
  only what is missing. A worker that dies leaves a RUNNING trial whose heartbeat stops; after the
  grace period it is failed and re-queued with the same parameters (Optuna's
  ``RetryHeartbeatStaleTrialCallback``), so a rerun completes it.
- A trial that would take the study past N (two workers starting at once) stops at its first line
  and is recorded as FAIL with the user attribute ``surplus``; it is never counted or exported as
  a result.
- Objective: the evaluation harness on the benchmark's episode seeds (``SEED_BASE + k``), metric
  ``observation_rate``, ``exploration_rate``, ``mean_uav_return`` (mean per-UAV return) or ``sum``
  (observation + exploration rate); ``--pareto`` optimises (observation rate, exploration rate).
  Learned methods train for ``--timesteps`` environment steps, report their periodic evaluations
  to the pruner and turn a NaN loss into a pruned trial.
"""

from __future__ import annotations

import json
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import optuna
from optuna.trial import TrialState

from tuning.samplers import params_of
from tuning.storage import DEFAULT_DIR, looks_like_url, open_storage, redact, resolve_storage_url
from uav_marl.bench.commands import check_episode_flags
from uav_marl.bench.harness import DEFAULT_ACTION_MODE, SEED_BASE, EpisodeTask, chunks, run_chunk
from uav_marl.bench.plots import save_figure
from uav_marl.bench.runner import parallel_map
from uav_marl.bench.store import write_atomic
from uav_marl.common import seeds
from uav_marl.common.errors import UsageError
from uav_marl.learn.train import RunSpec, TrainingStopped, train
from uav_marl.methods import registry
from uav_marl.sim.config import SCENARIOS
from uav_marl.sim.rollout import ACTION_MODES

# Heartbeat retries and fail_stale_trials are stable in practice but flagged experimental.
warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)

METRICS = ("observation_rate", "exploration_rate", "mean_uav_return", "sum")
OBJECTIVE_LABELS = {"observation_rate": "average observation rate", "exploration_rate": "average exploration rate",
                    "mean_uav_return": "episode reward per UAV", "sum": "observation + exploration rate"}
FINISHED = (TrialState.COMPLETE, TrialState.PRUNED)


class SurplusTrial(Exception):
    """The study already has its trials: this one stops before doing anything."""


# ---------------------------------------------------------------------------------- objective
class Objective:
    def __init__(self, method: str, scenario: str, uavs: list[int], episodes: int, metric: str, pareto: bool,
                 n_trials: int, timesteps: int, eval_every: int, out_dir: Path,
                 action_mode: str = DEFAULT_ACTION_MODE):
        self.method, self.scenario, self.uavs, self.episodes = method, scenario, uavs, episodes
        self.spec = registry.get(method)
        self.action_mode = action_mode if self.spec.learned else None
        self.metric, self.pareto, self.n_trials = metric, pareto, n_trials
        self.timesteps, self.eval_every, self.out_dir = timesteps, eval_every, out_dir
        self.warmup_steps = timesteps // 3 if self.spec.learned else 0

    def _guard(self, trial: optuna.Trial) -> None:
        """Stop a trial that would take the study past ``n_trials``."""
        earlier = trial.study.get_trials(deepcopy=False, states=FINISHED + (TrialState.RUNNING,))
        if sum(t.number < trial.number for t in earlier) >= self.n_trials:
            trial.set_user_attr("surplus", True)
            raise SurplusTrial(f"trial {trial.number}: the study has its {self.n_trials} trials")

    def evaluate(self, params: dict[str, Any], predictor=None) -> dict[str, float]:
        tasks = [EpisodeTask(self.method, self.scenario, n, SEED_BASE + k, params, action_mode=self.action_mode)
                 for n in self.uavs for k in range(self.episodes)]
        rows = [row for chunk in chunks(tasks) for row in run_chunk(chunk, predictor)]
        return {
            "observation_rate": float(np.mean([r["observation_rate"] for r in rows])),
            "exploration_rate": float(np.mean([r["exploration_rate"] for r in rows])),
            "mean_uav_return": float(np.mean([r["mean_uav_return"] for r in rows])),
        }

    def value(self, m: dict[str, float]):
        if self.pareto:
            return m["observation_rate"], m["exploration_rate"]
        if self.metric == "sum":
            return m["observation_rate"] + m["exploration_rate"]
        return m[self.metric]

    def __call__(self, trial: optuna.Trial):
        self._guard(trial)
        params = self.spec.sample(trial)
        if self.spec.learned:
            predictor = self._train(trial, params)
            metrics = self.evaluate(None, predictor)
        else:
            metrics = self.evaluate(params)
        for key, v in metrics.items():
            trial.set_user_attr(key, v)
        return self.value(metrics)

    def _train(self, trial: optuna.Trial, params: dict[str, Any]):
        from tuning.pruning import TrialEvalCallback
        from uav_marl.policy.predictors import load_policy

        spec = RunSpec(self.method, "train", seed=trial.number, timesteps=self.timesteps,
                       out=str(self.out_dir / "runs" / f"trial_{trial.number:04d}"), params=params,
                       eval_every=self.eval_every, eval_episodes=self.episodes, final_eval_episodes=1,
                       checkpoint_every=self.eval_every, eval_modes=(self.action_mode,))
        try:
            train(spec, resume=True, progress=False, threads=1, evaluation_class=TrialEvalCallback,
                  evaluation_kwargs={"trial": trial, "objective": self})
        except TrainingStopped as exc:  # the pruner said so
            raise optuna.TrialPruned(str(exc)) from None
        except FloatingPointError as exc:  # NaN loss: prune instead of crashing the study
            raise optuna.TrialPruned(str(exc)) from exc
        return load_policy(spec.directory / "policy.json", expect_method=self.method)


# ---------------------------------------------------------------------------------- workers
def create_study(storage, name: str, pareto: bool, warmup_steps: int = 0) -> optuna.Study:
    """The study (created or loaded). Its pruner is rl-baselines3-zoo's: the median rule after 3
    trials, not before ``warmup_steps`` (a third of a learned method's budget: early RL curves
    cross). The pruner is not part of the stored study, so a rerun may change it."""
    directions = ["maximize", "maximize"] if pareto else ["maximize"]
    pruner = optuna.pruners.MedianPruner(n_startup_trials=3, n_warmup_steps=warmup_steps)
    try:
        study = optuna.create_study(storage=storage, study_name=name, directions=directions, pruner=pruner,
                                    sampler=optuna.samplers.TPESampler(seed=None), load_if_exists=True)
    except ValueError as exc:
        raise UsageError(f"study {name!r}: {exc}") from None
    if len(study.directions) != len(directions):
        kind = "two-objective (--pareto)" if len(study.directions) == 2 else "single-objective"
        raise UsageError(f"study {name!r} exists as a {kind} study; use the same mode or another --study-name")
    return study


def count(study: optuna.Study) -> tuple[int, int, int]:
    """Finished, running and waiting (e.g. re-queued) trials."""
    trials = study.get_trials(deepcopy=False)
    done = sum(t.state in FINISHED for t in trials)
    running = sum(t.state == TrialState.RUNNING for t in trials)
    waiting = sum(t.state == TrialState.WAITING for t in trials)
    return done, running, waiting


def worker(url: str, name: str, objective: Objective, heartbeat: int, show_progress: bool = False) -> int:
    """Run trials until the study has ``objective.n_trials`` finished ones; returns trials run here."""
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = open_storage(url, heartbeat)
    study = create_study(storage, name, objective.pareto, objective.warmup_steps)
    ran = 0
    bar = None
    if show_progress:
        from tqdm import tqdm

        bar = tqdm(total=objective.n_trials, initial=count(study)[0], desc=f"tune {name}", unit="trial")
    seeded: set[int] = set()
    try:
        while True:
            give_heartbeat_to_silent_trials(study, storage, heartbeat, seeded)
            optuna.storages.fail_stale_trials(study)
            done, running, waiting = count(study)
            if bar is not None:
                bar.n = min(done, objective.n_trials)
                bar.refresh()
            if done >= objective.n_trials:
                return ran
            if done + running >= objective.n_trials and not waiting:
                time.sleep(min(heartbeat, 5))  # the others may finish, or die and be retried
                continue
            # optimize() runs a waiting (re-queued) trial first, else asks for a new one.
            study.optimize(objective, n_trials=1, catch=(SurplusTrial,), gc_after_trial=True)
            ran += 1
    finally:
        if bar is not None:
            bar.close()


def give_heartbeat_to_silent_trials(study: optuna.Study, storage, heartbeat: int, seeded: set[int]) -> None:
    """Optuna treats a RUNNING trial as stale only once it has a heartbeat row, so a worker killed
    between creating its trial and its first heartbeat would leave a trial no rerun recovers.
    Every RUNNING trial older than the grace period gets one heartbeat from this worker (once per
    trial): a live trial keeps beating on its own, a dead one goes stale after the grace period and
    is failed and retried like any other."""
    import datetime

    grace = datetime.timedelta(seconds=2 * heartbeat)
    now = datetime.datetime.now()
    study_id = None
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        if t.datetime_start is None or now - t.datetime_start < grace:
            continue
        if study_id is None:  # the storage's public lookups (a FrozenTrial's id is private)
            study_id = storage.get_study_id_from_name(study.study_name)
        trial_id = storage.get_trial_id_from_study_id_trial_number(study_id, t.number)
        if trial_id in seeded:
            continue
        seeded.add(trial_id)
        storage.record_heartbeat(trial_id)


def _worker_process(args) -> int:
    return worker(*args)


# ---------------------------------------------------------------------------------- outputs
def export(study: optuna.Study, method: str, metric: str, pareto: bool, out_dir: Path) -> dict[str, Any]:
    out_dir.mkdir(parents=True, exist_ok=True)
    value_attr = "values" if pareto else "value"
    df = study.trials_dataframe(attrs=("number", value_attr, "params", "state", "user_attrs", "duration"))
    if "user_attrs_surplus" in df.columns:
        df = df[df["user_attrs_surplus"] != True]  # noqa: E712  (NaN for real trials)
    write_atomic(out_dir / "trials.csv", df.to_csv(index=False))
    complete = [t for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))]
    if not complete:
        raise UsageError(f"study {study.study_name!r} has no complete trial yet")
    if pareto:
        front = study.best_trials
        best = max(front, key=lambda t: sum(t.values))
        rows = [{"number": t.number, "observation_rate": t.values[0], "exploration_rate": t.values[1],
                 **params_of(t, method)} for t in front]
        import pandas as pd

        write_atomic(out_dir / "pareto_front.csv", pd.DataFrame(rows).to_csv(index=False))
        value: Any = list(best.values)
    else:
        best = study.best_trial
        value = best.value
    result = {"method": method, "study": study.study_name, "metric": "pareto" if pareto else metric,
              "value": value, "trial": best.number, "params": params_of(best, method),
              "metrics": {k: best.user_attrs.get(k)
                          for k in ("observation_rate", "exploration_rate", "mean_uav_return")}}
    write_atomic(out_dir / "best_params.json", json.dumps(result, indent=2))
    _plots(study, pareto, out_dir, metric)
    return result


def _plots(study: optuna.Study, pareto: bool, out_dir: Path, metric: str = "sum") -> None:
    import warnings

    import matplotlib

    matplotlib.use("Agg")
    from optuna.visualization import matplotlib as ovm

    plots = {"history.png": lambda: ovm.plot_optimization_history(
        study, target=(lambda t: t.values[0]) if pareto else None,
        target_name="observation rate" if pareto else OBJECTIVE_LABELS[metric])}
    if pareto:
        plots["pareto_front.png"] = lambda: ovm.plot_pareto_front(
            study, target_names=["observation rate", "exploration rate"])
    if len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))) >= 2 and study.best_trials[0].params:
        plots["importance.png"] = lambda: ovm.plot_param_importances(
            study, target=(lambda t: t.values[0]) if pareto else None)
    for name, make in plots.items():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                ax = make()
            except (ValueError, RuntimeError, ZeroDivisionError) as exc:  # e.g. no variance to explain
                print(f"skipped {name}: {exc}")
                continue
        fig = ax.figure if hasattr(ax, "figure") else ax.flat[0].figure
        fig.set_size_inches(7, 4.5)
        fig.tight_layout()
        save_figure(fig, out_dir / name)


# ---------------------------------------------------------------------------------- command
def _tune(args) -> None:
    for flag, value in (("--trials", args.trials), ("--jobs", args.jobs), ("--episodes", args.episodes),
                        ("--timesteps", args.timesteps), ("--eval-every", args.eval_every),
                        ("--heartbeat", args.heartbeat)):
        if value < 1:
            raise UsageError(f"{flag} must be >= 1, got {value}")
    if any(u < 1 for u in args.uavs):
        raise UsageError(f"--uavs must all be >= 1, got {args.uavs}")
    check_episode_flags(args.episodes, SEED_BASE, args.jobs)  # trials are evaluated on the benchmark's seeds
    if args.heldout < 0:
        raise UsageError(f"--heldout must be >= 0 (episodes per UAV count; 0 = no held-out check), got {args.heldout}")
    if args.storage is not None and not looks_like_url(args.storage):
        raise UsageError(f"--storage must be an Optuna/SQLAlchemy URL such as sqlite:///runs/tuning/studies.db "
                         f"or postgresql://user@host/db, got {args.storage!r}")
    if args.heldout and registry.get(args.method).learned:
        raise UsageError("--heldout compares parameter sets of a heuristic; for a learned method train the "
                         "best parameters with 'uav-marl train --params best_params.json' and evaluate them")
    if registry.get(args.method).sampler is None:
        raise UsageError(f"method {args.method!r} has no Optuna sampler; register it with "
                         "sampler='package.module:function' to tune it")
    name = args.study_name or f"{args.method}__{args.scenario}__{'pareto' if args.pareto else args.metric}"
    if not name or name in (".", "..") or any(c in name for c in "/\\") or name.startswith("."):
        raise UsageError(f"--study-name names a folder under {DEFAULT_DIR}: no path separators, no leading '.', "
                         f"got {name!r}")
    url = resolve_storage_url(args.storage)
    storage = open_storage(url, args.heartbeat)  # fails here, before any trial, if it cannot open
    study = create_study(storage, name, args.pareto)
    out_dir = Path(args.out or DEFAULT_DIR / name)
    objective = Objective(args.method, args.scenario, list(args.uavs), args.episodes, args.metric, args.pareto,
                          args.trials, args.timesteps, args.eval_every, out_dir, args.action_mode)
    done = count(study)[0]
    print(f"study {name} on {redact(url)}: {done} of {args.trials} trials finished", flush=True)
    if args.jobs == 1:
        worker(url, name, objective, args.heartbeat, show_progress=True)
    else:
        jobs = [(url, name, objective, args.heartbeat, i == 0) for i in range(args.jobs)]
        for _ in parallel_map(_worker_process, jobs, args.jobs):
            pass
    result = export(study, args.method, args.metric, args.pareto, out_dir)
    shown = ", ".join(f"{v:.4f}" for v in result["value"]) if isinstance(result["value"], list) \
        else f"{result['value']:.4f}"
    print(f"best trial {result['trial']}: {result['metric']} = {shown}; "
          f"params {json.dumps(result['params'])}")
    print(f"wrote {out_dir / 'trials.csv'}, {out_dir / 'best_params.json'} and plots")
    if args.heldout:
        table = heldout_comparison(args.method, result["params"], args.scenario, list(args.uavs), args.heldout,
                                   out_dir, jobs=args.jobs)
        print(table.to_string(index=False, float_format=lambda v: f"{v:.4f}"))


#: Held-out episode seeds (every seed range: ``uav_marl.common.seeds``).
HELDOUT_SEED_BASE = seeds.HELDOUT_SEED_BASE


def heldout_comparison(method: str, params: dict[str, Any], scenario: str, uavs: list[int], episodes: int,
                       out_dir: Path, jobs: int = 1):
    """Defaults vs tuned parameters on held-out seeds, paired by episode: ``heldout.csv`` (rows)
    and ``heldout_summary.csv`` (means and the paired difference with a 95% bootstrap interval)."""
    import pandas as pd

    from uav_marl.bench.harness import params_tag
    from uav_marl.bench.runner import run_tasks
    from uav_marl.bench.stats import paired_difference
    from uav_marl.bench.store import read_rows

    tasks = [EpisodeTask(method, scenario, n, HELDOUT_SEED_BASE + k, p)
             for p in (None, params) for n in uavs for k in range(episodes)]
    run_tasks(tasks, out_dir / "heldout.csv", jobs=jobs, desc="held-out episodes")
    df = read_rows(out_dir / "heldout.csv")
    default, tuned = df[df.params == "default"], df[df.params == params_tag(params)]
    rows = []
    for metric in ("observation_rate", "exploration_rate", "mean_uav_return"):
        d = paired_difference(tuned, default, metric, on=("n_uavs", "seed"))
        rows.append({"metric": metric, "episodes": d["pairs"], "default": d["b"], "tuned": d["a"],
                     "difference": d["difference"], "ci_low": d["ci_low"], "ci_high": d["ci_high"]})
    table = pd.DataFrame(rows)
    write_atomic(out_dir / "heldout_summary.csv", table.to_csv(index=False, float_format="%.6g"))
    return table


def add_commands(sub) -> None:
    t = sub.add_parser("tune", help="Optuna tuning of any method through the evaluation harness",
                       description="Optuna study of one method's parameters, evaluated by the harness; "
                                   "reruns continue the study.",
                       epilog="example: uav-marl tune --method aco --trials 50 --jobs 2 --heldout 20")
    t.add_argument("--method", required=True, choices=registry.names(), help="method name (uav_marl.methods.registry)")
    t.add_argument("--trials", type=int, default=50, help="finished trials the study ends with, in all")
    t.add_argument("--jobs", type=int, default=1, help="worker processes on this machine")
    t.add_argument("--storage", default=None, help="Optuna storage URL (default: sqlite:///runs/tuning/studies.db)")
    t.add_argument("--study-name", default=None, help="Optuna study name (default: METHOD__SCENARIO__METRIC)")
    t.add_argument("--scenario", default="20x20", choices=list(SCENARIOS), help="scenario each trial is evaluated on")
    t.add_argument("--uavs", type=int, nargs="+", default=[4, 8], help="UAV counts each trial is evaluated on")
    t.add_argument("--episodes", type=int, default=5, help="episodes per UAV count (seeds SEED_BASE + k)")
    t.add_argument("--metric", default="sum", choices=METRICS, help="objective (sum = observation + exploration rate)")
    t.add_argument("--action-mode", default=DEFAULT_ACTION_MODE, choices=ACTION_MODES,
                   help="learned methods: how actions are picked when a trial is evaluated")
    t.add_argument("--pareto", action="store_true", help="two objectives: observation and exploration rate")
    t.add_argument("--timesteps", type=int, default=20_000, help="training budget per trial (learned methods)")
    t.add_argument("--eval-every", type=int, default=5_000, help="env steps between pruning reports")
    t.add_argument("--heartbeat", type=int, default=30, help="seconds; a silent trial is retried after 2x")
    t.add_argument("--out", default=None, help="default runs/tuning/STUDY")
    t.add_argument("--heldout", type=int, default=0, metavar="EPISODES",
                   help="then compare defaults and best parameters on EPISODES held-out seeds per UAV count")
    t.set_defaults(func=_tune)
