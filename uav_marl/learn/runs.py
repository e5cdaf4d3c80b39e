"""What a training run is, without the training: ``TrainParams``, ``RunSpec``, the learning curve's
rows, checkpoints on disk, and the policy evaluation the curves use.

Nothing here imports Stable-Baselines3 or torch at import time (``uav_marl.learn.train`` trains,
``uav_marl.learn.callbacks`` holds the SB3 callbacks), so the command line and the tuner can build their
parsers and specs quickly.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from uav_marl.common.seeds import EVAL_SEED_BASE, FINAL_SEED_BASE  # noqa: F401  (every seed range: uav_marl.common.seeds)
from uav_marl.methods import registry
from uav_marl.sim.config import SCENARIOS, ScenarioConfig, get_scenario
from uav_marl.sim.rollout import ACTION_MODES, run_episodes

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
        teacher: a registered heuristic to start from (``uav_marl.learn.imitation``): before any
            reinforcement learning the policy is cloned on its demonstrations; ``None`` = no
            imitation (the paper's training).
        bc_episodes: demonstration episodes of the teacher (training scenario, own seeds).
        bc_point_episodes: beyond the paper; demonstration episodes of each of Fig. 7's twelve points
            too (``imitation.point_configs``: their scenarios, observed as the run observes and as long; the
            seeds after the training scenario's), all cloned as one set of UAV episodes
            (``imitation.mixed_demonstrations``). 0: the training scenario's only.
        bc_epochs: behaviour-cloning passes over the demonstrations.
        bc_batch_size: behaviour-cloning minibatch, in agent transitions (recurrent policies: whole
            UAV episodes adding up to about as many).
        bc_learning_rate: Adam step size of behaviour cloning (its own optimizer).
        critic_warmup: environment steps of reinforcement learning with the actor frozen, so the
            critic is fitted on the cloned policy's own rollouts before the actor moves.
        distill_coef: weight of the distillation term towards the teacher (cross-entropy to the
            teacher's action in the learner's own states) at the start of reinforcement learning.
        distill_until: environment steps over which that weight decays linearly to ``distill_floor``.
        distill_floor: the weight from ``distill_until`` on (0: the distillation stops; above 0 the
            learner stays tied to its teacher for the whole run); at most ``distill_coef``.
        distill_epochs: distillation passes over each rollout.
        dagger_until: up to this environment step (the rollouts after the critic warm-up that end
            at or before it) only the distillation moves the actor: PPO's update fits the critic and
            leaves the actor where it is, so the policy learns the teacher's actions in its own
            states (DAgger, Ross et al. 2011); PPO moves it too after that step. At or past the
            run's last rollout: DAgger only. 0: no such phase. In the phase only the learning rate
            sets the step: Adam ignores the distillation weight's scale when it is the actor's only loss.
        improve_episodes: after the rest of the run, one step of policy iteration on a critic fitted
            on branched worlds (``uav_marl.learn.improve``) labelled on this many episodes; the run's
            ``policy.json`` is then the improved policy (twice the width; the start is kept in
            ``improve/start.json``). 0: no such step. Feed-forward policies of the ``paper`` layout.
        improve_w: the exploration gain's weight in the step's advantage ``A_obs + w A_expl``.
        improve_tau: the step's temperature, ``pi exp(A / tau)``, in units of ``A``'s labels'
            standard deviation.
        improve_horizon: steps every branch follows the policy for (its labels' horizon).
        improve_futures: fresh random futures per labelled state, shared by its branches.
        improve_every: every how many steps of an episode a state is labelled.
        improve_epochs: passes of the critic's fit over the labelled states.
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
    bc_point_episodes: int = 0
    bc_epochs: int = 8
    bc_batch_size: int = 512
    bc_learning_rate: float = 1e-3
    critic_warmup: int = 0
    distill_coef: float = 0.0
    distill_until: int = 200_000
    distill_epochs: int = 1
    distill_floor: float = 0.0
    dagger_until: int = 0
    improve_episodes: int = 0
    improve_w: float = 0.6
    improve_tau: float = 0.2
    improve_horizon: int = 10
    improve_futures: int = 2
    improve_every: int = 4
    improve_epochs: int = 8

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
        if self.critic_warmup < 0 or self.distill_coef < 0 or self.dagger_until < 0:
            raise ValueError("train parameters: critic_warmup, distill_coef and dagger_until must be >= 0")
        if not 0 <= self.distill_floor <= self.distill_coef:
            raise ValueError(f"train parameter distill_floor must be in [0, distill_coef = {self.distill_coef!r}], "
                             f"got {self.distill_floor!r}")
        if self.teacher is not None:
            heuristics = registry.names("heuristic")
            if self.teacher not in heuristics:
                raise ValueError(f"train parameter teacher must be a heuristic ({', '.join(heuristics)}), "
                                 f"got {self.teacher!r}")
        elif self.distill_coef > 0:
            raise ValueError("train parameter distill_coef > 0 needs a teacher")
        if self.dagger_until > 0:
            if not self.distills:
                raise ValueError("train parameter dagger_until needs the distillation (a teacher and distill_coef > 0)")
            if self.dagger_until <= self.critic_warmup:
                raise ValueError(f"train parameter dagger_until must be 0 or above critic_warmup = "
                                 f"{self.critic_warmup!r} (the DAgger phase follows the warm-up), "
                                 f"got {self.dagger_until!r}")
            if self.dagger_until > self.distill_until and self.distill_floor == 0:
                raise ValueError(f"train parameter dagger_until = {self.dagger_until!r} is past distill_until = "
                                 f"{self.distill_until!r} with distill_floor 0: nothing would move the actor there")
        if self.bc_point_episodes < 0:
            raise ValueError(f"train parameter bc_point_episodes must be >= 0, got {self.bc_point_episodes!r}")
        if self.bc_point_episodes and self.teacher is None:
            raise ValueError("train parameter bc_point_episodes > 0 needs a teacher")
        for name in ("improve_episodes", "improve_w"):
            if getattr(self, name) < 0:
                raise ValueError(f"train parameter {name} must be >= 0, got {getattr(self, name)!r}")
        for name in ("improve_tau", "improve_horizon", "improve_futures", "improve_every", "improve_epochs"):
            if not getattr(self, name) > 0:
                raise ValueError(f"train parameter {name} must be > 0, got {getattr(self, name)!r}")
        if self.improve_episodes and self.layout != "paper":
            raise ValueError("train parameter improve_episodes > 0 needs layout 'paper' (the improved policy is "
                             f"merged layer by layer), got layout {self.layout!r}")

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


# ---------------------------------------------------------------------------------- prediction
def policy_predictor(model, algo: str, obs_size: int):
    """The policy of an SB3 model being trained (or loaded) as a batched harness predictor."""
    from uav_marl.policy.predictors import PolicyPredictor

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
    # another run's folder: a new run starts from its newest checkpoint's weights (``learning.init_from_run``)
    init_from: str | None = None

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


def mean_or_nan(values) -> float:
    return float(np.mean(values)) if len(values) else float("nan")


class TrainingStopped(Exception):
    """A callback stopped training early (``_on_step`` returned False): e.g. a pruned trial."""


def append_curve(path: Path, row: dict[str, Any]) -> None:
    """One learning-curve row, appended and flushed (a header first in a new file). A missing
    value (absent, ``None`` or NaN) is the empty field, as pandas writes it when a resume rewrites
    the file (``learning._truncate_curve``), so a curve reads the same before and after one."""
    import csv
    import math

    def field(value):
        return "" if value is None or (isinstance(value, float) and math.isnan(value)) else value

    new = not path.exists() or path.stat().st_size == 0
    with open(path, "a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CURVE_FIELDS, lineterminator="\n")
        if new:
            w.writeheader()
        w.writerow({k: field(row.get(k)) for k in CURVE_FIELDS})


#: The checkpoint format: ``state_{env_steps}.pt`` (tensors only) beside ``state_{env_steps}.json``.
CHECKPOINT_FORMAT = "uav-marl-checkpoint/1"
#: ``envs`` of a checkpoint taken before the environment copies were first reset (after cloning
#: or ``--init-from``): a resume resets them from the run's seed, as the run itself did.
FRESH_ENVS = "fresh"


def save_checkpoint(model, directory: Path, env_steps: int, keep: int | None = None,
                    envs: list[dict[str, Any]] | str | None = None) -> Path:
    """A checkpoint with everything the next rollout depends on, in no pickle: a layout change of this
    package cannot break it, and it loads with ``torch.load(weights_only=True)`` and ``json``.

    ``state_{env_steps}.pt`` holds tensors: the policy's and the optimizer's state dicts and torch's
    generator states (CPU, and CUDA where there is one). ``state_{env_steps}.json`` holds the rest:
    SB3's counters, numpy's and Python's generator states, the reward normaliser's statistics, and
    ``envs``: each environment copy's episode start (``UavVecEnv.episode_start_states``, at an
    episode boundary: a resume from it is exact), ``FRESH_ENVS`` (before the first reset) or None
    (mid-episode: a resume starts new episodes, not exact). Each file is written then renamed into
    place, the JSON last: it names the ``.pt``'s SHA-256, so a checkpoint whose JSON exists is
    whole. ``keep``: then delete all but the newest ``keep`` checkpoints (small run folders that can
    be committed)."""
    import hashlib
    import io
    import random

    import torch as th
    from stable_baselines3.common.vec_env import VecNormalize

    directory.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    tensors = {"policy": model.policy.state_dict(), "optimizer": model.policy.optimizer.state_dict(),
               "torch_rng": th.get_rng_state()}
    if th.cuda.is_available():  # a run on a GPU samples its actions from the CUDA generators
        tensors["cuda_rng"] = th.cuda.get_rng_state_all()
    th.save(tensors, buf)
    data = buf.getvalue()
    pt, js = directory / f"state_{env_steps:09d}.pt", directory / f"state_{env_steps:09d}.json"
    tmp = directory / f".{pt.name}.tmp"
    tmp.write_bytes(data)
    tmp.replace(pt)
    np_state = np.random.get_state()
    env = model.get_env()
    normaliser = None
    if isinstance(env, VecNormalize):
        normaliser = {"mean": float(env.ret_rms.mean), "var": float(env.ret_rms.var), "count": float(env.ret_rms.count)}
    write_json(js, {
        "format": CHECKPOINT_FORMAT, "env_steps": int(env_steps), "num_timesteps": int(model.num_timesteps),
        "sha256": hashlib.sha256(data).hexdigest(),
        "numpy_rng": {"keys": np_state[1].tolist(), "pos": int(np_state[2]), "has_gauss": int(np_state[3]),
                      "cached_gaussian": float(np_state[4])},
        "python_rng": [random.getstate()[0], list(random.getstate()[1]), random.getstate()[2]],
        "normaliser": normaliser, "envs": envs,
    })
    if keep is not None:
        for old, _ in checkpoints(directory)[keep:]:
            remove_checkpoint(old)
        for orphan in directory.glob("state_*.pt"):  # a .pt whose JSON was never written (a crash between them)
            if not orphan.with_suffix(".json").exists() and orphan != pt:
                orphan.unlink(missing_ok=True)
        for tmp_file in directory.glob(".state_*.tmp"):
            tmp_file.unlink(missing_ok=True)
    return js


def remove_checkpoint(path: Path) -> None:
    """Delete a checkpoint of either format (the JSON or the old model zip, with its companion)."""
    if path.suffix == ".json":
        path.unlink(missing_ok=True)  # the JSON first: a checkpoint without it is no checkpoint
        path.with_suffix(".pt").unlink(missing_ok=True)
    else:
        path.unlink(missing_ok=True)
        steps = path.stem.split("_")[1]
        (path.parent / f"vecnormalize_{steps}.pkl").unlink(missing_ok=True)


def checkpoints(directory: Path) -> list[tuple[Path, int]]:
    """The run's checkpoints, newest first: ``state_*.json`` (this format) and ``model_*.zip``
    (the SB3 zips of earlier releases, which still resume, not exactly); at equal steps the new one
    first."""
    found = []
    for pattern, rank in (("state_*.json", 1), ("model_*.zip", 0)):
        for path in directory.glob(pattern):
            try:
                found.append((path, int(path.stem.split("_")[1]), rank))
            except (IndexError, ValueError):
                continue
    return [(p, steps) for p, steps, _ in sorted(found, key=lambda c: (-c[1], -c[2]))]


def read_checkpoint(path: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """A ``state_*.json`` checkpoint and its tensors, checked: ``ValueError`` naming the file when
    either is unreadable, of another format, or the ``.pt`` does not match the JSON's SHA-256."""
    from uav_marl.policy.predictors import load_tensors, read_record

    meta = read_record(path, CHECKPOINT_FORMAT, "checkpoint")
    return meta, load_tensors(path.with_suffix(".pt"), meta.get("sha256"), path.name)


