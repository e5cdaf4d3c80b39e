"""One registry of methods: every list of methods in the suite reads it.

An entry (``MethodSpec``) says what a method is: its name and kind (``heuristic`` or ``learned``),
its parameter class, its Optuna sampler, how to build its predictor and, for a learned method, the
SB3 algorithm class, the policy class, whether the critic is centralised and whether the policy is
recurrent. Classes are named by *entry points* (``"package.module:attribute"``), resolved when
used, as Gymnasium's ``register`` does: the registry sits low in the import order (just above
``config``) and still names the high layers' classes without importing them.

The command line's ``choices``, the harness, ``tune``, the experiments' order and the tests'
parametrisation all come from here. Adding a method::

    from uav_marl.registry import register

    register("my-ctrl", kind="heuristic", predictor="my_pkg.ctrl:MyController",
             params="my_pkg.ctrl:MyParams", sampler="my_pkg.ctrl:sample_params")

A variant of a method is one registration: ``register("mappo-x", variant_of="mappo", defaults={...},
overrides={...})`` takes everything else from the base entry (see the README's "Adding your own
method"). Modules named in the environment variable
``UAV_MARL_PLUGINS`` (comma-separated) are imported after the built-ins, so their registrations
reach the command line and its worker processes.
"""

from __future__ import annotations

import dataclasses
import importlib
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

from uav_marl.config import OBSERVATION_FIELDS, ScenarioConfig

#: ``reference``: a privileged controller that reads the ground truth (``baselines.references``),
#: reported beside the contenders to show what is possible, never a teacher.
KINDS = ("heuristic", "learned", "reference")


def resolve(entry_point: str | Any) -> Any:
    """The object an entry point ``"package.module:attribute"`` names (objects pass through)."""
    if not isinstance(entry_point, str):
        return entry_point
    module, sep, attribute = entry_point.partition(":")
    if not sep or not module or not attribute:
        raise ValueError(f"entry point must look like 'package.module:attribute', got {entry_point!r}")
    obj = importlib.import_module(module)
    for part in attribute.split("."):
        obj = getattr(obj, part)
    return obj


