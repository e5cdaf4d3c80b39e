"""The pruning callback of learned trials (SB3 is imported here, not when ``tuning.study`` is)."""

from __future__ import annotations

import optuna

from uav_marl.learn.callbacks import EvaluationCallback


class TrialEvalCallback(EvaluationCallback):
    """rl-baselines3-zoo's ``TrialEvalCallback`` shape: each periodic evaluation is reported to the
    trial; when the pruner says so, training stops (``_on_step`` returns False)."""

    def __init__(self, *args, trial: optuna.Trial, objective, **kwargs):
        super().__init__(*args, **kwargs)
        self.trial, self.objective, self.is_pruned = trial, objective, False

    def on_evaluation(self, env_steps: int, results: dict[str, dict[str, float]]) -> bool:
        if self.objective.pareto or env_steps == 0:
            return True  # Optuna prunes single-objective studies only
        self.trial.report(float(self.objective.value(results[self.objective.action_mode])), env_steps)
        self.is_pruned = self.trial.should_prune()
        return not self.is_pruned
