"""Search spaces, one sampler per method (the rl-baselines3-zoo way); ``uav_marl.methods.registry`` names
each method's sampler.

Each sampler maps an Optuna trial to the parameter dict of that method (``baselines`` Params for
the heuristics, ``uav_marl.learn.train.TrainParams`` for the learned ones).
"""

from __future__ import annotations

from typing import Any

import optuna


def sample_ppo_params(trial: optuna.Trial) -> dict[str, Any]:
    """PPO-family hyperparameters, shared by the learned methods (the paper layout's widths:
    ``features_dim`` is read by ``layout="sb3"`` only, so it is not searched)."""
    n_steps = trial.suggest_categorical("n_steps", [25, 50, 100])
    return {
        "learning_rate": trial.suggest_float("learning_rate", 1e-4, 3e-3, log=True),
        "n_steps": n_steps,
        "batch_size": trial.suggest_categorical("batch_size", [500, 1000, 2000]),
        "n_epochs": trial.suggest_int("n_epochs", 3, 10),
        "gamma": trial.suggest_categorical("gamma", [0.95, 0.98, 0.99, 0.995]),
        "gae_lambda": trial.suggest_float("gae_lambda", 0.9, 1.0),  # 1.0: the paper's (29)
        "clip_range": trial.suggest_float("clip_range", 0.1, 0.3),
        "ent_coef": trial.suggest_float("ent_coef", 1e-4, 5e-2, log=True),
        "max_grad_norm": trial.suggest_categorical("max_grad_norm", [0.5, 1.0, 10.0]),
        "hidden": trial.suggest_categorical("hidden", [32, 64, 128]),
        "channels": trial.suggest_categorical("channels", [16, 32]),
        "normalize_reward": trial.suggest_categorical("normalize_reward", [True, False]),
    }


def sample_bc_params(trial: optuna.Trial) -> dict[str, Any]:
    """Behaviour cloning (``uav_marl.learn.imitation``): passes, step size, minibatch."""
    return {
        "bc_epochs": trial.suggest_int("bc_epochs", 4, 16),
        "bc_learning_rate": trial.suggest_float("bc_learning_rate", 3e-4, 3e-3, log=True),
        "bc_batch_size": trial.suggest_categorical("bc_batch_size", [256, 512, 1024]),
    }


def sample_kick_params(trial: optuna.Trial) -> dict[str, Any]:
    """Fine-tuning a cloned policy: PPO's step size and clip, the critic warm-up, the distillation
    weight and its schedule, down to a floor, a DAgger phase first (the cloning itself keeps its
    defaults)."""
    coef = trial.suggest_float("distill_coef", 0.01, 3.0, log=True)
    return {
        "learning_rate": trial.suggest_float("learning_rate", 3e-5, 5e-4, log=True),
        "n_epochs": trial.suggest_int("n_epochs", 3, 10),
        "clip_range": trial.suggest_float("clip_range", 0.05, 0.25),
        "critic_warmup": trial.suggest_categorical("critic_warmup", [0, 10_000, 20_000, 40_000]),
        "distill_coef": coef,
        "distill_until": trial.suggest_categorical("distill_until", [50_000, 100_000, 300_000, 1_000_000]),
        "distill_floor": coef * trial.suggest_float("distill_floor_fraction", 0.0, 1.0),
        "dagger_until": trial.suggest_categorical("dagger_until", [0, 50_000, 100_000]),
    }


def sample_dagger_params(trial: optuna.Trial) -> dict[str, Any]:
    """DAgger from the clone (only the distillation moves the actor): the cloning, the step size
    (the model's optimizer, shared with the critic) and the passes over each rollout."""
    return {
        **sample_bc_params(trial),
        "learning_rate": trial.suggest_float("learning_rate", 1e-4, 1e-3, log=True),
        "distill_epochs": trial.suggest_int("distill_epochs", 1, 10),
    }


#: The believed-target threshold's range on the paper's maps and on the filtered belief (a target
#: the filter has seen two or three times is near 0.5, not 0.9).
P_MIN_RANGE = {"paper": (0.5, 0.95), "filter": (0.05, 0.95)}


def sample_acmommt_params(trial: optuna.Trial, belief: str = "paper") -> dict[str, Any]:
    dr1 = trial.suggest_float("dr1", 0.3, 2.0)
    return {
        "p_min": trial.suggest_float("p_min", *P_MIN_RANGE[belief]),
        "do2": trial.suggest_float("do2", 0.1, 1.0),
        "do4_extra": trial.suggest_float("do4_extra", 0.5, 4.0),
        "dr1": dr1,
        "dr2": dr1 + trial.suggest_float("dr2_minus_dr1", 0.1, 2.0),
        "w_low": trial.suggest_float("w_low", 0.0, 1.0),
    }


def sample_aco_params(trial: optuna.Trial, belief: str = "paper") -> dict[str, Any]:
    return {
        "rho": trial.suggest_float("rho", 0.1, 0.9),
        "rho_regrow": trial.suggest_float("rho_regrow", 1e-3, 0.2, log=True),
        "alpha": trial.suggest_float("alpha", 0.0, 3.0),
        "beta": trial.suggest_float("beta", 0.0, 4.0),
        "q0": trial.suggest_float("q0", 0.5, 1.0),
        "info_timescale": trial.suggest_float("info_timescale", 0.25, 4.0, log=True),
        "p_min": trial.suggest_float("p_min", *P_MIN_RANGE[belief]),
    }


def sample_lawnmower_params(trial: optuna.Trial) -> dict[str, Any]:
    return {
        "lane_spacing": trial.suggest_float("lane_spacing", 0.5, 1.5),
        "track_steps": trial.suggest_int("track_steps", 0, 40),
        "p_min": trial.suggest_float("p_min", 0.5, 0.95),
    }


def sample_greedy_params(trial: optuna.Trial) -> dict[str, Any]:
    return {
        "w_track": trial.suggest_float("w_track", 0.0, 2.0),
        "w_overlap": trial.suggest_float("w_overlap", 0.0, 4.0),
    }


def sample_planner_params(trial: optuna.Trial) -> dict[str, Any]:
    """The max-coverage planner (``baselines.planner``): look-ahead discount and weight, and the
    weights of staleness (throughout and towards the episode's end), which trade observation for
    exploration."""
    return {
        "gamma": trial.suggest_float("gamma", 0.3, 0.95),
        "w_future": trial.suggest_float("w_future", 0.0, 2.0),
        "w_explore": trial.suggest_float("w_explore", 0.0, 2.0),
        "w_finish": trial.suggest_float("w_finish", 0.0, 6.0),
        "finish_power": trial.suggest_float("finish_power", 1.0, 8.0, log=True),
    }


def sample_acmommt_filter_params(trial: optuna.Trial) -> dict[str, Any]:
    """A-CMOMMT on the filtered belief: its search space, the threshold over the filter's range."""
    return sample_acmommt_params(trial, "filter")


def sample_aco_filter_params(trial: optuna.Trial) -> dict[str, Any]:
    """ACO on the filtered belief: its search space, the threshold over the filter's range."""
    return sample_aco_params(trial, "filter")


def sample_random_params(trial: optuna.Trial) -> dict[str, Any]:
    return {}


def params_of(trial: optuna.trial.FrozenTrial, method: str) -> dict[str, Any]:
    """The method's parameter dict for a finished trial (re-derived through the sampler)."""
    from uav_marl.methods import registry

    return registry.get(method).sample(optuna.trial.FixedTrial(trial.params))
