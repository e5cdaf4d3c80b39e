"""One registry of methods: every list of methods in the suite reads it.

An entry (``MethodSpec``) says what a method is: its name and kind (``heuristic`` or ``learned``),
its parameter class, its Optuna sampler, how to build its predictor and, for a learned method, the
SB3 algorithm class, the policy class, whether the critic is centralised and whether the policy is
recurrent. Classes are named by *entry points* (``"package.module:attribute"``), resolved when
used, as Gymnasium's ``register`` does: the registry sits low in the import order (just above
``config``) and still names the high layers' classes without importing them.

The command line's ``choices``, the harness, ``tune``, the experiments' order and the tests'
parametrisation all come from here. Adding a method::

    from uav_marl.methods.registry import register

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

from uav_marl.sim.config import OBSERVATION_FIELDS, ScenarioConfig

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
            methods: ``None`` (the predictor is the trained policy, ``uav_marl.policy.predictors``).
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
        """A heuristic's controller (learned methods are loaded with ``uav_marl.policy.predictors``)."""
        if self.learned:
            raise ValueError(f"{self.name} is a learned method: load its policy with "
                             "uav_marl.policy.predictors.load_policy")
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