@dataclass(frozen=True)
class MethodSpec:
    """One method of the suite.

    Attributes:
        name: the name users type (``--method``), CSV rows carry and the registry is keyed by.
        kind: ``"heuristic"`` (a controller deciding from ``TeamKnowledge``), ``"learned"`` or
            ``"reference"`` (a privileged controller: the rollout hands it the episode's
            ``WorldCopy``, the truth; its class says ``privileged = True`` and no other kind's may).
        params: entry point of the parameter dataclass (controller params, or ``TrainParams``).
        sampler: entry point of ``sample(trial) -> dict`` for ``uav-marl tune`` (``None``: the
            method cannot be tuned; ``tune`` says so).
        predictor: heuristics: entry point of the controller class (``cls(params)``); learned
            methods: ``None`` (the predictor is the trained policy, ``uav_marl.predictors``).
        algorithm: learned: entry point of the SB3 algorithm class (PPO, RecurrentPPO).
        policy: learned: entry point of the SB3 policy class.
        centralised: learned: the critic reads the global state (MAPPO) instead of the window.
        recurrent: learned: the policy carries a recurrent state between steps.
        defaults: parameter values this entry sets over the parameter class's defaults (a variant).
        overrides: ``ScenarioConfig`` fields this method is trained under (beyond the paper: e.g.
            ``{"tracking_reward": "shared"}``). When it is *evaluated*, only the fields that shape
            what it observes apply (``eval_overrides``, ``config.OBSERVATION_FIELDS``): the reward
            and the world stay the scenario's, so every method's rows report the same (the paper's)
            return on the same world. Its training curves report the reward it is trained on.
        variant_of: the entry this one is a variant of (``None`` for a method of its own); the paper
            experiments (Fig. 4) run the learned methods that are no variant.
        cost: relative training cost, for scheduling the longest runs first.
        timesteps: learned: the default training budget in environment steps of ``uav-marl train``
            (``None``: 100,000, the paper's; 0: imitation only, for a method with a teacher).
        description: one line for ``--help`` and the README.
        quick: in ``benchmark --quick`` although a variant or a reference (the flagged best
            variants and the references that bound the tables; never inherited by a variant).
    """

    name: str
    kind: str
    params: str | type
    sampler: str | Callable | None = None
    predictor: str | type | None = None
    algorithm: str | type | None = None
    policy: str | type | None = None
    centralised: bool = False
    recurrent: bool = False
    defaults: Mapping[str, Any] = field(default_factory=dict)
    overrides: Mapping[str, Any] = field(default_factory=dict)
    variant_of: str | None = None
    cost: float = 1.0
    timesteps: int | None = None
    description: str = ""
    quick: bool = False

    @property
    def in_quick_benchmark(self) -> bool:
        """``benchmark --quick`` runs the methods of their own (no variants) but the references,
        and every method flagged ``quick``: a fixed set, whatever else is registered."""
        return self.quick or (self.variant_of is None and self.kind != "reference")

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name or any(c in self.name for c in " ,/\\:"):
            raise ValueError(f"method name must be a non-empty string without spaces, ',', '/', ':', "
                             f"got {self.name!r}")
        if self.kind not in KINDS:
            raise ValueError(f"method {self.name!r}: kind must be one of {KINDS}, got {self.kind!r}")
        if self.kind in ("heuristic", "reference") and self.predictor is None:
            raise ValueError(f"{self.kind} method {self.name!r} needs a predictor (its controller class)")
        if self.kind == "learned" and (self.algorithm is None or self.policy is None):
            raise ValueError(f"learned method {self.name!r} needs an algorithm and a policy class")
        if self.timesteps is not None and (isinstance(self.timesteps, bool) or not isinstance(self.timesteps, int)
                                           or self.timesteps < 0):
            raise ValueError(f"method {self.name!r}: timesteps must be an integer >= 0 or None, got {self.timesteps!r}")
        if self.overrides:
            try:
                ScenarioConfig().replace(**self.overrides)
            except (TypeError, ValueError) as exc:
                raise type(exc)(f"method {self.name!r}: overrides: {exc}") from None

    @property
    def learned(self) -> bool:
        return self.kind == "learned"

    def params_class(self) -> type:
        return resolve(self.params)

    def sample(self, trial) -> dict[str, Any]:
        if self.sampler is None:
            raise ValueError(f"method {self.name!r} has no Optuna sampler; register it with "
                             "sampler='package.module:function' to tune it")
        return resolve(self.sampler)(trial)

    def algorithm_class(self) -> type:
        return resolve(self.algorithm)

    def policy_class(self) -> type:
        return resolve(self.policy)

    def make_params(self, values: Mapping[str, Any] | None = None):
        """The parameter dataclass from this entry's ``defaults`` and ``values``.

        Unknown keys raise ``TypeError`` naming them; bad values the class's ``ValueError``.
        """
        merged = {**self.defaults, **dict(values or {})}
        return build_dataclass(self.params_class(), merged, owner=self.name)

    def eval_overrides(self) -> dict[str, Any]:
        """The ``overrides`` that apply when the method is evaluated: those that shape what it observes
        (``config.OBSERVATION_FIELDS``); the reward and the world are the scenario's."""
        return {k: v for k, v in self.overrides.items() if k in OBSERVATION_FIELDS}

    def make_predictor(self, params: Mapping[str, Any] | None = None):
        """A heuristic's controller (learned methods are loaded with ``uav_marl.predictors``)."""
        if self.learned:
            raise ValueError(f"{self.name} is a learned method: load its policy with "
                             "uav_marl.predictors.load_policy")
        cls = resolve(self.predictor)
        privileged, name = bool(getattr(cls, "privileged", False)), getattr(cls, "__name__", cls)
        if privileged and self.kind != "reference":
            raise ValueError(f"method {self.name!r} is a {self.kind} but its class {name} is privileged (reads the "
                             "truth): only kind 'reference' may name a privileged class")
        if self.kind == "reference" and not privileged:
            raise ValueError(f"method {self.name!r} is a reference but its class {name} is not privileged: a "
                             "reference's class says privileged = True (baselines.references.Reference)")
        return cls(self.make_params(params))

    @property
    def reference(self) -> bool:
        return self.kind == "reference"


