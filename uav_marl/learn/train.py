"""Learned baselines with parameter sharing: IPPO, recurrent IPPO, MAPPO, recurrent MAPPO.

All agents of all environment copies are slots of one SB3 vector env (``uav_marl.envs.vec_env``) and
share one network (``uav_marl.policy.networks``). Budgets are given in *environment* steps, as in the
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
import shlex
import sys
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from uav_marl.common.errors import UsageError
from uav_marl.common.locks import FileLock
from uav_marl.common.paths import models_dir
from uav_marl.common.threads import limit_threads
from uav_marl.learn.runs import (  # noqa: F401  (re-exported: the run's parameters and files live in uav_marl.learn.runs)
    CADENCE_DEFAULTS,
    CURVE_FIELDS,
    CURVE_SOURCES,
    EVAL_METRICS,
    EVAL_SEED_BASE,
    FINAL_SEED_BASE,
    LAYOUTS,
    STAGES,
    RunFolder,
    RunSpec,
    TrainingStopped,
    TrainParams,
    append_curve,
    check_train_params,
    checkpoints,
    env_steps_of,
    evaluate_policy,
    latest_checkpoint,
    policy_predictor,
    run_name,
    save_checkpoint,
    whole_rollouts,
    write_json,
)
from uav_marl.methods import registry
from uav_marl.sim.config import SCENARIOS, ScenarioConfig
from uav_marl.sim.grid import observation_channels
from uav_marl.sim.rollout import ACTION_MODES


def build_model(algo: str, venv, params: TrainParams, seed: int | None = None, verbose: int = 0,
                device: str = "cpu", tensorboard_log: str | None = None):
    """The SB3 algorithm object for the learned method ``algo`` on ``venv``."""
    from uav_marl.policy.networks import policy_kwargs

    spec = registry.get(algo)
    p = params
    return spec.algorithm_class()(
        spec.policy_class(), venv, policy_kwargs=policy_kwargs(p, spec.centralised, spec.recurrent),
        learning_rate=p.learning_rate, n_steps=p.n_steps, batch_size=p.batch_size, n_epochs=p.n_epochs,
        gamma=p.gamma, gae_lambda=p.gae_lambda, clip_range=p.clip_range, clip_range_vf=p.clip_range_vf,
        ent_coef=p.ent_coef, vf_coef=p.vf_coef, max_grad_norm=p.max_grad_norm, seed=seed, verbose=verbose,
        device=device, tensorboard_log=tensorboard_log,
    )


def check_training_size(algo: str, config: ScenarioConfig, params: TrainParams, run_folder: Path | None = None,
                        demonstrations: bool = True) -> int:
    """Refuse, before anything is allocated, a run whose environment copies, rollout buffer,
    network (with its gradients and Adam's two moments) or minibatch would not fit the memory
    budget (``uav_marl.common.memory``), or whose demonstrations would not fit the disk of ``run_folder``
    (where they are streamed; None: in memory; ``demonstrations=False``: none are collected, as when
    the clone is already checkpoint 0), naming the field. Returns the estimated bytes."""
    import math

    from gymnasium import spaces

    from uav_marl.common.memory import check_fits, check_world, world_bytes
    from uav_marl.envs.vec_env import training_observation_space
    from uav_marl.policy.networks import parameter_shapes, policy_kwargs

    spec = registry.get(algo)
    c, p = config, params
    if p.teacher is not None and demonstrations:
        from uav_marl.learn.imitation import check_demonstrations

        check_demonstrations(c, p.bc_episodes, folder=run_folder, point_episodes=p.bc_point_episodes)
    filtered = c.belief_filter != "none"
    check_world(c.n_uavs, c.width, c.height, filtered, copies=p.n_envs, copies_field="TrainParams.n_envs")
    space = training_observation_space(c, spec.centralised, p.distills)
    floats = sum(math.prod(s.shape) for s in space.spaces.values())
    slots = p.n_envs * c.n_uavs
    # SB3's buffer: each key as float32, plus actions, rewards, returns, starts, values, log-probs,
    # advantages (and the recurrent policies' four LSTM states per slot and step).
    per_step = 4 * (floats + 7 + (4 * p.lstm_hidden if spec.recurrent else 0))
    buffer = float(p.n_steps) * slots * per_step
    total = world_bytes(c.n_uavs, c.width, c.height, filtered, p.n_envs) + buffer
    check_fits(total, "TrainParams.n_steps x n_envs", f"a rollout buffer of {p.n_steps:,} steps x {slots:,} slots "
                                             f"({p.n_envs} copies x {c.n_uavs} UAVs)")
    try:
        shapes = parameter_shapes(spec.policy_class(), space, spaces.Discrete(9),
                                  policy_kwargs(p, spec.centralised, spec.recurrent))
    except (RuntimeError, ValueError, OverflowError) as exc:
        raise ValueError(f"TrainParams.hidden: the network cannot be built ({type(exc).__name__}: {exc})") from None
    n_params = sum(math.prod(s) for s in shapes.values())
    total += 16.0 * n_params  # weights, gradients, Adam's two moments, float32
    check_fits(total, "TrainParams.hidden", f"a network of {n_params:,} parameters (hidden {p.hidden}, "
                                            f"channels {p.channels}) trained with Adam")
    # One minibatch through the extractors, forward and backward: each input float widened to
    # about three times the CNN's channels, kept for the backward pass.
    batch = min(p.batch_size, p.n_steps * slots)
    total += 4.0 * batch * floats * 3 * max(p.channels, 1) * 2
    check_fits(total, "TrainParams.batch_size", f"minibatches of {batch:,} transitions")
    return int(total)


def make_training_env(config: ScenarioConfig, algo: str, params: TrainParams):
    from stable_baselines3.common.vec_env import VecNormalize

    from uav_marl.envs.vec_env import make_vec_env

    venv = make_vec_env(config, params.n_envs, include_state=registry.get(algo).centralised,
                        teacher=params.teacher if params.distills else None)
    if params.normalize_reward:
        venv = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=params.gamma)
    return venv


def _load_sb3_checkpoint(path: Path, steps: int, algo: str, venv, normalize: bool, device: str):
    """An SB3 ``model_*.zip`` checkpoint of an earlier release and its pickled normaliser:
    ``(model, venv)``; raises what the files raise. ``venv=None``: the model is loaded without an
    env and the normaliser returned unattached (``init_from_run``)."""
    import pickle

    from stable_baselines3.common.vec_env import VecNormalize

    from uav_marl.policy.predictors import load_error

    norm = path.parent / f"vecnormalize_{steps:09d}.pkl"
    if normalize and not norm.exists():
        raise FileNotFoundError(f"no normaliser ({norm.name})")
    env = venv
    if normalize:
        try:
            if venv is not None:
                env = VecNormalize.load(norm, venv.venv)
            else:
                with open(norm, "rb") as f:  # VecNormalize.load without set_venv
                    env = pickle.load(f)
        except Exception as exc:  # a truncated or corrupted pickle (any error, MemoryError included)
            raise ValueError(f"normaliser {norm.name} does not load ({load_error(exc)})") from None
    try:
        model = registry.get(algo).algorithm_class().load(path, env=env if venv is not None else None, device=device)
    except Exception as exc:  # a truncated or corrupted file
        raise ValueError(f"checkpoint {path.name} does not load ({load_error(exc)})") from None
    return model, env


def restore_checkpoint(model, meta: dict[str, Any], tensors: dict[str, Any]):
    """Put a ``state_*`` checkpoint into ``model`` (freshly built for the same run): weights,
    optimizer, SB3's step count, the normaliser's statistics and every generator; the environment
    copies restart at the episodes the checkpoint recorded when ``learn`` resets them (SB3 resets
    a fresh model's env first: every copy is then at an episode's first step, as at the
    checkpoint, and the normaliser's running returns are 0 there). Returns the checkpoint's ``envs``."""
    import random

    import torch as th
    from stable_baselines3.common.vec_env import VecNormalize

    from uav_marl.envs.vec_env import base_vec_env

    model.policy.load_state_dict(tensors["policy"])  # the model is discarded if anything below fails
    model.policy.optimizer.load_state_dict(tensors["optimizer"])
    r, (version, internal, gauss) = meta["numpy_rng"], meta["python_rng"]
    numpy_state = ("MT19937", np.asarray(r["keys"], dtype=np.uint32), int(r["pos"]), int(r["has_gauss"]),
                   float(r["cached_gaussian"]))
    python_state = (int(version), tuple(int(v) for v in internal), gauss)
    torch_state = tensors["torch_rng"]
    cuda_states = tensors.get("cuda_rng")
    envs = meta.get("envs")
    if isinstance(envs, list) and not all(isinstance(e, dict) and isinstance(e.get("env"), dict)
                                          and {"entropy", "seed_stream"} <= set(e["env"]) for e in envs):
        raise ValueError("its environment states are not episode starts")
    norm = meta.get("normaliser")
    env = model.get_env()
    if isinstance(env, VecNormalize) and norm is not None:
        mean, var, count = np.float64(norm["mean"]), np.float64(norm["var"]), float(norm["count"])
    # Validated: now the env, the step count and the generators.
    model.num_timesteps = int(meta["num_timesteps"])
    if isinstance(env, VecNormalize) and norm is not None:
        env.ret_rms.mean, env.ret_rms.var, env.ret_rms.count = mean, var, count
    if isinstance(envs, list):  # every copy at an episode's first step: restart exactly there
        base_vec_env(env).restart_at_next_reset(envs)
    th.set_rng_state(torch_state)
    if cuda_states is not None and th.cuda.is_available() and len(cuda_states) == th.cuda.device_count():
        th.cuda.set_rng_state_all(list(cuda_states))
    np.random.set_state(numpy_state)
    random.setstate(python_state)
    return envs


def _load_checkpoint(run_dir: Path, algo: str, venv, params: TrainParams, device: str, seed: int | None = None,
                     tensorboard: str | None = None):
    """The newest checkpoint that loads, into a model on ``venv``: ``(model, env_steps, venv)`` or
    ``None``. Damaged ones are reported and skipped. A ``state_*`` checkpoint is restored into a
    model built as the run built its own (``restore_checkpoint``); an SB3 zip of an earlier
    release still loads, and the resume says once that it is not exact."""
    from uav_marl.envs.vec_env import base_vec_env
    from uav_marl.learn.runs import FRESH_ENVS, read_checkpoint

    for path, steps in checkpoints(run_dir / "checkpoints"):
        if path.suffix == ".json":
            try:
                meta, tensors = read_checkpoint(path)
                model = build_model(algo, venv, params, seed=seed, device=device, tensorboard_log=tensorboard)
                envs = restore_checkpoint(model, meta, tensors)
            except (ValueError, RuntimeError, KeyError, TypeError) as exc:
                base_vec_env(venv).restart_at_next_reset(None)  # nothing pending from the one that failed
                print(f"{run_dir.name}: checkpoint {path.name} does not load ({exc}); falling back to an earlier one",
                      file=sys.stderr)
                continue
            if envs is None:
                print(f"{run_dir.name}: checkpoint {path.name} was taken mid-episode; the environment copies start "
                      "new episodes, so the resume is not exact", file=sys.stderr)
            elif envs != FRESH_ENVS and not isinstance(envs, list):
                print(f"{run_dir.name}: checkpoint {path.name} has unreadable environment states; falling back",
                      file=sys.stderr)
                continue
            return model, steps, model.get_env()
        try:
            model, env = _load_sb3_checkpoint(path, steps, algo, venv, params.normalize_reward, device)
        except (FileNotFoundError, ValueError) as exc:
            print(f"{run_dir.name}: {exc}; falling back to an earlier checkpoint", file=sys.stderr)
            continue
        print(f"{run_dir.name}: resuming from {path.name}, a checkpoint of an earlier release (SB3 zip): the "
              "environment copies and generators start afresh, so the run continues close to, not exactly as, "
              "an uninterrupted one", file=sys.stderr)
        return model, steps, env
    return None


def train(spec: RunSpec, command_line: str | None = None, resume: bool = False, progress: bool = True,
          threads: int | None = 1, evaluation_class: type | None = None,
          evaluation_kwargs: dict[str, Any] | None = None, callbacks: Sequence = ()):
    """Train one run; returns the final evaluation ``{action_mode: metrics}``
    (``final_eval_episodes`` episodes on fixed seeds in each mode).

    The run's callbacks (progress and NaN guard, rollout curve, periodic evaluation, checkpoints,
    then ``callbacks``) are composed with SB3's ``CallbackList``; ``evaluation_class`` (with
    ``evaluation_kwargs``) may replace the evaluation, e.g. by the tuner's pruning one. A callback
    that stops training early raises ``TrainingStopped``. ``threads``: torch / BLAS threads of this
    process (default 1; ``None`` leaves them as they are).
    """
    from uav_marl.learn.callbacks import EvaluationCallback

    evaluation_class = evaluation_class or EvaluationCallback

    if threads is not None:
        limit_threads(threads)
    if spec.tensorboard is not None:
        try:
            import tensorboard  # noqa: F401  (SB3 writes through torch's SummaryWriter, which needs it)
        except ImportError:
            raise UsageError("--tensorboard needs the tensorboard package: pip install -e '.[tensorboard]'") from None
    params = check_train_params(spec.algo, spec.params)
    from uav_marl.policy.predictors import resolve_device

    resolve_device(spec.device)  # a device that is not there is refused here, before anything is written
    if params.improve_episodes and registry.get(spec.algo).recurrent:
        raise UsageError(f"{spec.algo}: improve_episodes > 0 (the fitted-critic step) needs a feed-forward policy; "
                         f"{spec.algo} is recurrent")
    if spec.timesteps == 0 and params.teacher is None:
        raise UsageError(f"{spec.algo}: 0 environment steps means imitation only, which needs a teacher "
                         "(--teacher HEURISTIC)")
    config = spec.config()
    if config.obs_claims and registry.get(spec.algo).recurrent:
        raise UsageError(f"{spec.algo}: obs_claims is filled as the UAVs decide in index order, one pass per UAV, "
                         "which needs a feed-forward policy; choose a method without an LSTM")
    run_dir = spec.directory
    busy = f"{run_dir} is being trained by another process; wait for it, or choose another --out or --seed"
    with FileLock(run_dir.with_name(f".{run_dir.name}.lock"), busy, error=UsageError):
        return _train_run(spec, config, params, resume, progress, command_line, evaluation_class,
                          evaluation_kwargs or {}, callbacks)


def _train_run(spec: RunSpec, config: ScenarioConfig, params, resume: bool, progress: bool,
               command_line: str | None, evaluation_class: type, evaluation_kwargs: dict[str, Any],
               callbacks: Sequence):
    """``train`` with its checks done and the run folder's lock held (one writer per run folder):
    open the run folder, then its stages in order (``uav_marl.learn.runs.STAGES``), each recorded
    in ``run.json`` when done."""
    run = _Run(spec, config, params, resume, progress, command_line, evaluation_class, evaluation_kwargs,
               callbacks)
    if run.open():
        return run.final
    try:
        for stage in STAGES:
            getattr(run, stage)()
            run.folder.mark_done(stage)
    finally:
        run.venv.close()
    write_json(run.folder.final_eval, run.final)
    return run.final


class _Run:
    """One run's plan: what its stages share (the folder, the model, the env copies, the step it
    starts from) and one method per stage, named as in ``STAGES``."""

    def __init__(self, spec: RunSpec, config: ScenarioConfig, params: TrainParams, resume: bool, progress: bool,
                 command_line: str | None, evaluation_class: type, evaluation_kwargs: dict[str, Any],
                 callbacks: Sequence):
        self.spec, self.config, self.params, self.resume, self.progress = spec, config, params, resume, progress
        self.command_line, self.callbacks = command_line, callbacks
        self.evaluation_class, self.evaluation_kwargs = evaluation_class, evaluation_kwargs
        self.folder = RunFolder(spec.directory)
        self.n_uavs = config.n_uavs
        self.target = whole_rollouts(spec.timesteps, params)  # SB3 stops after the rollout reaching the budget
        self.model = self.venv = self.loaded = self.final = None
        self.start_steps = 0
        self.bar = self.evaluation = self.progress_callback = None  # made by initial_evaluation, read by reinforce

    def open(self) -> bool:
        """Refuse what cannot run, before anything is written; True when the run is already finished
        (``self.final`` its final evaluation). Otherwise the env copies are made and, resuming, the
        newest checkpoint that loads is loaded."""
        spec, folder = self.spec, self.folder
        if folder.path.exists() and not self.resume and any(folder.path.iterdir()):
            raise UsageError(f"{folder.path} exists; pass --resume to continue it or choose another --out/--seed")
        if self.resume and folder.has_record():
            self.spec = spec = _check_same_run(folder, spec, self.params)  # refuses, writes nothing
            _record_resume(folder, spec, self.params)
        if self.resume and folder.finished():
            # (a run extended to a larger budget by ``_record_resume`` has its final evaluation set aside)
            print(f"{folder.path}: already finished")
            self.final = json.loads(folder.final_eval.read_text())
            return True
        cloning = self.params.teacher is not None and spec.init_from is None and not checkpoints(folder.checkpoints)
        try:  # what this run will allocate (and, cloning, stream to disk), before anything is written
            check_training_size(spec.algo, self.config, self.params, run_folder=folder.path, demonstrations=cloning)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        folder.path.mkdir(parents=True, exist_ok=True)
        self.venv = make_training_env(self.config, spec.algo, self.params)
        if self.resume:
            self.loaded = _load_checkpoint(folder.path, spec.algo, self.venv, self.params, spec.device, spec.seed,
                                           spec.tensorboard)
        return False

    def start(self) -> None:
        """The model: the loaded checkpoint's, or a fresh network started from another run's weights
        or cloned on the teacher (checkpoint 0); then the run's record, once."""
        from uav_marl.learn.runs import FRESH_ENVS

        spec, params, folder = self.spec, self.params, self.folder
        if self.loaded is not None:
            self.model, self.start_steps, self.venv = self.loaded
            _truncate_curve(folder.curve, self.start_steps)
            print(f"resuming {folder.name} from {self.start_steps} env steps")
        else:
            if self.resume and checkpoints(folder.checkpoints):
                raise UsageError(f"{folder.path}: no checkpoint loads; remove {folder.path} to start the run again")
            if self.resume and folder.has_record():
                print(f"{folder.name}: no checkpoint to resume from; starting from 0 environment steps",
                      file=sys.stderr)
            if folder.curve.exists():
                folder.curve.unlink()
            self.model = build_model(spec.algo, self.venv, params, seed=spec.seed, device=spec.device,
                                     tensorboard_log=spec.tensorboard)
            if spec.init_from is not None:  # another run's weights are checkpoint 0 (no cloning)
                write_json(folder.path / "init.json", init_from_run(self.model, self.venv, spec.init_from, spec.algo,
                                                                    spec.device))
                save_checkpoint(self.model, folder.checkpoints, 0, keep=spec.keep_checkpoints, envs=FRESH_ENVS)
            elif params.teacher is not None:  # imitation first; the clone is checkpoint 0
                write_json(folder.path / "imitation.json", warm_start(self.model, spec, self.config, params,
                                                                      self.progress))
                save_checkpoint(self.model, folder.checkpoints, 0, keep=spec.keep_checkpoints, envs=FRESH_ENVS)
        if not folder.has_record():
            folder.write_record(self.new_record())

    def new_record(self) -> dict[str, Any]:
        spec, params = self.spec, self.params
        return {
            "algo": spec.algo, "scenario": spec.scenario, "seed": spec.seed, "timesteps_env": spec.timesteps,
            "timesteps_agent": spec.timesteps * self.n_uavs, "rollout_env_steps": params.n_envs * params.n_steps,
            # SB3 collects whole rollouts: the run takes the budget up to the next rollout.
            "timesteps_env_run": self.target,
            "eval_modes": list(spec.eval_modes), **{name: getattr(spec, name) for name in CADENCE_DEFAULTS},
            "init_from": spec.init_from, "keep_checkpoints": spec.keep_checkpoints, "device": str(self.model.device),
            "config": self.config.to_dict(), "params": dataclasses.asdict(params),
            "command_line": self.command_line or shlex.join(sys.argv), "versions": _versions(),
            "commit": code_commit(),
        }

    def initial_evaluation(self) -> None:
        """The curve's step-0 rows (the teacher's too), for a run starting at step 0."""
        from tqdm import tqdm

        from uav_marl.learn.callbacks import ProgressCallback

        self.bar = tqdm(total=self.spec.timesteps, initial=self.start_steps, unit="env step",
                        desc=f"{self.spec.algo} seed {self.spec.seed}", disable=not self.progress)
        self.evaluation = self.evaluation_class(self.spec, self.config, self.folder.curve, self.start_steps,
                                                **self.evaluation_kwargs)
        self.progress_callback = ProgressCallback(self.spec, self.config, self.bar)
        if self.start_steps == 0:
            if self.loaded is not None:  # resumed from the clone (checkpoint 0): its rows are redone
                _truncate_curve(self.folder.curve, -1)
            self.evaluation.init_callback(self.model)
            if self.params.teacher is not None:
                teacher_curve_row(self.params.teacher, self.config, self.evaluation.eval_seeds, self.folder.curve)
            try:
                self.evaluation.evaluate(0)
            except BaseException:
                self.bar.close()
                raise

    def reinforce(self) -> None:
        """SB3's ``learn`` to the budget with the run's callbacks, then the checkpoint at the budget
        (where a longer one would resume); a callback that stopped it raises ``TrainingStopped``."""
        from stable_baselines3.common.callbacks import CallbackList

        from uav_marl.learn.callbacks import CheckpointCallback, ClaimsCallback, RolloutCurveCallback, episode_starts

        spec, model, n_uavs = self.spec, self.model, self.n_uavs
        claims = [ClaimsCallback()] if self.config.obs_claims else []  # the kept observations' claims, first
        callback = CallbackList([*claims, self.progress_callback,
                                 RolloutCurveCallback(spec, self.config, self.folder.curve),
                                 self.evaluation, CheckpointCallback(spec, self.config, self.start_steps),
                                 *safeguards(self.params, n_uavs), *self.callbacks])
        remaining = max(self.target - self.start_steps, 0) * n_uavs
        try:
            if remaining:
                model.tensorboard_log = spec.tensorboard  # a resumed model logs where this run says
                model.learn(total_timesteps=remaining, callback=callback, reset_num_timesteps=self.start_steps == 0,
                            progress_bar=False, tb_log_name=self.folder.name)
        finally:
            self.bar.close()
        if remaining and env_steps_of(model, n_uavs) >= self.target:
            save_checkpoint(model, self.folder.checkpoints, env_steps_of(model, n_uavs), keep=spec.keep_checkpoints,
                            envs=episode_starts(model, self.config))
        if env_steps_of(model, n_uavs) < self.target:
            raise TrainingStopped(f"{self.folder.name}: stopped by a callback at {env_steps_of(model, n_uavs)} "
                                  "env steps")

    def final_evaluation(self) -> None:
        self.final = final_evaluation(self.model, self.spec.algo, self.config, self.spec.final_eval_episodes,
                                      self.spec.eval_modes)

    def export(self) -> None:
        """SB3's zip (for SB3 users; not committed) and the policy in the shipped format."""
        tmp = self.folder.path / ".model.tmp.zip"
        self.model.save(tmp)
        tmp.replace(self.folder.model_zip)
        export_run_policy(self.model, self.spec, self.config, self.params, self.final)

    def improve(self) -> None:
        """With ``improve_episodes``: the run's policy.json becomes the improved policy (its start is
        kept in ``improve/``)."""
        if not self.params.improve_episodes:
            return
        from uav_marl.learn.improve import improve_run

        spec, config, policy_json = self.spec, self.config, self.folder.policy_json
        self.final = improve_run(policy_json, config, self.params, spec.seed, self.folder.path / "improve",
                                 progress=self.progress,
                                 evaluate=lambda pred: final_evaluation(None, spec.algo, config,
                                                                        spec.final_eval_episodes, spec.eval_modes,
                                                                        predictor=pred))
        write_json(policy_json, {**json.loads(policy_json.read_text()), "final_eval": self.final})


