"""The training run's SB3 callbacks (composed with ``CallbackList`` in ``uav_marl.learn.train.train``):
progress bar and NaN guard, the rollout learning curve, the periodic evaluation, checkpoints, and
the claims channel of the observations kept (``obs_claims``)."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from uav_marl.learn.runs import (
    EVAL_SEED_BASE,
    RunSpec,
    append_curve,
    evaluate_policy,
    mean_or_nan,
    policy_predictor,
    save_checkpoint,
)
from uav_marl.sim.config import ScenarioConfig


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
            row[key] = mean_or_nan([e[key] for e in episodes])
        append_curve(self.curve_path, row)


class EvaluationCallback(_EnvStepCallback):
    """Every ``eval_every`` environment steps: the policy on fixed seeds (``EVAL_SEED_BASE + k``) in
    each action mode, one learning-curve row per mode (source ``eval``). Subclasses react in
    ``on_evaluation`` and return False to stop training (``tuning.pruning.TrialEvalCallback``)."""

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


def episode_starts(model, config: ScenarioConfig) -> list[dict] | None:
    """The environment copies' episode start states when every copy is at the first step of an
    episode (asked of the copies themselves: they step in lockstep over episodes of ``max_steps``,
    but a resume from a mid-episode checkpoint shifts their boundaries), else None."""
    from uav_marl.envs.vec_env import UavVecEnv, base_vec_env

    venv = base_vec_env(model.get_env())
    return venv.episode_start_states() if isinstance(venv, UavVecEnv) else None


class CheckpointCallback(_EnvStepCallback):
    """A checkpoint (``save_checkpoint``) at the first rollout start at or after each multiple of
    ``checkpoint_every`` environment steps where every environment copy is at the first step of an
    episode: between PPO's update and the next rollout, with nothing in flight, so a resume from it
    continues exactly as the run would have. Where ``n_steps`` and ``max_steps`` put no episode
    boundary at a rollout's start within one more period, the checkpoint is taken mid-episode (a
    resume from it starts new episodes: not exact). (SB3's own ``CheckpointCallback`` counts agent
    steps, saves mid-rollout, and pickles.)"""

    def __init__(self, spec: RunSpec, config: ScenarioConfig, start_steps: int = 0):
        super().__init__(spec, config)
        self.next_ckpt = (start_steps // spec.checkpoint_every + 1) * spec.checkpoint_every

    def _on_step(self) -> bool:
        return True

    def _on_rollout_start(self) -> None:
        if self.env_steps < self.next_ckpt:
            return
        envs = episode_starts(self.model, self.config)
        if envs is None and self.env_steps < self.next_ckpt + self.spec.checkpoint_every:
            return  # mid-episode: wait for the episode boundary, up to one more period
        self.next_ckpt = (self.env_steps // self.spec.checkpoint_every + 1) * self.spec.checkpoint_every
        save_checkpoint(self.model, self.spec.directory / "checkpoints", self.env_steps,
                        keep=self.spec.keep_checkpoints, envs=envs)


class ClaimsCallback(BaseCallback):
    """``obs_claims`` in PPO's rollouts: the policy fills each UAV's claims channel as it decodes the
    team in index order (``uav_marl.policy.networks``); at the end of each rollout, before any other
    callback or the update reads it, this fills the same channel in the rollout buffer's
    observations from the actions taken (``vec_env.fill_claims``), and, where the env labels, puts in
    the teacher's answers to the learner's moves (the steps' ``teacher_label`` infos)."""

    def _on_rollout_start(self) -> None:
        self.labels: list[list[float]] = []

    def _on_step(self) -> bool:
        infos = self.locals["infos"]
        if infos and "teacher_label" in infos[0]:
            self.labels.append([info["teacher_label"] for info in infos])
        return True

    def _on_rollout_end(self) -> None:
        from uav_marl.envs.vec_env import fill_claims

        buffer = self.model.rollout_buffer
        steps = buffer.buffer_size if buffer.full else buffer.pos
        obs = {key: value[:steps].reshape(-1, *value.shape[2:]) for key, value in buffer.observations.items()}
        labels = np.asarray(self.labels, dtype=np.float32).reshape(-1) if self.labels else None
        fill_claims(obs, buffer.actions[:steps].reshape(-1), labels)