def build_dataclass(cls: type, values: Mapping[str, Any] | None, owner: str):
    """``cls(**values)``, the one check of parameter dicts: unknown keys are named (``TypeError``),
    and a value must be of its field's kind: a finite real number where the default is a number
    (an integer where it is an integer), a bool where it is a bool (``ValueError`` naming the
    field); then the class's own checks run."""
    import math
    import numbers

    values = dict(values or {})
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise TypeError(f"unknown parameter(s) {unknown} for {owner}; allowed: {', '.join(fields) or 'none'}")
    for name, value in values.items():
        default = fields[name].default
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise ValueError(f"{owner}: {name} must be true or false, got {value!r}")
        elif isinstance(default, numbers.Real) or (default is None and isinstance(value, numbers.Real)):
            if value is None and (default is None or "None" in str(fields[name].type)):
                continue  # an optional number left unset
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
                raise ValueError(f"{owner}: {name} must be a finite number, got {value!r}")
            if isinstance(default, numbers.Integral) and value != int(value):
                raise ValueError(f"{owner}: {name} must be an integer, got {value!r}")
            if isinstance(default, numbers.Integral):
                values[name] = int(value)
    return cls(**values)


REGISTRY: dict[str, MethodSpec] = {}


def register(name: str, **fields: Any) -> MethodSpec:
    """Add a method (``MethodSpec`` fields as keywords); a name already taken raises ``ValueError``.

    With ``variant_of=BASE`` the fields not given are BASE's, and ``defaults`` / ``overrides`` are
    laid over BASE's (a variant of a variant keeps both layers)."""
    if name in REGISTRY:
        raise ValueError(f"method {name!r} is already registered")
    base_name = fields.get("variant_of")
    if base_name is not None:
        base = get(base_name)
        fields["defaults"] = {**base.defaults, **dict(fields.get("defaults") or {})}
        fields["overrides"] = {**base.overrides, **dict(fields.get("overrides") or {})}
        fields = {**{f.name: getattr(base, f.name) for f in dataclasses.fields(MethodSpec)
                     if f.name not in ("name", "quick")},
                  "description": f"variant of {base_name}", **fields}
    spec = MethodSpec(name=name, **fields)
    REGISTRY[name] = spec
    return spec


def unregister(name: str) -> None:
    """Remove a method (tests and notebooks that register throwaway methods)."""
    REGISTRY.pop(name, None)