def safeguards(params: TrainParams, n_uavs: int) -> list:
    """The imitation safeguards of a run's PPO, both reading one schedule (``Phases``): the critic
    warm-up (or DAgger phase), which keeps PPO's update off the actor, and the distillation."""
    from uav_marl.learn.imitation import CriticWarmupCallback, DistillationCallback, Phases

    phases, found = Phases.of(params), []
    if phases.ppo_from:
        found.append(CriticWarmupCallback(phases.ppo_from, n_uavs))
    if params.distills:
        found.append(DistillationCallback(phases.coef, phases.until, params.distill_epochs, n_uavs, params.batch_size,
                                          phases.floor, start=phases.distill_from, ppo_from=phases.ppo_from))
    return found


def init_from_run(model, venv, source: str | Path, algo: str, device: str = "cpu") -> dict:
    """Start ``model`` (of the learned method ``algo``) from another run: the policy's weights
    (actor and critic) of ``source``'s newest checkpoint that loads, and its reward normaliser's
    running statistics; the optimizer, the PPO settings and the environment copies (and whether
    the env labels steps with a teacher's action) are the new run's own. The networks must have
    the same shapes (the same observation, ``hidden``, ``channels``, ...). Returns what
    ``init.json`` records. Fine-tuning a finished run with other settings, which ``--resume``
    refuses."""
    from stable_baselines3.common.running_mean_std import RunningMeanStd
    from stable_baselines3.common.vec_env import VecNormalize

    from uav_marl.learn.runs import read_checkpoint

    source = Path(source)
    try:
        meta = json.loads((source / "run.json").read_text())
        source_algo = meta["algo"]
        source_params = check_train_params(source_algo, meta["params"])
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise UsageError(f"--init-from: {source} is not a run folder with a readable run.json "
                         f"({type(exc).__name__}: {exc})") from None

    def family(name):
        spec = registry.get(name)
        return spec.algorithm_class(), spec.policy_class(), spec.centralised, spec.recurrent

    if family(source_algo) != family(algo):
        raise UsageError(f"--init-from: {source} is a {source_algo} run, not of {algo}'s family (algorithm, "
                         "policy, centralised critic, recurrence); start from a run of the same family")
    state = policy = ret_rms = None
    for path, steps in checkpoints(source / "checkpoints"):  # the newest that loads, of either format
        policy = ret_rms = None  # nothing carried over from a checkpoint that failed
        try:
            if path.suffix == ".json":
                record, tensors = read_checkpoint(path)
                policy, norm = tensors["policy"], record.get("normaliser")
                if norm is not None:
                    ret_rms = RunningMeanStd(shape=())
                    ret_rms.mean, ret_rms.var = np.float64(norm["mean"]), np.float64(norm["var"])
                    ret_rms.count = float(norm["count"])
            else:
                source_model, source_env = _load_sb3_checkpoint(path, steps, source_algo, None,
                                                                source_params.normalize_reward, device)
                policy = source_model.policy.state_dict()
                ret_rms = source_env.ret_rms if isinstance(source_env, VecNormalize) else None
        except (FileNotFoundError, ValueError, KeyError, TypeError) as exc:
            print(f"--init-from: {source.name}: {exc}; falling back to an earlier checkpoint", file=sys.stderr)
            continue
        state = steps
        break
    if state is None:
        raise UsageError(f"--init-from: {source} has no checkpoint that loads (checkpoints/state_*.json or "
                         "model_*.zip)")
    try:
        model.policy.load_state_dict(policy)
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()[:3]
        raise UsageError(f"--init-from: {source}'s network does not fit this run's (observation, hidden, "
                         f"channels, lstm_hidden must match): {' '.join(first)}") from None
    if isinstance(venv, VecNormalize) and ret_rms is not None:
        venv.ret_rms = ret_rms
    return {"source": str(source), "source_algo": source_algo, "source_env_steps": state,
            "reward_normaliser": isinstance(venv, VecNormalize) and ret_rms is not None}


