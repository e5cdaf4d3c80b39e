"""Learned baselines with parameter sharing: IPPO, recurrent IPPO, MAPPO, recurrent MAPPO.

All agents of all environment copies are slots of one SB3 vector env (``uav_marl.vec_env``) and
share one network (``uav_marl.policies``). Budgets are given in *environment* steps, as in the
paper; SB3 counts agent transitions (``n_uavs`` per environment step): both are logged.

A run lives in ``{out}/{scenario}__{algo}__{seed}/``: ``run.json`` (scenario, hyperparameters,
command line), ``checkpoints/`` (model and normaliser every ``checkpoint_every`` env steps),
``learning_curve.csv`` (deterministic evaluation on fixed seeds every ``eval_every`` env steps) and
``model.zip`` when finished. ``resume=True`` continues from the last checkpoint.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import shlex
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from uav_marl.config import ScenarioConfig, get_scenario
from uav_marl.errors import UsageError

ALGORITHMS = ("ippo", "rippo", "mappo", "rmappo")
RECURRENT = {"rippo", "rmappo"}
CENTRALISED = {"mappo", "rmappo"}
#: Learning-curve evaluation seeds (fixed, disjoint from the benchmark's and the training's).
EVAL_SEED_BASE = 20_000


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
        gae_lambda: GAE lambda.
        ent_coef: entropy bonus (official MAPPO: 0.01).
        vf_coef: value-loss weight.
        max_grad_norm: gradient clip (official MAPPO: 10).
        features_dim: output width of the CNN extractors.
        channels: first-layer channels of the window CNN.
        hidden: width of the two fully connected layers.
        lstm_hidden: LSTM width (recurrent variants).
        normalize_reward: scale rewards by a running std of returns (SB3 ``VecNormalize``), this
            suite's stand-in for MAPPO's value normalisation.
    """

    learning_rate: float = 5e-4
    gamma: float = 0.99
    clip_range: float = 0.2
    n_envs: int = 16
    n_steps: int = 50
    batch_size: int = 1000
    n_epochs: int = 5
    gae_lambda: float = 0.95
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    max_grad_norm: float = 10.0
    features_dim: int = 128
    channels: int = 16
    hidden: int = 64
    lstm_hidden: int = 64
    normalize_reward: bool = True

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


def check_train_params(algo: str, params: dict[str, Any] | None) -> TrainParams:
    from uav_marl.evaluation import HarnessError

    names = [f.name for f in dataclasses.fields(TrainParams)]
    unknown = sorted(set(params or {}) - set(names))
    if unknown:
        raise HarnessError(f"unknown parameter(s) {unknown} for {algo}; allowed: {', '.join(names)}")
    try:
        return TrainParams(**(params or {}))
    except (TypeError, ValueError) as exc:
        raise HarnessError(f"{algo}: {exc}") from exc


def build_model(algo: str, venv, params: TrainParams, seed: int | None = None, verbose: int = 0):
    """The SB3 algorithm object for ``algo`` on ``venv``."""
    from uav_marl.policies import (
        MaskedActorCriticPolicy,
        MaskedRecurrentActorCriticPolicy,
        StateCNN,
        WindowCNN,
    )

    if algo not in ALGORITHMS:
        raise UsageError(f"unknown algorithm {algo!r}; choose from {', '.join(ALGORITHMS)}")
    p = params
    policy_kwargs: dict[str, Any] = dict(
        features_extractor_class=WindowCNN,
        features_extractor_kwargs=dict(features_dim=p.features_dim, channels=p.channels),
        net_arch=dict(pi=[p.hidden, p.hidden], vf=[p.hidden, p.hidden]),
        share_features_extractor=algo not in CENTRALISED,
    )
    if algo in CENTRALISED:
        policy_kwargs.update(critic_extractor_class=StateCNN, critic_extractor_kwargs=dict(features_dim=p.features_dim))
    common = dict(
        learning_rate=p.learning_rate, n_steps=p.n_steps, batch_size=p.batch_size, n_epochs=p.n_epochs,
        gamma=p.gamma, gae_lambda=p.gae_lambda, clip_range=p.clip_range, ent_coef=p.ent_coef,
        vf_coef=p.vf_coef, max_grad_norm=p.max_grad_norm, seed=seed, verbose=verbose, device="cpu",
    )
    if algo in RECURRENT:
        policy_kwargs.update(lstm_hidden_size=p.lstm_hidden, n_lstm_layers=1)
        return algorithm_class(algo)(MaskedRecurrentActorCriticPolicy, venv, policy_kwargs=policy_kwargs, **common)
    return algorithm_class(algo)(MaskedActorCriticPolicy, venv, policy_kwargs=policy_kwargs, **common)


