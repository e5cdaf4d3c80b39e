"""Learned baselines with parameter sharing: IPPO, recurrent IPPO, MAPPO, recurrent MAPPO.

All agents of all environment copies are slots of one SB3 vector env (``uav_marl.vec_env``) and
share one network (``uav_marl.policies``). Budgets are given in *environment* steps, as in the
paper; SB3 counts agent transitions (``n_uavs`` per environment step): both are logged.

A run lives in ``{out}/{scenario}__{algo}__{seed}/``: ``run.json`` (scenario, hyperparameters,
command line), ``checkpoints/`` (model and normaliser every ``checkpoint_every`` env steps),
``learning_curve.csv`` (``eval`` rows: the policy on fixed seeds in each action mode every
``eval_every`` env steps; ``rollout`` rows: the training episodes themselves and the policy's
entropy) and, when finished, ``model.zip``, ``policy.{pt,json}`` (the shipped format) and
``final_eval.json``. ``resume=True`` continues from the last checkpoint that loads.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shlex
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from uav_marl import registry
from uav_marl.config import SCENARIOS, ScenarioConfig, get_scenario
from uav_marl.errors import UsageError
from uav_marl.paths import models_dir
from uav_marl.rollout import ACTION_MODES, run_episodes
from uav_marl.threads import limit_threads
from uav_marl.world import observation_channels

#: Learning-curve evaluation seeds (fixed, disjoint from the benchmark's and the training's).
EVAL_SEED_BASE = 20_000
#: Final-evaluation seeds.
FINAL_SEED_BASE = 21_000
LAYOUTS = ("paper", "sb3")


@dataclass(frozen=True)
class TrainParams:
    """PPO-family hyperparameters (Table 3 where it gives them; see the README for the rest).

    Attributes:
        learning_rate: Adam step size (Table 3: 5e-4).
        gamma: discount (Table 3: 0.99).
        clip_range: PPO clip (Table 3: 0.2).
        n_envs: environment copies collected in parallel (Table 3's "batch size 16", read as the
            number of parallel rollout environments of MAPPO's code base).
        n_steps: environment steps per copy per rollout.
        batch_size: minibatch size in agent transitions.
        n_epochs: passes over each rollout.
        gae_lambda: GAE lambda (the paper's eq. (29) is the lambda = 1 advantage).
        clip_range_vf: value clipping of eq. (32) (SB3's ``clip_range_vf``), ``None`` = off.
        ent_coef: entropy bonus (official MAPPO: 0.01).
        vf_coef: value-loss weight.
        max_grad_norm: gradient clip (official MAPPO: 10).
        features_dim: output width of the CNN extractors' linear layer (``layout="sb3"`` only).
        channels: first-layer channels of the window CNN.
        hidden: width of the two fully connected layers.
        layout: ``"paper"`` (CNN, two fully connected layers, then the recurrent layer if any, as
            in the paper's Fig. 2) or ``"sb3"`` (CNN, a linear layer of ``features_dim``, the LSTM,
            then two fully connected layers: sb3-contrib's placement).
        lstm_hidden: LSTM width (recurrent variants).
        normalize_reward: scale rewards by a running std of returns (SB3 ``VecNormalize``), this
            suite's stand-in for MAPPO's value normalisation.
        teacher: a registered heuristic to start from (``uav_marl.imitation``): before any
            reinforcement learning the policy is cloned on its demonstrations; ``None`` = no
            imitation (the paper's training).
        bc_episodes: demonstration episodes of the teacher (training scenario, own seeds).
        bc_epochs: behaviour-cloning passes over the demonstrations.
        bc_batch_size: behaviour-cloning minibatch, in agent transitions (recurrent policies: whole
            UAV episodes adding up to about as many).
        bc_learning_rate: Adam step size of behaviour cloning (its own optimizer).
        critic_warmup: environment steps of reinforcement learning with the actor frozen, so the
            critic is fitted on the cloned policy's own rollouts before the actor moves.
        distill_coef: weight of the distillation term towards the teacher (cross-entropy to the
            teacher's action in the learner's own states) at the start of reinforcement learning.
        distill_until: environment steps over which that weight decays linearly to 0.
        distill_epochs: distillation passes over each rollout.
    """

    learning_rate: float = 5e-4
    gamma: float = 0.99
    clip_range: float = 0.2
    n_envs: int = 16
    n_steps: int = 50
    batch_size: int = 1000
    n_epochs: int = 5
    gae_lambda: float = 1.0
    clip_range_vf: float | None = 0.2
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    max_grad_norm: float = 10.0
    features_dim: int = 128
    channels: int = 16
    hidden: int = 64
    lstm_hidden: int = 64
    layout: str = "paper"
    normalize_reward: bool = True
    teacher: str | None = None
    bc_episodes: int = 160
    bc_epochs: int = 8
    bc_batch_size: int = 512
    bc_learning_rate: float = 1e-3
    critic_warmup: int = 0
    distill_coef: float = 0.0
    distill_until: int = 200_000
    distill_epochs: int = 1

    def __post_init__(self):
        positive = ("learning_rate", "n_envs", "n_steps", "batch_size", "n_epochs", "features_dim",
                    "channels", "hidden", "lstm_hidden", "max_grad_norm")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"train parameter {name} must be > 0, got {getattr(self, name)!r}")
        for name in ("gamma", "gae_lambda"):
            if not 0 < getattr(self, name) <= 1:
                raise ValueError(f"train parameter {name} must be in (0, 1], got {getattr(self, name)!r}")
        if not 0 < self.clip_range < 1:
            raise ValueError(f"train parameter clip_range must be in (0, 1), got {self.clip_range!r}")
        if self.ent_coef < 0 or self.vf_coef <= 0:
            raise ValueError("train parameters: ent_coef must be >= 0 and vf_coef > 0")
        if self.clip_range_vf is not None and not self.clip_range_vf > 0:
            raise ValueError(f"train parameter clip_range_vf must be > 0 or None, got {self.clip_range_vf!r}")
        if self.layout not in LAYOUTS:
            raise ValueError(f"train parameter layout must be one of {LAYOUTS}, got {self.layout!r}")
        for name in ("bc_episodes", "bc_epochs", "bc_batch_size", "bc_learning_rate", "distill_until",
                     "distill_epochs"):
            if not getattr(self, name) > 0:
                raise ValueError(f"train parameter {name} must be > 0, got {getattr(self, name)!r}")
        if self.critic_warmup < 0 or self.distill_coef < 0:
            raise ValueError("train parameters: critic_warmup and distill_coef must be >= 0")
        if self.teacher is not None:
            heuristics = registry.names("heuristic")
            if self.teacher not in heuristics:
                raise ValueError(f"train parameter teacher must be a heuristic ({', '.join(heuristics)}), "
                                 f"got {self.teacher!r}")
        elif self.distill_coef > 0:
            raise ValueError("train parameter distill_coef > 0 needs a teacher")

    @property
    def distills(self) -> bool:
        """Reinforcement learning carries the distillation term (the env then labels every step
        with the teacher's action)."""
        return self.teacher is not None and self.distill_coef > 0


def check_train_params(algo: str, params: dict[str, Any] | None) -> TrainParams:
    """``TrainParams`` of the learned method ``algo`` (its registry defaults, then ``params``).

    Unknown keys raise ``TypeError`` naming them, bad values ``ValueError``.
    """
    spec = registry.get(algo)
    if not spec.learned:
        raise ValueError(f"{algo} is a heuristic, not a learned method")
    try:
        return spec.make_params(params)
    except (TypeError, ValueError) as exc:
        raise type(exc)(f"{algo}: {exc}") from None


def build_model(algo: str, venv, params: TrainParams, seed: int | None = None, verbose: int = 0,
                device: str = "cpu", tensorboard_log: str | None = None):
    """The SB3 algorithm object for the learned method ``algo`` on ``venv``."""
    from uav_marl.policies import policy_kwargs

    spec = registry.get(algo)
    p = params
    return spec.algorithm_class()(
        spec.policy_class(), venv, policy_kwargs=policy_kwargs(p, spec.centralised, spec.recurrent),
        learning_rate=p.learning_rate, n_steps=p.n_steps, batch_size=p.batch_size, n_epochs=p.n_epochs,
        gamma=p.gamma, gae_lambda=p.gae_lambda, clip_range=p.clip_range, clip_range_vf=p.clip_range_vf,
        ent_coef=p.ent_coef, vf_coef=p.vf_coef, max_grad_norm=p.max_grad_norm, seed=seed, verbose=verbose,
        device=device, tensorboard_log=tensorboard_log,
    )


def make_training_env(config: ScenarioConfig, algo: str, params: TrainParams):
    from stable_baselines3.common.vec_env import VecNormalize

    from uav_marl.vec_env import make_vec_env

    venv = make_vec_env(config, params.n_envs, include_state=registry.get(algo).centralised,
                        teacher=params.teacher if params.distills else None)
    if params.normalize_reward:
        venv = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=params.gamma)
    return venv


# ---------------------------------------------------------------------------------- prediction
def policy_predictor(model, algo: str, obs_size: int):
    """The policy of an SB3 model being trained (or loaded) as a batched harness predictor."""
    from uav_marl.policies import PolicyPredictor

    channels = model.observation_space["obs"].shape[0]
    return PolicyPredictor(model.policy, algo, registry.get(algo).recurrent, obs_size, device=model.device,
                           channels=channels)


EVAL_METRICS = ("mean_uav_return", "observation_rate", "exploration_rate", "colocated_fraction", "distinct_cells",
                "uavs_per_observed_target")


def evaluate_policy(predictor, algo: str, config: ScenarioConfig, seeds: Sequence[int],
                    action_mode: str) -> dict[str, float]:
    """Means over the episodes of ``seeds`` (run in lockstep): return per UAV, rates, diagnostics."""
    rows = run_episodes(predictor, config, seeds, method=algo, action_mode=action_mode)
    return {key: float(np.nanmean([r[key] for r in rows])) for key in EVAL_METRICS}


# ---------------------------------------------------------------------------------- runs
CURVE_FIELDS = ("env_steps", "agent_steps", "source", "action_mode", "episodes", "mean_uav_return",
                "observation_rate", "exploration_rate", "entropy", "wall_seconds")
#: ``source`` of a learning-curve row: periodic evaluation on fixed seeds, the training rollouts, or
#: the teacher of an imitation run on the evaluation seeds (its return on the run's own reward, so
#: a run shows when it falls below its own start).
CURVE_SOURCES = ("eval", "rollout", "teacher")


def run_name(scenario: str, algo: str, seed: int) -> str:
    return f"{scenario}__{algo}__{seed}"


@dataclass
class RunSpec:
    algo: str
    scenario: str = "train"
    seed: int = 0
    timesteps: int = 100_000  # environment steps
    out: str = "runs/train"
    params: dict[str, Any] = dataclasses.field(default_factory=dict)
    eval_every: int = 10_000  # environment steps
    eval_episodes: int = 5
    final_eval_episodes: int = 10
    checkpoint_every: int = 10_000  # environment steps
    keep_checkpoints: int | None = None  # the newest N checkpoints are kept (None: all)
    overrides: dict[str, Any] = dataclasses.field(default_factory=dict)  # ScenarioConfig fields
    eval_modes: tuple[str, ...] = ACTION_MODES
    device: str = "cpu"
    tensorboard: str | None = None  # a folder for SB3's TensorBoard logs (``tensorboard_log``)

    def __post_init__(self) -> None:
        registry.get(self.algo)
        if self.device not in ("auto", "cpu", "cuda"):
            raise ValueError(f"device must be auto, cpu or cuda, got {self.device!r}")
        if self.scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {self.scenario!r}; choose from {', '.join(SCENARIOS)}")
        for name in ("timesteps", "eval_every", "eval_episodes", "final_eval_episodes", "checkpoint_every",
                     "keep_checkpoints"):
            value = getattr(self, name)
            if name == "keep_checkpoints" and value is None:
                continue
            least = 0 if name == "timesteps" else 1  # 0 environment steps: imitation only
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < least:
                raise ValueError(f"{name.replace('_', '-')} must be an integer >= {least}, got {value!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or not 0 <= self.seed < 2**32:
            raise ValueError(f"seed must be an integer in 0..2^32 - 1 (SB3 seeds numpy with it), got {self.seed!r}")
        for mode in self.eval_modes:
            if mode not in ACTION_MODES:
                raise ValueError(f"action mode must be one of {', '.join(ACTION_MODES)}, got {mode!r}")

    @property
    def directory(self) -> Path:
        return Path(self.out) / run_name(self.scenario, self.algo, self.seed)

    def config(self) -> ScenarioConfig:
        """The scenario, then the method's ``overrides`` (its training variant), then the run's."""
        overrides = {**registry.get(self.algo).overrides, **self.overrides}
        config = get_scenario(self.scenario)
        return config.replace(**overrides) if overrides else config


def _mean(values) -> float:
    return float(np.mean(values)) if len(values) else float("nan")


class TrainingStopped(Exception):
    """A callback stopped training early (``_on_step`` returned False): e.g. a pruned trial."""


class _EnvStepCallback(BaseCallback):
    """Base of the run's callbacks: counts environment steps (``num_timesteps`` is agent steps)."""

    def __init__(self, spec: RunSpec, config: ScenarioConfig):
        super().__init__()
        self.spec, self.config, self.n_uavs = spec, config, config.n_uavs

    @property
    def env_steps(self) -> int:
        return self.num_timesteps // self.n_uavs


class ProgressCallback(_EnvStepCallback):
    """A tqdm bar in environment steps, and the NaN guard: after each update and before the next
    forward pass (a NaN policy would crash it), a non-finite loss raises ``FloatingPointError``."""

    def __init__(self, spec: RunSpec, config: ScenarioConfig, bar=None):
        super().__init__(spec, config)
        self.bar = bar

    def _on_step(self) -> bool:
        if self.bar is not None:
            self.bar.n = min(self.env_steps, self.spec.timesteps)
            self.bar.set_postfix(agent_steps=self.num_timesteps, refresh=False)
            self.bar.refresh()
        return True

    def _on_rollout_start(self) -> None:
        loss = self.model.logger.name_to_value.get("train/loss")
        if loss is not None and not math.isfinite(loss):
            raise FloatingPointError(f"training loss became {loss} at {self.env_steps} env steps")


class RolloutCurveCallback(_EnvStepCallback):
    """Learning-curve rows of the training rollouts themselves (source ``rollout``): per-UAV return
    and the rates of the episodes the learner just collected (sampled actions), and the policy's
    entropy in the update before them (``-train/entropy_loss``)."""

    def __init__(self, spec: RunSpec, config: ScenarioConfig, curve_path: Path):
        super().__init__(spec, config)
        self.curve_path = curve_path
        self.started = time.perf_counter()
        self._episodes: list[dict[str, float]] = []

    def _on_step(self) -> bool:
        for info in self.locals.get("infos", ()):
            m = info.get("episode_metrics")
            if m is not None:
                self._episodes.append(m)
        return True

    def _on_rollout_end(self) -> None:
        if not self._episodes:
            return
        episodes, self._episodes = self._episodes, []
        entropy_loss = self.model.logger.name_to_value.get("train/entropy_loss")
        row = {"env_steps": self.env_steps, "agent_steps": self.num_timesteps, "source": "rollout",
               "action_mode": "sample", "episodes": len(episodes) // self.n_uavs,
               "entropy": float("nan") if entropy_loss is None else -float(entropy_loss),
               "wall_seconds": time.perf_counter() - self.started}
        for key in ("mean_uav_return", "observation_rate", "exploration_rate"):
            row[key] = _mean([e[key] for e in episodes])
        append_curve(self.curve_path, row)


class EvaluationCallback(_EnvStepCallback):
    """Every ``eval_every`` environment steps: the policy on fixed seeds (``EVAL_SEED_BASE + k``) in
    each action mode, one learning-curve row per mode (source ``eval``). Subclasses react in
    ``on_evaluation`` and return False to stop training (``tuning.study.TrialEvalCallback``)."""

    def __init__(self, spec: RunSpec, config: ScenarioConfig, curve_path: Path, start_steps: int = 0):
        super().__init__(spec, config)
        self.curve_path = curve_path
        self.eval_seeds = [EVAL_SEED_BASE + k for k in range(spec.eval_episodes)]
        self.next_eval = (start_steps // spec.eval_every + 1) * spec.eval_every
        self.started = time.perf_counter()
        self.last: tuple[int, dict[str, dict[str, float]]] | None = None

    def _on_step(self) -> bool:
        if self.env_steps >= self.next_eval:
            self.next_eval += self.spec.eval_every
            return self.evaluate(self.env_steps)
        return True

    def evaluate(self, env_steps: int) -> bool:
        predictor = policy_predictor(self.model, self.spec.algo, self.config.obs_size)
        results = {}
        for mode in self.spec.eval_modes:
            m = evaluate_policy(predictor, self.spec.algo, self.config, self.eval_seeds, mode)
            results[mode] = m
            append_curve(self.curve_path, {
                "env_steps": env_steps, "agent_steps": env_steps * self.n_uavs, "source": "eval",
                "action_mode": mode, "episodes": len(self.eval_seeds), "entropy": float("nan"),
                "wall_seconds": time.perf_counter() - self.started, **m})
        self.last = (env_steps, results)
        return self.on_evaluation(env_steps, results)

    def on_evaluation(self, env_steps: int, results: dict[str, dict[str, float]]) -> bool:
        """Called after every evaluation; return False to stop training."""
        return True


class CheckpointCallback(_EnvStepCallback):
    """Model and reward normaliser every ``checkpoint_every`` environment steps (``save_checkpoint``;
    SB3's own ``CheckpointCallback`` counts agent steps per call and writes in place)."""

    def __init__(self, spec: RunSpec, config: ScenarioConfig, start_steps: int = 0):
        super().__init__(spec, config)
        self.next_ckpt = (start_steps // spec.checkpoint_every + 1) * spec.checkpoint_every

    def _on_step(self) -> bool:
        if self.env_steps >= self.next_ckpt:
            self.next_ckpt += self.spec.checkpoint_every
            save_checkpoint(self.model, self.spec.directory / "checkpoints", self.env_steps,
                            keep=self.spec.keep_checkpoints)
        return True


def append_curve(path: Path, row: dict[str, Any]) -> None:
    """One learning-curve row, appended and flushed (a header first in a new file)."""
    import csv

    new = not path.exists() or path.stat().st_size == 0
    with open(path, "a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CURVE_FIELDS, lineterminator="\n")
        if new:
            w.writeheader()
        w.writerow({k: row.get(k, "") for k in CURVE_FIELDS})


def save_checkpoint(model, directory: Path, env_steps: int, keep: int | None = None) -> Path:
    """``model_{env_steps}.zip`` (+ the reward normaliser), each written then renamed into place;
    the normaliser first, so a checkpoint that exists always has its normaliser. ``keep``: then
    delete all but the newest ``keep`` checkpoints (small run folders that can be committed)."""
    from stable_baselines3.common.vec_env import VecNormalize

    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"model_{env_steps:09d}.zip"
    env = model.get_env()
    if isinstance(env, VecNormalize):
        tmp_norm = directory / f".tmp_vecnormalize_{env_steps:09d}.pkl"
        env.save(tmp_norm)
        tmp_norm.replace(directory / f"vecnormalize_{env_steps:09d}.pkl")
    tmp = directory / f".tmp_model_{env_steps:09d}.zip"
    model.save(tmp)
    tmp.replace(path)
    if keep is not None:
        for old, steps in checkpoints(directory)[keep:]:
            old.unlink(missing_ok=True)
            (directory / f"vecnormalize_{steps:09d}.pkl").unlink(missing_ok=True)
    return path


def checkpoints(directory: Path) -> list[tuple[Path, int]]:
    """The run's checkpoints, newest first."""
    found = []
    for path in directory.glob("model_*.zip"):
        try:
            found.append((path, int(path.stem.split("_")[1])))
        except (IndexError, ValueError):
            continue
    return sorted(found, key=lambda c: -c[1])


def latest_checkpoint(directory: Path) -> tuple[Path, int] | None:
    found = checkpoints(directory)
    return found[0] if found else None


def _load_checkpoint(run_dir: Path, algo: str, venv, normalize: bool, device: str):
    """The newest checkpoint that loads (with its normaliser when the run normalises rewards);
    damaged ones are reported and skipped. Returns ``(model, env_steps, venv)`` or ``None``."""
    from stable_baselines3.common.vec_env import VecNormalize

    for path, steps in checkpoints(run_dir / "checkpoints"):
        norm = run_dir / "checkpoints" / f"vecnormalize_{steps:09d}.pkl"
        if normalize and not norm.exists():
            print(f"{run_dir.name}: checkpoint at {steps} env steps has no normaliser ({norm.name}); "
                  "falling back to an earlier one", file=sys.stderr)
            continue
        try:
            env = VecNormalize.load(norm, venv.venv) if normalize else venv
            model = registry.get(algo).algorithm_class().load(path, env=env, device=device)
        except Exception as exc:  # a truncated or corrupted file
            print(f"{run_dir.name}: checkpoint {path.name} does not load ({type(exc).__name__}); "
                  "falling back to an earlier one", file=sys.stderr)
            continue
        return model, steps, env
    return None


def train(spec: RunSpec, command_line: str | None = None, resume: bool = False, progress: bool = True,
          threads: int | None = 1, evaluation_class: type[EvaluationCallback] = EvaluationCallback,
          evaluation_kwargs: dict[str, Any] | None = None, callbacks: Sequence[BaseCallback] = ()):
    """Train one run; returns the final evaluation ``{action_mode: metrics}``
    (``final_eval_episodes`` episodes on fixed seeds in each mode).

    The run's callbacks (progress and NaN guard, rollout curve, periodic evaluation, checkpoints,
    then ``callbacks``) are composed with SB3's ``CallbackList``; ``evaluation_class`` (with
    ``evaluation_kwargs``) may replace the evaluation, e.g. by the tuner's pruning one. A callback
    that stops training early raises ``TrainingStopped``. ``threads``: torch / BLAS threads of this
    process (default 1; ``None`` leaves them as they are).
    """
    from stable_baselines3.common.callbacks import CallbackList
    from tqdm import tqdm

    if threads is not None:
        limit_threads(threads)
    if spec.tensorboard is not None:
        try:
            import tensorboard  # noqa: F401  (SB3 writes through torch's SummaryWriter, which needs it)
        except ImportError:
            raise UsageError("--tensorboard needs the tensorboard package: pip install -e '.[tensorboard]'") from None
    params = check_train_params(spec.algo, spec.params)
    if spec.timesteps == 0 and params.teacher is None:
        raise UsageError(f"{spec.algo}: 0 environment steps means imitation only, which needs a teacher "
                         "(--teacher HEURISTIC)")
    config = spec.config()
    run_dir = spec.directory
    final_path = run_dir / "model.zip"
    curve_path = run_dir / "learning_curve.csv"
    meta_path = run_dir / "run.json"
    if run_dir.exists() and not resume and any(run_dir.iterdir()):
        raise UsageError(f"{run_dir} exists; pass --resume to continue it or choose another --out/--seed")
    if resume and meta_path.exists():
        _check_same_run(meta_path, spec, params)
    if resume and final_path.exists() and (run_dir / "final_eval.json").exists():
        # (a run extended to a larger budget by ``_check_same_run`` has its final evaluation set aside)
        print(f"{run_dir}: already finished")
        return json.loads((run_dir / "final_eval.json").read_text())
    run_dir.mkdir(parents=True, exist_ok=True)
    n_uavs = config.n_uavs

    venv = make_training_env(config, spec.algo, params)
    start_steps = 0
    loaded = _load_checkpoint(run_dir, spec.algo, venv, params.normalize_reward, spec.device) if resume else None
    if loaded is not None:
        model, start_steps, venv = loaded
        _truncate_curve(curve_path, start_steps)
        print(f"resuming {run_dir.name} from {start_steps} env steps")
    else:
        if resume and checkpoints(run_dir / "checkpoints"):
            raise UsageError(f"{run_dir}: no checkpoint loads; remove {run_dir} to start the run again")
        if resume and meta_path.exists():
            print(f"{run_dir.name}: no checkpoint to resume from; starting from 0 environment steps", file=sys.stderr)
        if curve_path.exists():
            curve_path.unlink()
        model = build_model(spec.algo, venv, params, seed=spec.seed, device=spec.device,
                            tensorboard_log=spec.tensorboard)
        if params.teacher is not None:  # imitation first; the clone is checkpoint 0
            _write_json(run_dir / "imitation.json", warm_start(model, spec, config, params, progress))
            save_checkpoint(model, run_dir / "checkpoints", 0, keep=spec.keep_checkpoints)
    per_rollout = params.n_envs * params.n_steps
    if not meta_path.exists():
        meta = {
            "algo": spec.algo, "scenario": spec.scenario, "seed": spec.seed, "timesteps_env": spec.timesteps,
            "timesteps_agent": spec.timesteps * n_uavs, "rollout_env_steps": params.n_envs * params.n_steps,
            # SB3 collects whole rollouts: the run takes the budget up to the next rollout.
            "timesteps_env_run": -(-spec.timesteps // per_rollout) * per_rollout,
            "eval_modes": list(spec.eval_modes), **{name: getattr(spec, name) for name in CADENCE_DEFAULTS},
            "config": config.to_dict(), "params": dataclasses.asdict(params),
            "command_line": command_line or shlex.join(sys.argv), "versions": _versions(),
        }
        _write_json(meta_path, meta)

    bar = tqdm(total=spec.timesteps, initial=start_steps, desc=f"{spec.algo} seed {spec.seed}", unit="env step",
               disable=not progress)
    evaluation = evaluation_class(spec, config, curve_path, start_steps, **(evaluation_kwargs or {}))
    safeguards = []
    if params.critic_warmup:  # first, so the actor is thawed before the distillation's first pass
        from uav_marl.imitation import CriticWarmupCallback

        safeguards.append(CriticWarmupCallback(params.critic_warmup, n_uavs))
    if params.distills:
        from uav_marl.imitation import DistillationCallback

        safeguards.append(DistillationCallback(params.distill_coef, params.distill_until, params.distill_epochs,
                                               n_uavs, params.batch_size))
    callback = CallbackList([ProgressCallback(spec, config, bar), RolloutCurveCallback(spec, config, curve_path),
                             evaluation, CheckpointCallback(spec, config, start_steps), *safeguards, *callbacks])
    # Whole rollouts: SB3 stops after the rollout that reaches the budget; ask for exactly that.
    target = -(-spec.timesteps // per_rollout) * per_rollout
    remaining = max(target - start_steps, 0) * n_uavs
    try:
        if start_steps == 0:
            if loaded is not None:  # resumed from the clone (checkpoint 0): its rows are redone
                _truncate_curve(curve_path, -1)
            evaluation.init_callback(model)
            if params.teacher is not None:
                teacher_curve_row(params.teacher, config, evaluation.eval_seeds, curve_path)
            evaluation.evaluate(0)
        if remaining:
            model.tensorboard_log = spec.tensorboard  # a resumed model logs where this run says
            model.learn(total_timesteps=remaining, callback=callback, reset_num_timesteps=start_steps == 0,
                        progress_bar=False, tb_log_name=run_dir.name)
    finally:
        bar.close()
    if remaining and model.num_timesteps // n_uavs >= target:  # where a longer budget would resume
        save_checkpoint(model, run_dir / "checkpoints", model.num_timesteps // n_uavs, keep=spec.keep_checkpoints)
    if model.num_timesteps // n_uavs < target:
        venv.close()
        raise TrainingStopped(f"{run_dir.name}: stopped by a callback at {model.num_timesteps // n_uavs} env steps")
    final = final_evaluation(model, spec.algo, config, spec.final_eval_episodes, spec.eval_modes)
    tmp = run_dir / ".model.tmp.zip"
    model.save(tmp)
    tmp.replace(final_path)
    export_run_policy(model, spec, config, params, final)
    _write_json(run_dir / "final_eval.json", final)
    venv.close()
    return final


def warm_start(model, spec: RunSpec, config: ScenarioConfig, params: TrainParams, progress: bool = False) -> dict:
    """Behaviour cloning of ``model.policy`` on ``params.bc_episodes`` demonstrations of
    ``params.teacher`` (``uav_marl.imitation``); returns what ``imitation.json`` records."""
    from uav_marl.imitation import clone, collect_demonstrations, demo_seeds

    seeds = demo_seeds(spec.seed, params.bc_episodes)
    demos = collect_demonstrations(params.teacher, config, seeds, progress=progress)
    stats = clone(model.policy, demos, params.bc_epochs, params.bc_batch_size, params.bc_learning_rate,
                  seed=spec.seed, progress=progress)
    return {"teacher": params.teacher, "demo_seeds": [seeds[0], seeds[-1]], "demo_seconds": demos.seconds,
            "teacher_on_demos": demos.summary(), "clone": stats}


def teacher_curve_row(teacher: str, config: ScenarioConfig, seeds: Sequence[int], curve_path: Path) -> dict:
    """The teacher on the evaluation seeds, on the run's own reward: a ``teacher`` curve row."""
    from uav_marl.rollout import NATIVE_MODE

    started = time.perf_counter()
    m = evaluate_policy(registry.get(teacher).make_predictor(), teacher, config, seeds, NATIVE_MODE)
    row = {"env_steps": 0, "agent_steps": 0, "source": "teacher", "action_mode": NATIVE_MODE,
           "episodes": len(seeds), "entropy": float("nan"), "wall_seconds": time.perf_counter() - started, **m}
    append_curve(curve_path, row)
    return row


#: A run's evaluation and checkpoint cadence (``run.json`` records it; a resume keeps it).
CADENCE_DEFAULTS = {"eval_every": 10_000, "eval_episodes": 5, "checkpoint_every": 10_000}


def _check_same_run(meta_path: Path, spec: RunSpec, params: TrainParams) -> None:
    """A resume must continue the run that was started: same algorithm, scenario, parameters."""
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise UsageError(f"{meta_path} cannot be read ({exc}); remove the run folder to start again") from None
    saved = meta.get("params", {})
    ours = dataclasses.asdict(params)
    changed = sorted(k for k in ours if k in saved and saved[k] != ours[k])
    if meta.get("algo") != spec.algo or meta.get("scenario") != spec.scenario or changed:
        raise UsageError(f"{meta_path.parent} was started with other settings "
                         f"({', '.join(changed) or 'algorithm/scenario'}); resume it with the same ones")
    for name in CADENCE_DEFAULTS:  # the learning curve keeps one spacing
        if name in meta and meta[name] != getattr(spec, name):
            raise UsageError(f"{meta_path.parent} was started with --{name.replace('_', '-')} {meta[name]}; "
                             f"resume it with the same (or omit the flag), got {getattr(spec, name)}")
    saved_steps = meta.get("timesteps_env")
    if isinstance(saved_steps, int) and 0 < saved_steps < spec.timesteps:
        _extend_run(meta_path, meta, spec, params)
    elif saved_steps != spec.timesteps:
        raise UsageError(f"{meta_path.parent} was started for {saved_steps} environment steps; resume it "
                         f"with --timesteps {saved_steps} (or omit --timesteps), or a larger budget to extend it")


def _extend_run(meta_path: Path, meta: dict, spec: RunSpec, params: TrainParams) -> None:
    """A resume with a larger budget: the run continues from its last checkpoint to ``spec.timesteps``
    (``run.json`` records each budget in ``extended``; a finished run's ``final_eval.json`` is kept
    as ``final_eval_{steps}.json``). Learning rate and clip are constant, so nothing else depends on
    the budget."""
    run_dir = meta_path.parent
    old = meta["timesteps_env"]
    final = run_dir / "final_eval.json"
    if final.exists():
        final.replace(run_dir / f"final_eval_{old}.json")
    per_rollout = params.n_envs * params.n_steps
    meta["extended"] = [*meta.get("extended", []), {"from": old, "to": spec.timesteps}]
    meta["timesteps_env"], meta["timesteps_agent"] = spec.timesteps, spec.timesteps * spec.config().n_uavs
    meta["timesteps_env_run"] = -(-spec.timesteps // per_rollout) * per_rollout
    _write_json(meta_path, meta)
    print(f"{run_dir.name}: extending the run from {old} to {spec.timesteps} environment steps", file=sys.stderr)


def _write_json(path: Path, data: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=2, default=str) + "\n")
    tmp.replace(path)


def export_run_policy(model, spec: RunSpec, config: ScenarioConfig, params: TrainParams, final: dict) -> Path:
    """The run's policy in the shipped format (``policy.pt`` + ``policy.json`` in the run folder)."""
    from uav_marl.policies import export_policy

    method = registry.get(spec.algo)
    meta = {"method": spec.algo, "algo": spec.algo, "recurrent": method.recurrent, "centralised": method.centralised,
            "obs_size": config.obs_size, "obs_channels": observation_channels(config),
            "params": dataclasses.asdict(params), "scenario": spec.scenario, "overrides": dict(spec.overrides),
            "seed": spec.seed, "timesteps_env": spec.timesteps, "run": spec.directory.name, "final_eval": final}
    pt, _ = export_policy(model.policy, spec.directory / "policy", meta)
    return pt


def ship_run(run_dir: Path, algo: str, seed: int, target_dir: Path | None = None) -> Path:
    """Copy a finished run's shipped-format policy to ``models/<algo>/seed_<seed>.{pt,json}``."""
    import shutil

    target = (target_dir or models_dir()) / algo / f"seed_{seed}"
    target.parent.mkdir(parents=True, exist_ok=True)
    for suffix in (".pt", ".json"):
        src = run_dir / f"policy{suffix}"
        if not src.exists():
            raise UsageError(f"{run_dir} has no {src.name}; is the run finished?")
        tmp = target.with_name(f".{target.name}{suffix}.tmp")
        shutil.copyfile(src, tmp)
        tmp.replace(target.with_suffix(suffix))
    return target.with_suffix(".json")


def final_evaluation(model, algo: str, config: ScenarioConfig, episodes: int,
                     modes: Sequence[str] = ACTION_MODES) -> dict[str, dict[str, float]]:
    """``{action_mode: metrics}`` over ``episodes`` fixed seeds (``FINAL_SEED_BASE + k``)."""
    seeds = [FINAL_SEED_BASE + k for k in range(episodes)]
    predictor = policy_predictor(model, algo, config.obs_size)
    return {mode: evaluate_policy(predictor, algo, config, seeds, mode) for mode in modes}


def _truncate_curve(path: Path, env_steps: int) -> None:
    """Drop learning-curve rows past a checkpoint we resume from (they will be redone)."""
    import pandas as pd

    if not path.exists():
        return
    df = pd.read_csv(path)
    df = df[df["env_steps"] <= env_steps]
    tmp = path.with_name(f".{path.name}.tmp")
    df.to_csv(tmp, index=False, lineterminator="\n")
    tmp.replace(path)


def _versions() -> dict[str, str]:
    import importlib.metadata as md

    out = {}
    for pkg in ("stable-baselines3", "sb3-contrib", "supersuit", "pettingzoo", "gymnasium", "torch", "numpy"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:  # pragma: no cover
            out[pkg] = "missing"
    return out


# ---------------------------------------------------------------------------------- commands
def _train(args) -> None:
    from uav_marl.evaluation import load_params_file

    params = load_params_file(args.params, [args.algo]).get(args.algo, {}) if args.params else {}
    if args.teacher is not None:
        params["teacher"] = args.teacher
    if args.bc_episodes is not None:
        params["bc_episodes"] = args.bc_episodes
    check_train_params(args.algo, params)
    run_json = Path(args.out) / run_name(args.scenario, args.algo, args.seed) / "run.json"
    saved: dict[str, Any] = {}
    if args.resume:  # what was started, with the flags given here laid over it (a conflict is refused)
        if not run_json.exists():
            raise UsageError(f"--resume: {run_json.parent} holds no run (no run.json); check --algo, --scenario, "
                             "--seed and --out, or drop --resume to start a new run")
        try:
            saved = json.loads(run_json.read_text())
            fields = {f.name for f in dataclasses.fields(TrainParams)}
            params = {**{k: v for k, v in saved["params"].items() if k in fields}, **params}
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, AttributeError, TypeError) as exc:
            raise UsageError(f"{run_json} cannot be read ({type(exc).__name__}: {exc}); remove the run folder "
                             "to start again") from None
    default = registry.get(args.algo).timesteps
    timesteps = args.timesteps if args.timesteps is not None else saved.get(
        "timesteps_env", 100_000 if default is None else default)
    cadence = {name: getattr(args, name) if getattr(args, name) is not None else saved.get(name, value)
               for name, value in CADENCE_DEFAULTS.items()}
    spec = RunSpec(args.algo, args.scenario, args.seed, timesteps, args.out, params, **cadence,
                   keep_checkpoints=args.keep_checkpoints, device=args.device, tensorboard=args.tensorboard)
    final = train(spec, resume=args.resume, threads=args.threads)
    for mode, m in final.items():
        print(f"{spec.directory} [{mode}]: episode reward per UAV {m['mean_uav_return']:.1f}, observation rate "
              f"{m['observation_rate']:.3f}, exploration rate {m['exploration_rate']:.3f} "
              f"({spec.final_eval_episodes} episodes)")
    if args.ship:
        target = ship_run(spec.directory, args.algo, args.seed)
        print(f"shipped as {target} (+ .pt)")


def add_commands(sub) -> None:
    t = sub.add_parser("train", help="train IPPO / recurrent IPPO / MAPPO / recurrent MAPPO",
                       description="Train a learned method with parameter sharing on a scenario.",
                       epilog="example: uav-marl train --algo mappo --timesteps 100000 --seed 0 --ship")
    t.add_argument("--algo", required=True, choices=registry.names("learned"), help="learned method")
    t.add_argument("--scenario", default="train", choices=list(SCENARIOS), help="scenario name")
    t.add_argument("--timesteps", type=int, default=None,
                   help="environment steps (each = n_uavs agent steps; 0 = imitation only, with a teacher); "
                        "default the method's (100000 for the paper's four), or the run's own on --resume; "
                        "a larger one on --resume extends the run")
    t.add_argument("--teacher", default=None, choices=registry.names("heuristic"),
                   help="clone this heuristic's demonstrations before reinforcement learning (uav_marl.imitation)")
    t.add_argument("--bc-episodes", type=int, default=None,
                   help="demonstration episodes of the teacher (default 160)")
    t.add_argument("--seed", type=int, default=0, help="first episode seed (episode k uses seed + k)")
    t.add_argument("--out", default="runs/train", help="folder of run folders")
    t.add_argument("--params", default=None, help="JSON file of TrainParams (e.g. from uav-marl tune)")
    t.add_argument("--resume", action="store_true", help="continue from the last checkpoint")
    t.add_argument("--eval-every", type=int, default=None,
                   help="environment steps between evaluations (default 10000, or the run's own on --resume)")
    t.add_argument("--eval-episodes", type=int, default=None,
                   help="episodes per periodic evaluation (default 5, or the run's own on --resume)")
    t.add_argument("--checkpoint-every", type=int, default=None,
                   help="environment steps between checkpoints (default 10000, or the run's own on --resume)")
    t.add_argument("--tensorboard", default=None, metavar="DIR",
                   help="write SB3's TensorBoard logs (losses, imitation/*) under DIR (needs the tensorboard extra)")
    t.add_argument("--keep-checkpoints", type=int, default=None,
                   help="keep only the newest N checkpoints (small run folders to commit; default: all)")
    t.add_argument("--threads", type=int, default=1, help="torch and BLAS threads")
    t.add_argument("--device", default="cpu", choices=("auto", "cpu", "cuda"),
                   help="torch device (auto = CUDA when torch sees it)")
    t.add_argument("--ship", action="store_true", help="copy the final policy to results/models/ALGO/seed_SEED")
    t.set_defaults(func=_train)