#: The run folder's subfolder of streamed demonstrations while they are cloned.
DEMOS_FOLDER = ".demonstrations"


def warm_start(model, spec: RunSpec, config: ScenarioConfig, params: TrainParams, progress: bool = False) -> dict:
    """Behaviour cloning of ``model.policy`` on ``params.bc_episodes`` demonstrations of
    ``params.teacher`` (``uav_marl.learn.imitation``); returns what ``imitation.json`` records."""
    import shutil

    from uav_marl.learn.imitation import clone, collect_demonstrations, demo_seeds, mixed_demonstrations, point_configs

    points = point_configs(config) if params.bc_point_episodes else []
    seeds = demo_seeds(spec.seed, params.bc_episodes + params.bc_point_episodes * len(points))
    folder = spec.directory / DEMOS_FOLDER  # streamed to disk, deleted once cloned (the clone is checkpoint 0)
    try:
        if points:  # the training scenario's first, then each point's, in Fig. 7's order
            counts = [params.bc_episodes] + [params.bc_point_episodes] * len(points)
            demos, settings = mixed_demonstrations(params.teacher, [(spec.scenario, config), *points], counts, seeds,
                                                   shuffle_seed=spec.seed, progress=progress, folder=folder)
            on_demos = {"teacher_on_demos": settings[spec.scenario], "settings": settings}
        else:
            demos = collect_demonstrations(params.teacher, config, seeds, progress=progress, folder=folder)
            on_demos = {"teacher_on_demos": demos.summary()}
        stats = clone(model.policy, demos, params.bc_epochs, params.bc_batch_size, params.bc_learning_rate,
                      seed=spec.seed, progress=progress)
        record = {"teacher": params.teacher, "demo_seeds": [seeds[0], seeds[-1]], "demo_seconds": demos.seconds,
                  **on_demos, "clone": stats}
        del demos  # the memory maps, before their files go
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return record