def algorithm_class(algo: str):
    """SB3's ``PPO`` or sb3-contrib's ``RecurrentPPO``."""
    if algo in RECURRENT:
        from sb3_contrib import RecurrentPPO

        return RecurrentPPO
    from stable_baselines3 import PPO

    return PPO


def make_training_env(config: ScenarioConfig, algo: str, params: TrainParams):
    from stable_baselines3.common.vec_env import VecNormalize

    from uav_marl.vec_env import make_vec_env

    venv = make_vec_env(config, params.n_envs, include_state=algo in CENTRALISED)
    if params.normalize_reward:
        venv = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=params.gamma)
    return venv


# ---------------------------------------------------------------------------------- prediction
class ModelPredictor:
    """A trained model as a harness predictor: reads only each UAV's window and action mask, so it
    runs on any scenario with the same ``obs_size`` (the paper's transfer test)."""

    def __init__(self, model, algo: str):
        self.model = model
        self.algo = algo
        self.recurrent = algo in RECURRENT
        space = model.observation_space
        self._state_shape = space["state"].shape if "state" in space.spaces else None
        self.config = None

    @classmethod
    def load(cls, path: str | Path, algo: str | None = None) -> "ModelPredictor":
        import torch

        path = Path(path)
        algo = algo or _algo_from_meta(path)
        Algo = algorithm_class(algo)
        torch.set_num_threads(min(torch.get_num_threads(), 2))
        return cls(Algo.load(path, device="cpu"), algo)

    def reset(self, config: ScenarioConfig, seed=None) -> None:
        """New episode; ``seed`` (int or SeedSequence) seeds torch's sampling for stochastic actions."""
        import torch

        self.config = config
        if seed is not None:
            entropy = seed.generate_state(1)[0] if isinstance(seed, np.random.SeedSequence) else seed
            torch.manual_seed(int(entropy))

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        k = observation
        obs = {"obs": k.observations, "action_mask": k.action_masks.astype(np.float32)}
        if self._state_shape is not None:  # only the critic reads it: zeros, of the trained shape
            obs["state"] = np.zeros((k.n_uavs, *self._state_shape), dtype=np.float32)
        if self.recurrent:
            if episode_start is None:
                episode_start = np.zeros(k.n_uavs, dtype=bool)
            actions, state = self.model.predict(obs, state=state, episode_start=episode_start, deterministic=deterministic)
        else:
            actions, _ = self.model.predict(obs, deterministic=deterministic)
        ok = k.action_masks[np.arange(k.n_uavs), actions].astype(bool)
        return np.where(ok, actions, 0), state


def _algo_from_meta(path: Path) -> str:
    meta = path.with_suffix(".json")
    if meta.exists():
        return json.loads(meta.read_text())["algo"]
    for algo in ALGORITHMS:
        if re.search(rf"(^|__|/){algo}($|__|\.)", str(path)):
            return algo
    raise UsageError(f"cannot tell the algorithm of {path}; pass it explicitly")


