"""Trained policies as batched predictors for the harness, and the shipped-policy format.

- ``PolicyPredictor``: a (masked, possibly recurrent) SB3 policy answering
  ``action_probabilities(observations, masks, state, episode_start)`` for any number of UAV rows.
- ``export_policy`` / ``load_policy``: the shipped format (the actor's weights + JSON, no pickles).
- ``load_sb3_policy``: an SB3 ``.zip`` of this suite as a predictor.
"""

from __future__ import annotations

import math
from typing import Any

import torch as th
from gymnasium import spaces

from uav_marl.common.memory import check_fits
from uav_marl.policy.networks import CRITIC_PREFIXES, parameter_shapes, policy_kwargs
from uav_marl.sim.grid import MAX_OBSERVATION_CHANNELS

#: Version tag of the shipped policy format (weights + JSON, no pickles).
POLICY_FORMAT = "uav-marl-policy/1"
ALIAS_PREFIX = "pi_features_extractor."


def actor_observation_space(obs_size: int, channels: int = 3) -> spaces.Dict:
    """What the actor reads: the ``(channels, L_o, L_o)`` window and the 9 action-mask values."""
    import numpy as np

    return spaces.Dict({
        "obs": spaces.Box(0.0, 1.0, (channels, obs_size, obs_size), dtype=np.float32),
        "action_mask": spaces.Box(0.0, 1.0, (9,), dtype=np.float32),
    })


class PolicyPredictor:
    """A trained (masked) policy as a batched predictor for ``uav_marl.sim.rollout``.

    ``action_probabilities`` answers for any number of UAV rows at once, so the rollout steps many
    episodes with one forward pass; the policy reads only each UAV's window and action mask, so it
    runs on any scenario with the training ``obs_size`` (the paper's transfer test).
    """

    def __init__(self, policy, method: str, recurrent: bool, obs_size: int, info: dict | None = None,
                 device: str = "cpu", channels: int = 3):
        self.device = resolve_device(device)
        self.channels = channels
        self.policy = policy.to(self.device)
        self.method = method
        self.recurrent = recurrent
        self.obs_size = obs_size
        self.info = dict(info or {})
        self.rng = None

    def initial_state(self, rows: int):
        if not self.recurrent:
            return None
        lstm = self.policy.lstm_actor
        shape = (lstm.num_layers, rows, lstm.hidden_size)
        return th.zeros(shape, device=self.device), th.zeros(shape, device=self.device)

    def action_probabilities(self, observations, masks, state=None, episode_start=None):
        """``(rows, 9)`` action probabilities (unavailable actions 0) and the next recurrent state."""
        import numpy as np

        if observations.shape[-3:] != (self.channels, self.obs_size, self.obs_size):
            raise ValueError(f"{self.method} was trained on {self.channels}x{self.obs_size}x{self.obs_size} "
                             f"observations (obs_size, obs_summary, obs_filter, obs_order, obs_claims, obs_clock), "
                             f"got {'x'.join(map(str, observations.shape[-3:]))}")
        obs = {"obs": th.as_tensor(observations, dtype=th.float32, device=self.device),
               "action_mask": th.as_tensor(np.asarray(masks, dtype=np.float32), device=self.device)}
        with th.no_grad():
            if self.recurrent:
                rows = len(observations)
                if state is None:
                    state = self.initial_state(rows)
                starts = th.as_tensor(np.ones(rows) if episode_start is None else episode_start, dtype=th.float32,
                                      device=self.device)
                dist, state = self.policy.get_distribution(obs, state, starts)
            else:
                dist = self.policy.get_distribution(obs)
            probs = dist.distribution.probs.cpu().numpy().astype(np.float64)
        return probs, state


def resolve_device(device: str | th.device = "cpu") -> th.device:
    """``auto`` (CUDA when torch sees it, else CPU), ``cpu`` or ``cuda`` (or a ``torch.device``)."""
    if isinstance(device, th.device):
        return device
    if device not in ("auto", "cpu", "cuda"):
        raise ValueError(f"device must be auto, cpu or cuda, got {device!r}")
    if device == "cuda" and not th.cuda.is_available():
        raise ValueError("device cuda asked for, but torch sees no CUDA device")
    return th.device("cuda" if device == "auto" and th.cuda.is_available() else ("cpu" if device == "auto" else device))