def teacher_curve_row(teacher: str, config: ScenarioConfig, seeds: Sequence[int], curve_path: Path) -> dict:
    """The teacher on the evaluation seeds, on the run's own reward: a ``teacher`` curve row."""
    from uav_marl.sim.rollout import NATIVE_MODE

    started = time.perf_counter()
    m = evaluate_policy(registry.get(teacher).make_predictor(), teacher, config, seeds, NATIVE_MODE)
    row = {"env_steps": 0, "agent_steps": 0, "source": "teacher", "action_mode": NATIVE_MODE,
           "episodes": len(seeds), "entropy": float("nan"), "wall_seconds": time.perf_counter() - started, **m}
    append_curve(curve_path, row)
    return row


def _check_same_run(folder: RunFolder, spec: RunSpec, params: TrainParams) -> RunSpec:
    """A resume must continue the run that was started: same algorithm, scenario, parameters, and
    a budget at least the run's own. Returns ``spec`` with the run's own ``keep_checkpoints`` where
    it gives none (a run started for small folders stays small; another number is allowed).
    Nothing is written (``_record_resume`` records what the resume changes)."""
    meta = folder.record()
    saved = meta.get("params", {})
    ours = dataclasses.asdict(params)
    changed = sorted(k for k in ours if k in saved and saved[k] != ours[k])
    if meta.get("algo") != spec.algo or meta.get("scenario") != spec.scenario or changed:
        raise UsageError(f"{folder.path} was started with other settings "
                         f"({', '.join(changed) or 'algorithm/scenario'}); resume it with the same ones")
    for name in CADENCE_DEFAULTS:  # the learning curve keeps one spacing
        if name in meta and meta[name] != getattr(spec, name):
            raise UsageError(f"{folder.path} was started with --{name.replace('_', '-')} {meta[name]}; "
                             f"resume it with the same (or omit the flag), got {getattr(spec, name)}")
    saved_steps = meta.get("timesteps_env")
    extend = isinstance(saved_steps, int) and 0 < saved_steps < spec.timesteps
    if not extend and saved_steps != spec.timesteps:
        raise UsageError(f"{folder.path} was started for {saved_steps} environment steps; resume it "
                         f"with --timesteps {saved_steps} (or omit --timesteps), or a larger budget to extend it")
    if spec.keep_checkpoints is None:
        spec = dataclasses.replace(spec, keep_checkpoints=meta.get("keep_checkpoints"))
    return spec


