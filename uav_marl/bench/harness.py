"""The harness's core: each method's predictor, the episode tasks, and the row an episode gives.

A heuristic's predictor is its controller (``uav_marl.methods.registry``); a learned method's is its
trained policy (the shipped ``models/<method>/seed_<k>`` files or ``--model``), identified in every
row by its training parameters and weights' hash (``model_identity``). A chunk of tasks of one
setting runs through the one rollout, a learned method's in lockstep; a worker keeps one predictor
per method and model (``cached_predictor``). Rows go to ``uav_marl.bench.store``, work to
``uav_marl.bench.runner``; ``uav_marl.bench.commands`` holds the commands.
"""

from __future__ import annotations

import functools
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

from uav_marl.common.memory import copies_that_fit
from uav_marl.common.paths import shipped_models
from uav_marl.common.seeds import BENCHMARK_SEED_BASE
from uav_marl.methods import registry
from uav_marl.sim.config import ScenarioConfig, get_scenario
from uav_marl.sim.metrics import DIAGNOSTICS, PAPER_METRICS, RETURNS
from uav_marl.sim.rollout import NATIVE_MODE, run_episodes

#: Evaluation episodes use seeds ``SEED_BASE + k`` (every seed range: ``uav_marl.common.seeds``).
SEED_BASE = BENCHMARK_SEED_BASE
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


#: ``TrainParams`` fields added after models were shipped, at the values that train as before: a
#: model's params tag leaves them out at those values, so a model trained now pools with the shipped
#: seeds of its configuration. The imitation fields count only without a teacher; ``bc_point_episodes``,
#: ``distill_floor``, ``dagger_until`` and the ``improve_*`` fields always (``tests/test_evaluation.py``
#: checks these are ``TrainParams``' defaults).
IMITATION_DEFAULTS = {"teacher": None, "bc_episodes": 160, "bc_epochs": 8, "bc_batch_size": 512,
                      "bc_learning_rate": 1e-3, "critic_warmup": 0, "distill_coef": 0.0, "distill_until": 200_000,
                      "distill_epochs": 1}
LATER_DEFAULTS = {"bc_point_episodes": 0, "distill_floor": 0.0, "dagger_until": 0, "improve_episodes": 0,
                  "improve_w": 0.6, "improve_tau": 0.2, "improve_horizon": 10, "improve_futures": 2, "improve_every": 4,
                  "improve_epochs": 8}


def tagged_params(params: dict[str, Any]) -> dict[str, Any]:
    """The part of a model's training parameters its params tag hashes (``IMITATION_DEFAULTS``,
    ``LATER_DEFAULTS``)."""
    out = {k: v for k, v in params.items() if not (k in LATER_DEFAULTS and v == LATER_DEFAULTS[k])}
    if out.get("teacher") is None:
        out = {k: v for k, v in out.items() if not (k in IMITATION_DEFAULTS and v == IMITATION_DEFAULTS[k])}
    return out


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
            config = {**tagged_params(info["params"]),
                      **{f"scenario.{k}": v for k, v in (info.get("overrides") or {}).items()}}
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
    from uav_marl.policy.predictors import load_policy, load_sb3_policy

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
    from uav_marl.policy.predictors import resolve_device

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
                           action_mode=first.mode, batch=len(tasks))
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
        c = group[0].config()  # a chunk steps as copies of one world: as many as a quarter of the budget holds
        size = min(CHUNK["learned" if group[0].learned else "heuristic"],
                   copies_that_fit(c.n_uavs, c.width, c.height, c.belief_filter != "none"))
        out += [group[k:k + size] for k in range(0, len(group), size)]
    return out