def export_policy(policy, path, meta: dict) -> tuple[Any, Any]:
    """Ship ``policy``'s actor: ``path.pt`` (tensors only, loaded with ``weights_only=True``) and
    ``path.json`` (``meta`` plus the format tag, the parameter count and the weights' SHA-256).

    ``meta`` must hold ``method``, ``recurrent``, ``obs_size`` and ``params`` (a ``TrainParams``
    dict). Both files are written to a temporary name and renamed into place.
    """
    import hashlib
    import io
    import json
    from pathlib import Path

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # ``pi_features_extractor`` is SB3's alias of ``features_extractor``: stored once.
    weights = {k: v.detach().cpu() for k, v in policy.state_dict().items()
               if not k.startswith(CRITIC_PREFIXES + (ALIAS_PREFIX,))}
    buffer = io.BytesIO()
    th.save(weights, buffer)
    data = buffer.getvalue()
    info = {"format": POLICY_FORMAT, **meta, "parameters": int(sum(v.numel() for v in weights.values())),
            "sha256": hashlib.sha256(data).hexdigest()}
    pt, js = path.with_suffix(".pt"), path.with_suffix(".json")
    tmp_pt, tmp_js = pt.with_name(f".{pt.name}.tmp"), js.with_name(f".{js.name}.tmp")
    tmp_pt.write_bytes(data)
    tmp_js.write_text(json.dumps(info, indent=2, default=str) + "\n")
    tmp_pt.replace(pt)
    tmp_js.replace(js)
    return pt, js


def load_error(exc: BaseException) -> str:
    """A file that did not load, in one line: the exception's type and first line. Torch's advice to
    retry with ``weights_only=False`` is never repeated: that unpickles arbitrary code, unsafe for a
    file that is damaged or not trusted."""
    text = str(exc).strip()
    first = text.splitlines()[0] if text else ""
    if "weights_only" in text or "Weights only load failed" in first:
        first = "not a file of tensors (damaged, truncated, or holding other objects)"
    return f"{type(exc).__name__}: {first}" if first else type(exc).__name__


def read_record(js, fmt: str, what: str) -> dict[str, Any]:
    """The JSON record ``js`` of format ``fmt`` (a policy file, a checkpoint): ``ValueError``
    naming the file when it does not read or is of another format."""
    import json
    from pathlib import Path

    js = Path(js)
    try:
        info = json.loads(js.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"cannot read {what} {js}: {exc}") from None
    if not isinstance(info, dict) or info.get("format") != fmt:
        raise ValueError(f"{js} is not a {what} (format {fmt!r})")
    return info


def load_tensors(pt, sha256: str | None, record_name: str) -> Any:
    """The tensors of ``pt``, checked against the SHA-256 its JSON record names and loaded with
    ``torch.load(weights_only=True)``: nothing is unpickled. ``ValueError`` naming the file."""
    import hashlib
    import io

    try:
        data = pt.read_bytes()
    except OSError as exc:
        raise ValueError(f"cannot read {pt}: {exc.strerror or exc}") from None
    if hashlib.sha256(data).hexdigest() != sha256:
        raise ValueError(f"{pt} does not match {record_name} (SHA-256 differs): damaged or replaced")
    try:
        return th.load(io.BytesIO(data), weights_only=True, map_location="cpu")
    except Exception as exc:  # random bytes, a truncated file, objects other than tensors
        raise ValueError(f"{pt}: the tensors do not load ({load_error(exc)})") from None


def load_policy(path, expect_method: str | None = None, params_class=None, device: str = "cpu") -> PolicyPredictor:
    """A shipped policy (``.json`` + ``.pt``) as a ``PolicyPredictor``, checked before use.

    Raises ``ValueError`` naming the file and what is wrong: not a policy file, another method than
    ``expect_method``, weights that do not match their JSON (hash, shapes). Nothing is unpickled:
    the weights load with ``torch.load(weights_only=True)``.
    """
    from pathlib import Path

    from uav_marl.methods import registry

    path = Path(path)
    js, pt = path.with_suffix(".json"), path.with_suffix(".pt")
    info = read_record(js, POLICY_FORMAT, "uav-marl policy file")
    method = info.get("method")
    if expect_method is not None and method != expect_method:
        raise ValueError(f"{js} holds a {method} policy, not {expect_method}")
    try:
        spec = registry.get(info.get("algo", method))
    except ValueError as exc:
        raise ValueError(f"{js}: {exc}") from None
    if not spec.learned:
        raise ValueError(f"{js}: {spec.name} is not a learned method")
    weights = load_tensors(pt, info.get("sha256"), js.name)
    params, obs_size, channels = _policy_fields(js, info, params_class or spec.params_class())
    if not isinstance(weights, dict) or not all(isinstance(v, th.Tensor) for v in weights.values()):
        raise ValueError(f"{pt} does not hold a state dict of tensors")
    weights.update({ALIAS_PREFIX + k[len("features_extractor."):]: v for k, v in list(weights.items())
                    if k.startswith("features_extractor.")})
    # The policy the JSON describes, measured on torch's meta device before anything is allocated:
    # a JSON edited to another size is refused here, not after minutes of initialising its layers.
    space, kwargs = actor_observation_space(obs_size, channels), policy_kwargs(params, spec.centralised, spec.recurrent,
                                                                               inference=True)
    try:
        shapes = parameter_shapes(spec.policy_class(), space, spaces.Discrete(9), kwargs)
    except (RuntimeError, ValueError, OverflowError) as exc:
        raise ValueError(f"{js}: its params describe a network that cannot be built ({type(exc).__name__})") from None
    wrong = [k for k, v in weights.items() if k in shapes and tuple(v.shape) != shapes[k]]
    if wrong:
        raise ValueError(f"{pt}: weights do not fit the {spec.name} policy {js.name} describes ({wrong[0]}: "
                         f"{tuple(weights[wrong[0]].shape)} in the weights, {shapes[wrong[0]]} by its params)")
    check_fits(8.0 * sum(math.prod(s) for s in shapes.values()), f"{js} params",
               f"the {spec.name} policy it describes")
    # No orthogonal initialisation: every actor weight is overwritten by the file's.
    policy = spec.policy_class()(space, spaces.Discrete(9), lambda _: 0.0, **kwargs, ortho_init=False)
    try:
        missing, unexpected = policy.load_state_dict(weights, strict=False)
    except RuntimeError as exc:
        raise ValueError(f"{pt}: weights do not fit the {spec.name} policy: {str(exc).splitlines()[0]}") from None
    missing = [k for k in missing if not k.startswith(CRITIC_PREFIXES)]
    if missing or unexpected:
        raise ValueError(f"{pt}: weights do not fit the {spec.name} policy (missing {missing[:3]}, "
                         f"unexpected {unexpected[:3]})")
    policy.set_training_mode(False)
    return PolicyPredictor(policy, info.get("name", method), spec.recurrent, obs_size, info, device=device,
                           channels=channels)