def _record_resume(folder: RunFolder, spec: RunSpec, params: TrainParams) -> None:
    """What a resume checked by ``_check_same_run`` changes in the record: a larger budget extends
    the run (``_extend_run``), another checkpoint count is recorded."""
    meta = folder.record()
    if 0 < meta["timesteps_env"] < spec.timesteps:
        _extend_run(folder, spec, params)
    elif spec.keep_checkpoints != meta.get("keep_checkpoints"):
        folder.write_record({**meta, "keep_checkpoints": spec.keep_checkpoints})


def _extend_run(folder: RunFolder, spec: RunSpec, params: TrainParams) -> None:
    """A resume with a larger budget: the run continues from its last checkpoint to ``spec.timesteps``
    (``run.json`` records each budget in ``extended``, and strikes out the stages after
    ``reinforce``; a finished run's ``final_eval.json`` is kept as ``final_eval_{steps}.json``).
    Learning rate and clip are constant, so nothing else depends on the budget."""
    meta = dict(folder.record())
    old = meta["timesteps_env"]
    if folder.final_eval.exists():
        folder.final_eval.replace(folder.path / f"final_eval_{old}.json")
    meta["keep_checkpoints"] = spec.keep_checkpoints
    meta["extended"] = [*meta.get("extended", []), {"from": old, "to": spec.timesteps}]
    meta["timesteps_env"], meta["timesteps_agent"] = spec.timesteps, spec.timesteps * spec.config().n_uavs
    meta["timesteps_env_run"] = whole_rollouts(spec.timesteps, params)
    if "stages" in meta:
        meta["stages"] = [s for s in meta["stages"] if STAGES.index(s) < STAGES.index("reinforce")]
    folder.write_record(meta)
    print(f"{folder.name}: extending the run from {old} to {spec.timesteps} environment steps", file=sys.stderr)