def evaluate_model(model, algo: str, config: ScenarioConfig, seeds, deterministic: bool = True) -> dict[str, float]:
    """Mean episode reward per UAV, observation and exploration rate over ``seeds``."""
    from uav_marl.evaluation import EpisodeTask, run_episode

    import torch

    predictor = ModelPredictor(model, algo)
    rows = []
    rng_state = torch.get_rng_state()  # evaluation seeds its own sampling; training's is untouched
    try:
        for seed in seeds:
            task = EpisodeTask(algo, "train", config.n_uavs, int(seed), deterministic=deterministic)
            rows.append(run_episode(task, predictor, config=config))
    finally:
        torch.set_rng_state(rng_state)
    return {
        "episode_reward": float(np.mean([r["mean_uav_return"] for r in rows])),
        "observation_rate": float(np.mean([r["observation_rate"] for r in rows])),
        "exploration_rate": float(np.mean([r["exploration_rate"] for r in rows])),
    }


# ---------------------------------------------------------------------------------- runs
CURVE_FIELDS = ("env_steps", "agent_steps", "episode_reward", "observation_rate", "exploration_rate", "wall_seconds")


def run_name(scenario: str, algo: str, seed: int) -> str:
    return f"{scenario}__{algo}__{seed}"


@dataclass
class RunSpec:
    algo: str
    scenario: str = "train"
    seed: int = 0
    timesteps: int = 100_000  # environment steps
    out: str = "results/runs"
    params: dict[str, Any] = dataclasses.field(default_factory=dict)
    eval_every: int = 10_000  # environment steps
    eval_episodes: int = 5
    final_eval_episodes: int = 10
    checkpoint_every: int = 10_000  # environment steps
    overrides: dict[str, Any] = dataclasses.field(default_factory=dict)  # ScenarioConfig fields

    @property
    def directory(self) -> Path:
        return Path(self.out) / run_name(self.scenario, self.algo, self.seed)

    def config(self) -> ScenarioConfig:
        config = get_scenario(self.scenario)
        return config.replace(**self.overrides) if self.overrides else config