def latest_checkpoint(directory: Path) -> tuple[Path, int] | None:
    found = checkpoints(directory)
    return found[0] if found else None


#: A run's evaluation and checkpoint cadence (``run.json`` records it; a resume keeps it).
CADENCE_DEFAULTS = {"eval_every": 10_000, "eval_episodes": 5, "checkpoint_every": 10_000}


def whole_rollouts(env_steps: int, params: TrainParams) -> int:
    """The budget SB3 runs for ``env_steps``: whole rollouts, up to the first that reaches it."""
    per_rollout = params.n_envs * params.n_steps
    return -(-env_steps // per_rollout) * per_rollout


def env_steps_of(model, n_uavs: int) -> int:
    """Environment steps behind an SB3 model's ``num_timesteps`` (agent steps: one per UAV)."""
    return model.num_timesteps // n_uavs


#: A run's stages, in order (``uav_marl.learn.train``): the start (a fresh network, another run's
#: weights or the clone of a teacher, as checkpoint 0, or the newest checkpoint on a resume), the
#: evaluation at step 0, reinforcement learning to the budget, the final evaluation, the export of
#: the policy and, with ``improve_episodes``, the fitted-critic step. ``run.json``'s ``stages``
#: lists those done; extending a run to a larger budget strikes out those after ``reinforce``.
STAGES = ("start", "initial_evaluation", "reinforce", "final_evaluation", "export", "improve")


class RunFolder:
    """A run's folder and its record: the one owner of its files' names and of ``run.json``, read
    once and rewritten atomically (``write_json``)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.record_path = self.path / "run.json"
        self.curve = self.path / "learning_curve.csv"
        self.checkpoints = self.path / "checkpoints"
        self.model_zip = self.path / "model.zip"
        self.policy_json = self.path / "policy.json"
        self.final_eval = self.path / "final_eval.json"
        self._record: dict | None = None

    @property
    def name(self) -> str:
        return self.path.name

    def has_record(self) -> bool:
        return self._record is not None or self.record_path.exists()

    def record(self) -> dict:
        """``run.json`` (parsed on first use); a damaged one is refused in one line naming it."""
        from uav_marl.common.errors import UsageError

        if self._record is None:
            try:
                self._record = json.loads(self.record_path.read_text())
                if not isinstance(self._record, dict):
                    raise TypeError(f"a JSON {type(self._record).__name__}, not an object")
            except (OSError, UnicodeDecodeError, json.JSONDecodeError, TypeError) as exc:
                self._record = None
                raise UsageError(f"{self.record_path} cannot be read ({type(exc).__name__}: {exc}); remove the "
                                 "run folder to start again") from None
        return self._record

    def write_record(self, record: dict) -> None:
        write_json(self.record_path, record)
        self._record = record

    def done(self) -> list[str]:
        """The stages recorded as done (none for a record of an earlier release, which kept none)."""
        return list(self.record().get("stages", [])) if self.has_record() else []

    def mark_done(self, stage: str) -> None:
        if stage not in STAGES:
            raise ValueError(f"unknown stage {stage!r}; the stages are {', '.join(STAGES)}")
        record = self.record()
        if stage not in record.get("stages", []):
            self.write_record({**record, "stages": [*record.get("stages", []), stage]})

    def finished(self) -> bool:
        """The final evaluation and the model, as SB3's zip or (a committed run folder, which keeps
        no pickle) the shipped-format policy."""
        return self.final_eval.exists() and (self.model_zip.exists() or self.policy_json.exists())


def write_json(path: Path, data: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=2, default=str) + "\n")
    tmp.replace(path)