def run_policy_meta(spec: RunSpec, config: ScenarioConfig, params: TrainParams, final: dict) -> dict[str, Any]:
    """What a run's shipped ``policy.json`` records (``export_policy``'s ``meta``)."""
    method = registry.get(spec.algo)
    return {"method": spec.algo, "algo": spec.algo, "recurrent": method.recurrent, "centralised": method.centralised,
            "obs_size": config.obs_size, "obs_channels": observation_channels(config),
            "params": dataclasses.asdict(params), "scenario": spec.scenario, "overrides": dict(spec.overrides),
            "seed": spec.seed, "timesteps_env": spec.timesteps, "run": spec.directory.name, "final_eval": final}


def export_run_policy(model, spec: RunSpec, config: ScenarioConfig, params: TrainParams, final: dict) -> Path:
    """The run's policy in the shipped format (``policy.pt`` + ``policy.json`` in the run folder)."""
    from uav_marl.policy.predictors import export_policy

    pt, _ = export_policy(model.policy, spec.directory / "policy", run_policy_meta(spec, config, params, final))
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
                     modes: Sequence[str] = ACTION_MODES, predictor=None) -> dict[str, dict[str, float]]:
    """``{action_mode: metrics}`` over ``episodes`` fixed seeds (``FINAL_SEED_BASE + k``), of
    ``model``'s policy or of ``predictor`` (a loaded policy file) where given."""
    seeds = [FINAL_SEED_BASE + k for k in range(episodes)]
    predictor = predictor or policy_predictor(model, algo, config.obs_size)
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