def _callbacks(spec: RunSpec, config: ScenarioConfig, params: TrainParams, start_steps: int, bar, curve_path: Path):
    from stable_baselines3.common.callbacks import BaseCallback

    n_uavs = config.n_uavs
    eval_seeds = [EVAL_SEED_BASE + k for k in range(spec.eval_episodes)]
    ckpt_dir = spec.directory / "checkpoints"

    class RunCallback(BaseCallback):
        """Progress bar, periodic evaluation (learning curve) and checkpoints, in env steps."""

        def __init__(self):
            super().__init__()
            self.next_eval = (start_steps // spec.eval_every + 1) * spec.eval_every
            self.next_ckpt = (start_steps // spec.checkpoint_every + 1) * spec.checkpoint_every
            self.started = time.perf_counter()

        def _on_step(self) -> bool:
            env_steps = self.num_timesteps // n_uavs
            bar.n = min(env_steps, spec.timesteps)
            bar.set_postfix(agent_steps=self.num_timesteps, refresh=False)
            bar.refresh()
            if env_steps >= self.next_eval:
                self.next_eval += spec.eval_every
                self.evaluate(env_steps)
            if env_steps >= self.next_ckpt:
                self.next_ckpt += spec.checkpoint_every
                save_checkpoint(self.model, ckpt_dir, env_steps)
            return True

        def _on_rollout_start(self) -> None:
            # After each update and before the next forward pass (a NaN policy would crash it).
            loss = self.model.logger.name_to_value.get("train/loss")
            if loss is not None and not math.isfinite(loss):
                raise FloatingPointError(f"training loss became {loss} at {self.num_timesteps // n_uavs} env steps")

        def evaluate(self, env_steps: int) -> dict[str, float]:
            m = evaluate_model(self.model, spec.algo, config, eval_seeds)
            row = {"env_steps": env_steps, "agent_steps": env_steps * n_uavs, **m,
                   "wall_seconds": time.perf_counter() - self.started}
            _append_curve(curve_path, row)
            if hasattr(self, "on_evaluation"):
                self.on_evaluation(env_steps, m)
            return m

    return RunCallback()


def _append_curve(path: Path, row: dict[str, Any]) -> None:
    import csv

    new = not path.exists()
    with open(path, "a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CURVE_FIELDS)
        if new:
            w.writeheader()
        w.writerow({k: row[k] for k in CURVE_FIELDS})


def save_checkpoint(model, directory: Path, env_steps: int) -> Path:
    """``model_{env_steps}.zip`` (+ the reward normaliser), written then renamed into place."""
    from stable_baselines3.common.vec_env import VecNormalize

    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"model_{env_steps:09d}.zip"
    tmp = directory / f".tmp_model_{env_steps:09d}.zip"
    model.save(tmp)
    env = model.get_env()
    if isinstance(env, VecNormalize):
        env.save(directory / f".tmp_vecnormalize_{env_steps:09d}.pkl")
        (directory / f".tmp_vecnormalize_{env_steps:09d}.pkl").replace(directory / f"vecnormalize_{env_steps:09d}.pkl")
    tmp.replace(path)
    return path


def latest_checkpoint(directory: Path) -> tuple[Path, int] | None:
    found = sorted(directory.glob("model_*.zip"))
    if not found:
        return None
    path = found[-1]
    return path, int(path.stem.split("_")[1])


def train(spec: RunSpec, command_line: str | None = None, resume: bool = False, progress: bool = True,
          on_evaluation: Callable[[int, dict], None] | None = None, threads: int | None = None):
    """Train one run; returns the final evaluation (``final_eval_episodes`` deterministic episodes)."""
    import torch
    from stable_baselines3.common.vec_env import VecNormalize
    from tqdm import tqdm

    if threads:
        torch.set_num_threads(threads)
    params = check_train_params(spec.algo, spec.params)
    config = spec.config()
    run_dir = spec.directory
    final_path = run_dir / "model.zip"
    curve_path = run_dir / "learning_curve.csv"
    if run_dir.exists() and not resume and any(run_dir.iterdir()):
        raise UsageError(f"{run_dir} exists; pass --resume to continue it or choose another --out/--seed")
    run_dir.mkdir(parents=True, exist_ok=True)
    n_uavs = config.n_uavs

    venv = make_training_env(config, spec.algo, params)
    start_steps = 0
    checkpoint = latest_checkpoint(run_dir / "checkpoints") if resume else None
    if resume and final_path.exists():
        print(f"{run_dir}: already finished")
        return json.loads((run_dir / "final_eval.json").read_text())
    if checkpoint is not None:
        path, start_steps = checkpoint
        Algo = algorithm_class(spec.algo)
        norm = run_dir / "checkpoints" / f"vecnormalize_{start_steps:09d}.pkl"
        if isinstance(venv, VecNormalize) and norm.exists():
            venv = VecNormalize.load(norm, venv.venv)
        model = Algo.load(path, env=venv, device="cpu")
        _truncate_curve(curve_path, start_steps)
        print(f"resuming {run_dir.name} from {start_steps} env steps")
    else:
        if curve_path.exists():
            curve_path.unlink()
        model = build_model(spec.algo, venv, params, seed=spec.seed)
    meta = {
        "algo": spec.algo, "scenario": spec.scenario, "seed": spec.seed, "timesteps_env": spec.timesteps,
        "timesteps_agent": spec.timesteps * n_uavs, "config": config.to_dict(), "params": dataclasses.asdict(params),
        "command_line": command_line or shlex.join(sys.argv),
        "versions": _versions(),
    }
    (run_dir / "run.json").write_text(json.dumps(meta, indent=2))

    bar = tqdm(total=spec.timesteps, initial=start_steps, desc=f"{spec.algo} seed {spec.seed}", unit="env step",
               disable=not progress)
    callback = _callbacks(spec, config, params, start_steps, bar, curve_path)
    if on_evaluation is not None:
        callback.on_evaluation = on_evaluation
    remaining = max(spec.timesteps - start_steps, 0) * n_uavs
    try:
        if start_steps == 0:
            callback.init_callback(model)
            callback.evaluate(0)
        if remaining:
            model.learn(total_timesteps=remaining, callback=callback, reset_num_timesteps=start_steps == 0,
                        progress_bar=False)
    finally:
        bar.close()
    final = final_evaluation(model, spec.algo, config, spec.final_eval_episodes)
    model.save(run_dir / ".model.tmp.zip")
    (run_dir / ".model.tmp.zip").replace(final_path)
    (run_dir / "model.json").write_text(json.dumps({"algo": spec.algo, "scenario": spec.scenario, "seed": spec.seed}))
    (run_dir / "final_eval.json").write_text(json.dumps(final, indent=2))
    venv.close()
    return final


def final_evaluation(model, algo: str, config: ScenarioConfig, episodes: int) -> dict[str, float]:
    """Deterministic actions (the headline numbers) and, beside them, sampled actions."""
    seeds = [EVAL_SEED_BASE + 1000 + k for k in range(episodes)]
    final = evaluate_model(model, algo, config, seeds, deterministic=True)
    sampled = evaluate_model(model, algo, config, seeds, deterministic=False)
    final.update({f"stochastic_{k}": v for k, v in sampled.items()})
    return final


def _truncate_curve(path: Path, env_steps: int) -> None:
    """Drop learning-curve rows past a checkpoint we resume from (they will be redone)."""
    import pandas as pd

    if not path.exists():
        return
    df = pd.read_csv(path)
    df = df[df["env_steps"] <= env_steps]
    tmp = path.with_name(f".{path.name}.tmp")
    df.to_csv(tmp, index=False)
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
def _load_params_arg(path: str | None, algo: str) -> dict[str, Any]:
    from uav_marl.evaluation import load_params_file

    return load_params_file(path, [algo]).get(algo, {}) if path else {}


def _train(args) -> None:
    from uav_marl.config import SCENARIOS

    if args.algo not in ALGORITHMS:
        raise UsageError(f"unknown algorithm {args.algo!r}; choose from {', '.join(ALGORITHMS)}")
    if args.scenario not in SCENARIOS:
        raise UsageError(f"unknown scenario {args.scenario!r}; choose from {', '.join(SCENARIOS)}")
    if args.timesteps < 1:
        raise UsageError(f"--timesteps must be >= 1 (environment steps), got {args.timesteps}")
    params = _load_params_arg(args.params, args.algo)
    check_train_params(args.algo, params)
    spec = RunSpec(args.algo, args.scenario, args.seed, args.timesteps, args.out, params,
                   eval_every=args.eval_every, eval_episodes=args.eval_episodes,
                   checkpoint_every=args.checkpoint_every)
    final = train(spec, resume=args.resume, threads=args.threads)
    print(f"{spec.directory}: episode reward per UAV {final['episode_reward']:.1f}, observation rate "
          f"{final['observation_rate']:.3f}, exploration rate {final['exploration_rate']:.3f} "
          f"({spec.final_eval_episodes} deterministic episodes)")
    if args.ship:
        import shutil

        target = Path("results/models") / f"{args.algo}.zip"
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(spec.directory / "model.zip", target)
        target.with_suffix(".json").write_text(json.dumps({"algo": args.algo, "run": spec.directory.name, **final}, indent=2))
        print(f"shipped as {target}")


def add_commands(sub) -> None:
    t = sub.add_parser("train", help="train IPPO / recurrent IPPO / MAPPO / recurrent MAPPO")
    t.add_argument("--algo", required=True, help=f"one of {', '.join(ALGORITHMS)}")
    t.add_argument("--scenario", default="train")
    t.add_argument("--timesteps", type=int, default=100_000, help="environment steps (each = n_uavs agent steps)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--out", default="results/runs")
    t.add_argument("--params", default=None, help="JSON file of TrainParams (e.g. from uav-marl tune)")
    t.add_argument("--resume", action="store_true", help="continue from the last checkpoint")
    t.add_argument("--eval-every", type=int, default=10_000, help="environment steps between evaluations")
    t.add_argument("--eval-episodes", type=int, default=5)
    t.add_argument("--checkpoint-every", type=int, default=10_000, help="environment steps")
    t.add_argument("--threads", type=int, default=None, help="torch threads")
    t.add_argument("--ship", action="store_true", help="copy the final model to results/models/ALGO.zip")
    t.set_defaults(func=_train)