def _policy_fields(js, info: dict, params_class) -> tuple[Any, int, int]:
    """``(params, obs_size, obs_channels)`` of a policy JSON, each checked: ``ValueError`` naming the
    file, the field and what is allowed."""
    from uav_marl.methods.registry import build_dataclass

    for name in ("params", "obs_size"):
        if name not in info:
            raise ValueError(f"{js}: field {name!r} is missing (a uav-marl policy file has params, obs_size, "
                             "obs_channels, sha256)")
    if not isinstance(info["params"], dict):
        raise ValueError(f"{js}: field 'params' must be an object of training parameters, got {info['params']!r}")
    try:
        params = build_dataclass(params_class, info["params"], owner=f"{js} params")
    except (TypeError, ValueError) as exc:
        raise ValueError(str(exc)) from None
    obs_size, channels = info["obs_size"], info.get("obs_channels", 3)
    if isinstance(obs_size, bool) or not isinstance(obs_size, int) or obs_size < 1 or obs_size % 2 == 0:
        raise ValueError(f"{js}: field 'obs_size' must be an odd integer >= 1, got {obs_size!r}")
    if isinstance(channels, bool) or not isinstance(channels, int) or not 3 <= channels <= MAX_OBSERVATION_CHANNELS:
        raise ValueError(f"{js}: field 'obs_channels' must be 3 (the paper's windows) to {MAX_OBSERVATION_CHANNELS} "
                         f"(two more with obs_summary, one more each with obs_filter, obs_order, obs_claims and "
                         f"obs_clock), got {channels!r}")
    return params, obs_size, channels


def load_sb3_policy(path, method: str, device: str = "cpu") -> PolicyPredictor:
    """An SB3 ``.zip`` (a run's ``model.zip`` or a checkpoint) as a ``PolicyPredictor``, checked
    against the method it is run as: algorithm class, window and action spaces, critic input.

    SB3 zips carry pickles: load only files you trust (the shipped models use ``load_policy``).
    """
    from pathlib import Path

    from uav_marl.methods import registry

    path = Path(path)
    spec = registry.get(method)
    if not spec.learned:
        raise ValueError(f"{method} is a heuristic: it takes no model file")
    if not path.is_file() or path.stat().st_size == 0:
        raise ValueError(f"{path} is not a model file")
    try:
        model = spec.algorithm_class().load(path, device=resolve_device(device))
    except Exception as exc:  # zipfile / pickle / SB3 errors: a damaged file or another algorithm
        raise ValueError(f"cannot load {path} as a {method} model ({spec.algorithm_class().__name__}): "
                         f"{load_error(exc)}") from None
    space = model.observation_space
    keys = set(getattr(space, "spaces", {}))
    if not {"obs", "action_mask"} <= keys or getattr(model.action_space, "n", None) != 9:
        raise ValueError(f"{path} is not a uav-marl model (observation keys {sorted(keys) or space}, "
                         f"action space {model.action_space})")
    if ("state" in keys) != spec.centralised:
        kind = "a centralised (MAPPO-style)" if "state" in keys else "an independent (IPPO-style)"
        raise ValueError(f"{path} holds {kind} critic, not a {method} model")
    if not isinstance(model.policy, spec.policy_class()):
        raise ValueError(f"{path} holds a {type(model.policy).__name__}, not a {method} policy")
    channels, obs_size = int(space["obs"].shape[0]), int(space["obs"].shape[-1])
    return PolicyPredictor(model.policy, method, spec.recurrent, obs_size, {"model": str(path)}, device=device,
                           channels=channels)