def code_commit() -> str | None:
    """The git commit of this package's code (``+dirty`` with uncommitted changes to tracked
    files), or None outside a git checkout: each run record says which code produced it."""
    import subprocess

    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10)
        if head.returncode != 0:
            return None
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", "uav_marl", "baselines",
                                "tuning"], cwd=root, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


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
    from uav_marl.bench.commands import load_params_file

    params = load_params_file(args.params, [args.algo]).get(args.algo, {}) if args.params else {}
    if args.teacher is not None:
        params["teacher"] = args.teacher
    if args.bc_episodes is not None:
        params["bc_episodes"] = args.bc_episodes
    check_train_params(args.algo, params)
    folder = RunFolder(Path(args.out) / run_name(args.scenario, args.algo, args.seed))
    saved: dict[str, Any] = {}
    if args.resume:  # what was started, with the flags given here laid over it (a conflict is refused)
        if not folder.has_record():
            raise UsageError(f"--resume: {folder.path} holds no run (no run.json); check --algo, --scenario, "
                             "--seed and --out, or drop --resume to start a new run")
        saved = folder.record()
        try:
            fields = {f.name for f in dataclasses.fields(TrainParams)}
            params = {**{k: v for k, v in saved["params"].items() if k in fields}, **params}
        except (KeyError, AttributeError, TypeError) as exc:
            raise UsageError(f"{folder.record_path} cannot be read ({type(exc).__name__}: {exc}); remove the run "
                             "folder to start again") from None
    init_from = args.init_from if args.init_from is not None else saved.get("init_from")
    if saved.get("init_from") is not None and init_from != saved["init_from"]:
        raise UsageError(f"--init-from: {folder.path} was started from {saved['init_from']}; resume it with "
                         f"the same (or omit the flag), got {init_from}")
    default = registry.get(args.algo).timesteps
    timesteps = args.timesteps if args.timesteps is not None else saved.get(
        "timesteps_env", 100_000 if default is None else default)
    cadence = {name: getattr(args, name) if getattr(args, name) is not None else saved.get(name, value)
               for name, value in CADENCE_DEFAULTS.items()}
    spec = RunSpec(args.algo, args.scenario, args.seed, timesteps, args.out, params, **cadence,
                   keep_checkpoints=args.keep_checkpoints, device=args.device, tensorboard=args.tensorboard,
                   init_from=init_from)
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
                   help="clone this heuristic's demonstrations before reinforcement learning "
                        "(uav_marl.learn.imitation)")
    t.add_argument("--bc-episodes", type=int, default=None,
                   help="demonstration episodes of the teacher (default 160)")
    t.add_argument("--seed", type=int, default=0, help="first episode seed (episode k uses seed + k)")
    t.add_argument("--out", default="runs/train", help="folder of run folders")
    t.add_argument("--params", default=None, help="JSON file of TrainParams (e.g. from uav-marl tune)")
    t.add_argument("--resume", action="store_true", help="continue from the last checkpoint")
    t.add_argument("--init-from", default=None, metavar="RUN_DIR",
                   help="start from another run's newest checkpoint (its actor, critic and reward normaliser; "
                        "the same network shapes), with this run's own settings, instead of a fresh network or "
                        "cloning: fine-tuning a finished run with other PPO settings, which --resume refuses")
    t.add_argument("--eval-every", type=int, default=None,
                   help="environment steps between evaluations (default 10000, or the run's own on --resume)")
    t.add_argument("--eval-episodes", type=int, default=None,
                   help="episodes per periodic evaluation (default 5, or the run's own on --resume)")
    t.add_argument("--checkpoint-every", type=int, default=None,
                   help="environment steps between checkpoints (default 10000, or the run's own on --resume)")
    t.add_argument("--tensorboard", default=None, metavar="DIR",
                   help="write SB3's TensorBoard logs (losses, imitation/*) under DIR (needs the tensorboard extra)")
    t.add_argument("--keep-checkpoints", type=int, default=None,
                   help="keep only the newest N checkpoints (small run folders to commit; default: all, "
                        "or the run's own on --resume)")
    t.add_argument("--threads", type=int, default=1, help="torch and BLAS threads")
    t.add_argument("--device", default="cpu", choices=("auto", "cpu", "cuda"),
                   help="torch device (auto = CUDA when torch sees it)")
    t.add_argument("--ship", action="store_true", help="copy the final policy to results/models/ALGO/seed_SEED")
    t.set_defaults(func=_train)