def get(name: str) -> MethodSpec:
    """The entry called ``name``; ``ValueError`` naming the choices otherwise."""
    try:
        return REGISTRY[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown method {name!r}; choose from {', '.join(REGISTRY)}") from None


def names(kind: str | None = None, variants: bool = True) -> tuple[str, ...]:
    """Registered method names in registration order, optionally of one kind; ``variants=False``
    leaves out the entries registered as a variant of another."""
    if kind is not None and kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    return tuple(n for n, s in REGISTRY.items()
                 if (kind is None or s.kind == kind) and (variants or s.variant_of is None))


# ---------------------------------------------------------------------------------- built-ins
_HEURISTICS = (
    ("random", "baselines.base:RandomController", "baselines.base:NoParams",
     "uniform over the available actions (the paper's Random)"),
    ("acmommt", "baselines.acmommt:ACMOMMTController", "baselines.acmommt:ACMOMMTParams",
     "A-CMOMMT force vectors (Parker 2002), the paper's baseline"),
    ("aco", "baselines.aco:ACOController", "baselines.aco:ACOParams",
     "ant-colony pheromone search with a tracking override, the paper's baseline"),
    ("lawnmower", "baselines.lawnmower:LawnmowerController", "baselines.lawnmower:LawnmowerParams",
     "boustrophedon strips with target following (beyond the paper)"),
    ("greedy", "baselines.greedy:GreedyController", "baselines.greedy:GreedyParams",
     "greedy expected-information move (beyond the paper)"),
)
for _name, _controller, _params, _text in _HEURISTICS:
    register(_name, kind="heuristic", predictor=_controller, params=_params,
             sampler=f"tuning.samplers:sample_{_name}_params", description=_text)

# Beyond the paper (issue 31): the heuristics on a Bayes filter of the same readings
# (``ScenarioConfig.belief_filter``, ``uav_marl.belief.filter_step``), each UAV's own (``local``).
# acmommt-filter and aco-filter: the best trial of their studies (``uav-marl tune --metric sum
# --scenario train --uavs 5 --episodes 8``, 30 trials, ``results/tuning/<method>__train__sum``).
# planner-filter: trial 9 of the two-objective study ``planner-filter__train__pareto`` (40 trials, same
# episodes), the Pareto trial with the most exploration among those observing at least 0.12 above
# the better of A-CMOMMT and ACO on the same episodes (a rule fixed before the study ran;
# ``results/ceiling/README.md``).
_FILTER = {"belief_filter": "local"}
TUNED_PLANNER = {
    "gamma": 0.7990709154214826,
    "w_future": 0.0858393589001325,
    "w_explore": 0.5973663501663988,
    "w_finish": 4.137497391627393,
    "finish_power": 2.779466810608996,
}
TUNED_ACO_FILTER = {
    "rho": 0.7044189656753846,
    "rho_regrow": 0.028313050249209024,
    "alpha": 1.863019087910685,
    "beta": 0.778815534905414,
    "q0": 0.8701747608356398,
    "info_timescale": 3.720398949526356,
    "p_min": 0.07929687446398431,
}
TUNED_ACMOMMT_FILTER = {
    "p_min": 0.07558867426446694,
    "do2": 0.34274075583895436,
    "do4_extra": 1.8194939388196394,
    "dr1": 0.95635987802838,
    "dr2": 2.60050183397073,
    "w_low": 0.044398572477731935,
}
register("planner-filter", kind="heuristic", predictor="baselines.planner:PlannerController",
         params="baselines.planner:PlannerParams", sampler="tuning.samplers:sample_planner_params",
         defaults=TUNED_PLANNER, overrides=_FILTER,
         description="max-coverage planner on each UAV's filtered belief, slack spent on stale cells "
                     "(beyond the paper)")
register("acmommt-filter", variant_of="acmommt", defaults={"belief": "filter", **TUNED_ACMOMMT_FILTER},
         overrides=_FILTER, sampler="tuning.samplers:sample_acmommt_filter_params",
         description="A-CMOMMT reading each UAV's filtered belief instead of the paper's map (beyond the paper)")
register("aco-filter", variant_of="aco", defaults={"belief": "filter", **TUNED_ACO_FILTER}, overrides=_FILTER,
         sampler="tuning.samplers:sample_aco_filter_params",
         description="ACO reading each UAV's filtered belief instead of the paper's map (beyond the paper)")
# Privileged references (kind "reference", ``baselines.references``): they read the truth and show
# what is possible; never contenders, never teachers. The planner's are planner-filter's settings:
# the belief is the only difference.
_REFERENCES = (
    ("ref-truth", "TruthPlanner", "baselines.planner:PlannerParams", TUNED_PLANNER,
     "REFERENCE: the max-coverage planner on the true targets"),
    ("ref-indisc", "InDiscPlanner", "baselines.references:InDiscParams", {**TUNED_PLANNER, "memory": 10},
     "REFERENCE: the planner on the targets seen inside the UAVs' discs (perfect detection), remembered 10 steps"),
    ("ref-indisc-m0", "InDiscPlanner", "baselines.references:InDiscParams", {**TUNED_PLANNER, "memory": 0},
     "REFERENCE: the planner on the targets inside the UAVs' discs now (perfect detection, no memory)"),
    ("ref-bound", "CoverageBound", "baselines.base:NoParams", {},
     "REFERENCE: per-step upper bound of the observation rate (best disc placement each step; unreachable)"),
)
for _name, _cls, _params, _defaults, _text in _REFERENCES:
    register(_name, kind="reference", predictor=f"baselines.references:{_cls}", params=_params, defaults=_defaults,
             description=_text, quick=_name in ("ref-truth", "ref-bound"))

_PPO = "stable_baselines3:PPO"
_RPPO = "sb3_contrib:RecurrentPPO"
_POLICY = "uav_marl.policies:MaskedActorCriticPolicy"
_RPOLICY = "uav_marl.policies:MaskedRecurrentActorCriticPolicy"
_LEARNED = (
    ("ippo", _PPO, _POLICY, False, False, 1.0, "PPO with parameter sharing, critic on the window"),
    ("rippo", _RPPO, _RPOLICY, False, True, 1.6, "IPPO with an LSTM (the paper: GRU)"),
    ("mappo", _PPO, _POLICY, True, False, 1.9, "PPO with parameter sharing, centralised critic"),
    ("rmappo", _RPPO, _RPOLICY, True, True, 2.4, "MAPPO with an LSTM (the paper: GRU)"),
)
for _name, _algo, _policy, _central, _recurrent, _cost, _text in _LEARNED:
    register(_name, kind="learned", params="uav_marl.runs:TrainParams",
             sampler="tuning.samplers:sample_ppo_params", algorithm=_algo, policy=_policy,
             centralised=_central, recurrent=_recurrent, cost=_cost, description=_text)

# Beyond the paper (issue 12), with the paper's PPO settings: the ablation's best combination for
# MAPPO (``results/ablations``), each target's tracking reward shared among the UAVs that observe it
# and exploration paid per step for the stale cells a UAV refreshes. Tuned in ``results/tuning``.
register("mappo-shared-refresh", variant_of="mappo",
         overrides={"tracking_reward": "shared", "exploration_reward": "refresh"},
         description="MAPPO trained on the shared tracking and the refresh exploration reward (beyond the paper)")
# Its best trial (mappo-shared-refresh__train__sum, trial 22: 40 finished trials x 5x10^4 steps,
# ``results/tuning/README.md``), trained longer on 3 seeds and shipped in ``results/models/mappo-tuned``.
TUNED_MAPPO = {
    "learning_rate": 0.00035020462063441654,
    "n_steps": 50,
    "batch_size": 2000,
    "n_epochs": 10,
    "gamma": 0.99,
    "gae_lambda": 0.932680162161442,
    "clip_range": 0.25749741273883825,
    "ent_coef": 0.0011596655556264765,
    "max_grad_norm": 10.0,
    "hidden": 128,
    "channels": 16,
    "normalize_reward": True,
}
register("mappo-tuned", variant_of="mappo-shared-refresh", defaults=TUNED_MAPPO,
         description="mappo-shared-refresh with the tuning study's best PPO settings (beyond the paper)")

# Imitation warm-start (issue 17, ``uav_marl.imitation``, ``results/kickstart``): mappo-tuned's network
# and reward, first cloned on A-CMOMMT's demonstrations; ``-bc`` stops there, ``-kick`` then
# fine-tunes with PPO, a critic warm-up and a decaying distillation term towards the teacher.
# Fine-tuning settings (a pilot at 5x10^4 steps: one distillation pass per rollout lost the clone
# within 4x10^4 steps, as many passes as PPO's epochs held it; ``results/kickstart/README.md``).
KICK = {
    "learning_rate": 1e-4,
    "n_epochs": 5,
    "clip_range": 0.1,
    "critic_warmup": 20_000,
    "distill_coef": 1.0,
    "distill_until": 500_000,
    "distill_epochs": 5,
}
for _teacher, _suffix in (("acmommt", ""), ("aco", "-aco")):
    register(f"mappo-bc{_suffix}", variant_of="mappo-tuned", defaults={"teacher": _teacher}, timesteps=0, cost=0.2,
             sampler="tuning.samplers:sample_bc_params",
             description=f"mappo-tuned's policy cloned on {_teacher}'s demonstrations, no RL (beyond the paper)")
    register(f"mappo-kick{_suffix}", variant_of=f"mappo-bc{_suffix}", defaults=KICK, timesteps=300_000, cost=3.0,
             sampler="tuning.samplers:sample_kick_params",
             description=f"mappo-bc{_suffix}, then PPO with a critic warm-up and a decaying distillation to "
                         f"{_teacher} (beyond the paper)")
# The 10^6-step mappo-kick-aco runs collapsed as the distillation weight faded through 0.3 -> 0
# (``results/kickstart/README.md``): here it decays to a floor of 0.5 at 2x10^5 steps and stays there.
KICK_FLOOR = {**KICK, "distill_until": 200_000, "distill_floor": 0.5}
register("mappo-kick-aco-floor", variant_of="mappo-bc-aco", defaults=KICK_FLOOR, timesteps=400_000, cost=4.0,
         sampler="tuning.samplers:sample_kick_params",
         description="mappo-kick-aco with the distillation to ACO kept at a floor of 0.5 (beyond the paper)")
# DAgger (Ross et al. 2011) from the clone: the learner acts, ACO labels its states, and only the
# distillation moves the actor (PPO fits the critic alone); no reinforcement learning of the actor.
# 640 demonstration episodes (pilots on validation seeds: held-out agreement 0.89-0.90 against
# 0.85-0.86 from 160; ``results/kickstart/README.md``).
DAGGER = {**KICK, "bc_episodes": 640, "learning_rate": 3e-4, "critic_warmup": 0,
          "distill_floor": KICK["distill_coef"], "dagger_until": 10**9}
register("mappo-dagger-aco", variant_of="mappo-bc-aco", defaults=DAGGER, timesteps=100_000, cost=1.0,
         sampler="tuning.samplers:sample_dagger_params",
         description="mappo-bc-aco, then DAgger on ACO's actions in the learner's own states (beyond the paper)")
register("mappo-dagger", variant_of="mappo-bc", defaults=DAGGER, timesteps=100_000, cost=1.0,
         sampler="tuning.samplers:sample_dagger_params",
         description="mappo-bc, then DAgger on A-CMOMMT's actions in the learner's own states (beyond the paper)")
# Then PPO: DAgger for 10^5 steps (the critic fitted meanwhile), then PPO at DAgger's step size
# with the distillation weight falling to a floor of 0.5 at 3x10^5 steps, on a training reward that
# pays exploration ten times as much (w_explore 10). On mappo-tuned's reward the refresh term is
# about 2% of a teacher's return (ACO: tracking 491, refresh 10.8, overlap -49 per UAV and episode),
# and PPO on it trades exploration for observation (``results/kickstart/README.md``); at 10 it is
# about a fifth.
DAGGER_KICK = {**DAGGER, "dagger_until": 100_000, "distill_until": 300_000, "distill_floor": 0.5}
register("mappo-dagger-kick-aco", variant_of="mappo-dagger-aco", defaults=DAGGER_KICK, overrides={"w_explore": 10.0},
         timesteps=300_000, cost=3.0, sampler="tuning.samplers:sample_kick_params",
         description="mappo-dagger-aco, then PPO with a distillation floor on a reward paying exploration "
                     "ten times (beyond the paper)")

# The same DAgger, then the same PPO, on the finite-horizon task the metrics measure: the clock
# ``t / T`` in the observation and the critic's state, the time limit terminal (no bootstrap), and
# exploration paid as the exploration rate (9) itself accrues (``exploration_reward="coverage"``).
# w_explore 100 prices the exchange between the rates a little above the one the two heuristics
# make (A-CMOMMT -> ACO: -0.006 observation for +0.022 exploration on held-out seeds): one unit of
# observation is worth about 818 of the shared tracking reward per UAV and episode, one of
# exploration 2.76 w_explore, so the two trade evenly at w_explore = 80 (``results/kickstart/README.md``).
CLOCK_OVERRIDES = {"obs_clock": True, "exploration_reward": "coverage", "w_explore": 100.0}
register("mappo-dagger-kick-aco-clock", variant_of="mappo-dagger-aco", defaults=DAGGER_KICK,
         overrides=CLOCK_OVERRIDES,
         timesteps=300_000, cost=3.0, sampler="tuning.samplers:sample_kick_params",
         description="mappo-dagger-kick-aco on the finite-horizon task: the clock observed, the exploration "
                     "rate as reward (beyond the paper)")
# mappo-dagger-aco, then one step of policy iteration on a critic of each UAV's own action fitted on
# branched worlds (``uav_marl.improve``): 400 labelled episodes, the exploration gain weighted 0.6,
# tau 0.2 (the pilot ``pilot-fpi``'s settings, fixed on seed 0's validation episodes; results/kickstart).
register("mappo-fpi-aco", variant_of="mappo-dagger-aco", defaults={**DAGGER, "improve_episodes": 400},
         cost=5.0, quick=True,
         description="mappo-dagger-aco, then one soft policy-iteration step on a critic fitted on branched "
                     "worlds, merged exactly into a policy of twice the width (beyond the paper)")

# Beyond the paper (issue 35): the student sees what its teacher sees. mappo-tuned's network cloned
# on planner-filter's demonstrations, observing the window of its own filtered belief beside the
# paper's channels and the clock (the teacher's staleness weight grows with it), an 11x11 window;
# no RL. 3 shipped seeds; on the ceiling seeds 0.729 / 0.945 against its teacher's 0.737 / 0.949
# (``results/ceiling/README.md``).
register("mappo-bc-planner", variant_of="mappo-bc-aco", defaults={"teacher": "planner-filter", "bc_episodes": 320},
         quick=True, overrides={"belief_filter": "local", "obs_filter": True, "obs_clock": True, "obs_size": 11},
         description="mappo-tuned's policy cloned on planner-filter's demonstrations, observing the filtered "
                     "belief and the clock, no RL (beyond the paper)")
# mappo-dagger-aco's DAgger on planner-filter: the learner acts, planner-filter labels its states,
# only the distillation moves the actor, from the 320-episode clone above (issue 35).
register("mappo-dagger-planner", variant_of="mappo-bc-planner", defaults={**DAGGER, "bc_episodes": 320},
         timesteps=100_000, cost=1.5, sampler="tuning.samplers:sample_dagger_params",
         description="mappo-bc-planner, then DAgger on planner-filter's actions in the learner's own states "
                     "(beyond the paper)")
# mappo-dagger-planner, then mappo-fpi-aco's soft policy-iteration step on a critic fitted on branched
# worlds (uav_marl.improve), with mappo-fpi-aco's settings.
register("mappo-fpi-planner", variant_of="mappo-dagger-planner", defaults={"improve_episodes": 400}, cost=5.0,
         description="mappo-dagger-planner, then one soft policy-iteration step on a critic fitted on branched "
                     "worlds (beyond the paper)")


# mappo-dagger-planner, then mappo-dagger-kick-aco's PPO: from the DAgger run, PPO with the distillation
# to planner-filter falling to a floor of 0.5, on the reward paying exploration ten times (issue 35:
# RL on the filtered belief).
register("mappo-dagger-kick-planner", variant_of="mappo-dagger-planner",
         defaults={**DAGGER_KICK, "bc_episodes": 320}, overrides={"w_explore": 10.0}, timesteps=300_000, cost=4.0,
         sampler="tuning.samplers:sample_kick_params",
         description="mappo-dagger-planner, then PPO with a distillation floor to planner-filter on a reward "
                     "paying exploration ten times (beyond the paper)")


class PluginError(ImportError):
    """A module named in ``UAV_MARL_PLUGINS`` could not be loaded."""


#: What went wrong loading ``$UAV_MARL_PLUGINS`` when this module was imported (one line each); the
#: command line refuses to run with any (``--help`` and ``--version`` still answer, with a warning).
PLUGIN_ERRORS: list[str] = []


def _plugin_failure(module: str, exc: BaseException) -> str:
    if isinstance(exc, ModuleNotFoundError) and exc.name is not None and module.startswith(exc.name):
        return (f"UAV_MARL_PLUGINS names {module!r}, which is not found (looked in the current folder "
                "and on sys.path; set PYTHONPATH for a module elsewhere)")
    text = str(exc).splitlines()[0] if str(exc) else ""
    return f"UAV_MARL_PLUGINS module {module!r} failed to load: {type(exc).__name__}: {text}"


def load_plugins(names: str | None = None, strict: bool = True) -> list[str]:
    """Import the modules in ``names`` (default: ``$UAV_MARL_PLUGINS``, comma-separated); they call
    ``register``. The current folder is searched after ``sys.path`` (a console script's path does
    not hold it, ``python -m`` does), so ``UAV_MARL_PLUGINS=my_methods uav-marl ...`` finds
    ``./my_methods.py``. A module that cannot be found, raises while importing or registers a name
    that is taken raises ``PluginError`` naming it (``strict=False``: returns the messages instead).
    """
    import os
    import sys

    errors = []
    for module in filter(None, (m.strip() for m in (names if names is not None else
                                                      os.environ.get("UAV_MARL_PLUGINS", "")).split(","))):
        cwd = os.getcwd()
        added = cwd not in sys.path
        if added:
            sys.path.append(cwd)
        try:
            importlib.import_module(module)
        except (Exception, SystemExit) as exc:  # not found, the plugin's own error (or exit), a name taken
            if strict:
                raise PluginError(_plugin_failure(module, exc)) from exc
            errors.append(_plugin_failure(module, exc))
        finally:
            if added and cwd in sys.path:
                sys.path.remove(cwd)
    return errors


PLUGIN_ERRORS.extend(load_plugins(strict=False))
if PLUGIN_ERRORS:
    import warnings

    from uav_marl.errors import PluginWarning

    for _message in PLUGIN_ERRORS:
        warnings.warn(_message, PluginWarning, stacklevel=2)
