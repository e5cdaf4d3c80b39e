"""One policy family for IPPO, MAPPO and their recurrent variants, on SB3's own mechanisms.

- ``WindowCNN``: features extractor over the ``(C, L_o, L_o)`` window (two 3x3 convolutions and
  ``fc_layers`` fully connected layers); the actor always reads it, and so does the critic of IPPO.
- ``StateCNN``: features extractor over the agent-specific global state ``(4, W, H)`` (5 with ``obs_clock``; strided 3x3
  convolutions, pooling where the grid is larger than 20x20, fully connected layers) for the
  centralised critic of MAPPO.
- ``MaskedActorCriticPolicy`` / ``MaskedRecurrentActorCriticPolicy``: SB3's ``MultiInput`` policies
  (sb3-contrib's for the LSTM) with unavailable actions masked in the logits, for acting and for
  training (the mask travels in the observation, so the rollout buffer keeps it), and an optional
  critic extractor of its own class (``critic_extractor_class``) when
  ``share_features_extractor=False``. ``policy_kwargs`` lays out the paper's network (the two fully
  connected layers inside the extractors, an empty ``net_arch``) or the earlier ``sb3`` layout.

Trained policies as the harness's batched predictors, and the shipped format, are in
``uav_marl.policy.predictors``.
"""

from __future__ import annotations

import contextlib
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from sb3_contrib.common.recurrent.policies import RecurrentMultiInputActorCriticPolicy
from stable_baselines3.common.policies import MultiInputActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from uav_marl.sim.grid import CLAIMS_KEY, scatter_claims

MASKED_LOGIT = -1e8


IMAGE_CHANNELS = (3, 4, 5, 6)  # windows (3, +2 with obs_summary, +1 with obs_clock) and agent states (4, 5)


def image_input(observation_space, keys: tuple[str, ...], channels_last: bool | None = None):
    """Where an extractor finds its image and how it is laid out: ``(key, (C, W, H), channels_last)``.

    ``observation_space`` is a ``Dict`` (the first of ``keys`` it holds is read: this suite's
    ``obs`` / ``state``, PettingZoo's ``observation``) or a plain ``Box`` (read as it is, e.g. a
    SuperSuit vec env of ``parallel_env``). ``channels_last=None`` infers the layout from where a
    channel count (3, 4, 5, 6) stands; ``(L, L, C)`` is ``parallel_env(channels_last=True)``'s. Where
    both ends are channel counts, a square pair decides (``(C, L, L)`` or ``(L, L, C)``, as windows
    are); a shape that is still ambiguous (e.g. the state of a 6 x 10 grid, ``(6, 10, 4)``) raises
    ``ValueError``: pass ``channels_last`` (``features_extractor_kwargs``).
    """
    key = None
    if isinstance(observation_space, spaces.Dict):
        key = next((k for k in keys if k in observation_space.spaces), None)
        if key is None:
            raise ValueError(f"observation space has none of the keys {keys}: {list(observation_space.spaces)}")
        observation_space = observation_space[key]
    shape = tuple(observation_space.shape)
    if len(shape) != 3:
        raise ValueError(f"expected an image observation (C, W, H) or (W, H, C), got shape {shape}")
    if channels_last is None:
        first, last = shape[0] in IMAGE_CHANNELS, shape[-1] in IMAGE_CHANNELS
        if first and last and shape[0] != shape[-1]:
            if shape[1] == shape[2]:
                channels_last = False  # (C, L, L)
            elif shape[0] == shape[1]:
                channels_last = True  # (L, L, C)
            else:
                raise ValueError(f"cannot tell whether the image of shape {shape} is (C, W, H) or (W, H, C): "
                                 "pass channels_last=True or False")
        else:
            channels_last = last and not first
    c, w, h = (shape[2], shape[0], shape[1]) if channels_last else shape
    return key, (c, w, h), channels_last


class _ImageExtractor(BaseFeaturesExtractor):
    """Base of the CNN extractors: picks the image out of the observation, channels first."""

    keys: tuple[str, ...] = ()

    def _setup_input(self, observation_space, channels_last):
        self._key, shape, self._channels_last = image_input(observation_space, self.keys, channels_last)
        return shape

    def _image(self, observations) -> th.Tensor:
        x = observations[self._key] if self._key is not None else observations
        return x.permute(0, 3, 1, 2) if self._channels_last else x


class WindowCNN(_ImageExtractor):
    """Reads the window, ``obs["obs"]`` (C, L_o, L_o) in this suite's training env, or a plain
    ``Box`` window of ``parallel_env`` in either layout (``image_input``): two 3x3 convolutions,
    then ``fc_layers`` fully connected layers of ``features_dim`` units (the action mask is the
    policy's to read). Usable as SB3's ``features_extractor_class`` with ``"CnnPolicy"`` on a
    SuperSuit vec env, where SB3's own ``NatureCNN`` cannot take a 7x7 window.

    With ``fc_layers=2`` and an empty ``net_arch`` this is the paper's network (CNN, two fully
    connected layers, then the softmax or, for the recurrent variants, the recurrent layer).
    """

    keys = ("obs", "observation")

    def __init__(self, observation_space: spaces.Space, features_dim: int = 128, channels: int = 32,
                 fc_layers: int = 1, channels_last: bool | None = None):
        super().__init__(observation_space, features_dim)
        c, w, h = self._setup_input(observation_space, channels_last)
        self.cnn = nn.Sequential(
            nn.Conv2d(c, channels, 3, padding=1), nn.ReLU(),
            nn.Conv2d(channels, 2 * channels, 3), nn.ReLU(),
            nn.Flatten(),
        )
        with th.no_grad():
            n_flat = self.cnn(th.zeros(1, c, w, h)).shape[1]
        self.linear = _fully_connected(n_flat, features_dim, fc_layers)

    def forward(self, observations) -> th.Tensor:
        return self.linear(self.cnn(self._image(observations)))


def _fully_connected(n_in: int, width: int, layers: int) -> nn.Sequential:
    modules: list[nn.Module] = []
    for k in range(max(layers, 1)):
        modules += [nn.Linear(n_in if k == 0 else width, width), nn.ReLU()]
    return nn.Sequential(*modules)


class StateCNN(_ImageExtractor):
    """Reads ``obs["state"]`` (4, W, H; 5 with ``obs_clock``), or a plain ``Box`` state in either layout: the
    centralised critic's input (two strided 3x3
    convolutions, average pooling to ``pooled`` x ``pooled`` where the map is larger than that,
    ``fc_layers`` fully connected).

    On the 20x20 training grid the convolutions already give 5x5, so no pooling layer is built
    (an adaptive pool to its own input size is an identity that still cost a third of the
    critic's time); on larger grids the pooling keeps the critic's size fixed.
    """

    keys = ("state",)

    def __init__(self, observation_space: spaces.Space, features_dim: int = 128, channels: int = 8,
                 pooled: int = 5, fc_layers: int = 1, pool_always: bool = False, channels_last: bool | None = None):
        super().__init__(observation_space, features_dim)
        c, w, h = self._setup_input(observation_space, channels_last)
        convs = [nn.Conv2d(c, channels, 3, stride=2, padding=1), nn.ReLU(),
                 nn.Conv2d(channels, 2 * channels, 3, stride=2, padding=1), nn.ReLU()]
        with th.no_grad():
            size = tuple(nn.Sequential(*convs)(th.zeros(1, c, w, h)).shape[-2:])
        pool = [nn.AdaptiveAvgPool2d(pooled)] if pool_always or size != (pooled, pooled) else []
        self.cnn = nn.Sequential(*convs, *pool, nn.Flatten())
        self.linear = _fully_connected(2 * channels * pooled * pooled, features_dim, fc_layers)

    def forward(self, observations) -> th.Tensor:
        return self.linear(self.cnn(self._image(observations)))


class _MaskedLogits:
    """Mixin: masks the logits with the observation's action mask, and gives the critic an
    extractor of its own class (``critic_extractor_class``) when features are not shared.

    SB3 makes the action distribution in ``forward``, ``evaluate_actions`` and
    ``get_distribution`` (``_predict`` goes through ``get_distribution``), each from the observation
    it is given, and hands ``_get_action_dist_from_latent`` only the latent. So those three public
    methods open the observation's ``action_mask`` for the duration of the call (``_masking``) and
    ``_get_action_dist_from_latent`` applies it; their bodies stay SB3's (and sb3-contrib's, whose
    recurrent signatures pass through ``*args``). Outside them there is no mask, and a distribution
    asked for there raises instead of silently allowing every action. Like SB3's policies (whose
    ``action_dist`` object holds the latest distribution), one policy serves one thread: the
    harness runs in processes, one predictor each.

    The critic's extractor is set in ``_build``, where SB3 builds the networks and the optimizer.
    """

    def __init__(self, *args, critic_extractor_class=None, critic_extractor_kwargs=None, **kwargs):
        self._critic_extractor = (critic_extractor_class, dict(critic_extractor_kwargs or {}))
        super().__init__(*args, **kwargs)

    def _build(self, lr_schedule) -> None:
        cls, kwargs = self._critic_extractor
        if cls is not None:
            if self.share_features_extractor:
                raise ValueError("critic_extractor_class needs share_features_extractor=False")
            self.vf_features_extractor = cls(self.observation_space, **kwargs)
            if self.vf_features_extractor.features_dim != self.features_dim:
                raise ValueError("the critic's extractor must output as many features as the actor's "
                                 f"({self.vf_features_extractor.features_dim} != {self.features_dim})")
        super()._build(lr_schedule)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        cls, kwargs = self._critic_extractor
        data.update(critic_extractor_class=cls, critic_extractor_kwargs=kwargs)
        return data

    @contextlib.contextmanager
    def _masking(self, obs):
        outer = getattr(self, "_action_mask", None)  # get_distribution inside _predict: same mask
        self._action_mask = obs["action_mask"]
        try:
            yield
        finally:
            self._action_mask = outer

    def forward(self, obs, *args, **kwargs):
        if CLAIMS_KEY in obs:
            return self._decode_in_order(obs, *args, **kwargs)
        with self._masking(obs):
            return super().forward(obs, *args, **kwargs)

    def _predict(self, observation, deterministic: bool = False):
        if CLAIMS_KEY in observation:
            return self._decode_in_order(observation, deterministic)[0]
        return super()._predict(observation, deterministic)

    def _decode_in_order(self, obs, deterministic: bool = False):
        """``forward`` with ``obs_claims`` (``obs`` holds ``CLAIMS_KEY``; SB3's rollouts and ``predict``):
        the UAVs of each team decide in index order, one pass per UAV index over every team, each
        reading in its claims channel the moves the UAVs before it have just made (the slots are
        the teams' UAVs in index order, as ``make_vec_env`` lays them out). ``fill_claims`` writes
        the same channel into the observations the rollout buffer keeps, so PPO's update reads what
        each UAV read here."""
        if isinstance(self, RecurrentMultiInputActorCriticPolicy):
            raise ValueError("obs_claims: the claims are decoded in index order for feed-forward policies only")
        index = obs[CLAIMS_KEY].cpu().numpy().astype(np.int64)
        slots, n = index.shape[:2]
        if slots % n:
            raise ValueError(f"obs_claims: {slots} slots are not whole teams of {n} UAVs")
        window = obs["obs"]
        team = np.zeros((slots // n, n), dtype=np.int64)  # "stay" until decided: UAV i reads only j < i
        actions = th.zeros(slots, dtype=th.long, device=window.device)
        values = th.zeros((slots, 1), dtype=window.dtype, device=window.device)
        log_prob = th.zeros(slots, dtype=window.dtype, device=window.device)
        for i in range(n):
            rows = slice(i, slots, n)
            part = {key: value[rows] for key, value in obs.items() if key != CLAIMS_KEY}
            if i:
                marks = scatter_claims(index[rows], team, int(np.prod(window.shape[1:])))
                part["obs"] = th.maximum(part["obs"], th.as_tensor(marks, device=window.device).view_as(part["obs"]))
            with self._masking(part):
                a, v, lp = super().forward(part, deterministic)
            actions[rows], values[rows], log_prob[rows] = a.reshape(-1), v, lp
            team[:, i] = a.reshape(-1).cpu().numpy()
        return actions, values, log_prob

    def evaluate_actions(self, obs, *args, **kwargs):
        with self._masking(obs):
            return super().evaluate_actions(obs, *args, **kwargs)

    def get_distribution(self, obs, *args, **kwargs):
        with self._masking(obs):
            return super().get_distribution(obs, *args, **kwargs)

    def _get_action_dist_from_latent(self, latent_pi: th.Tensor):
        mask = getattr(self, "_action_mask", None)
        if mask is None:
            raise RuntimeError("the masked policy makes its action distribution in forward, evaluate_actions "
                               "or get_distribution, which read the observation's action_mask")
        logits = self.action_net(latent_pi)
        logits = th.where(mask > 0.5, logits, th.full_like(logits, MASKED_LOGIT))
        return self.action_dist.proba_distribution(action_logits=logits)


class MaskedActorCriticPolicy(_MaskedLogits, MultiInputActorCriticPolicy):
    """PPO policy (IPPO / MAPPO) with masked logits."""


class MaskedRecurrentActorCriticPolicy(_MaskedLogits, RecurrentMultiInputActorCriticPolicy):
    """sb3-contrib RecurrentPPO policy (LSTM; the paper used a GRU) with masked logits."""


#: State-dict prefixes of the critic: not shipped, not needed to act.
CRITIC_PREFIXES = ("vf_features_extractor.", "mlp_extractor.value_net.", "value_net.", "lstm_critic.", "critic.")


def parameter_shapes(policy_class, observation_space, action_space, kwargs: dict) -> dict[str, tuple[int, ...]]:
    """The shapes of the parameters (and buffers) ``policy_class(observation_space, action_space,
    **kwargs)`` would have, from a build on torch's ``meta`` device: nothing is allocated or
    initialised, so a size typed by mistake is measured in milliseconds before it is refused."""
    with th.device("meta"):
        policy = policy_class(observation_space, action_space, lambda _: 0.0, **kwargs)
    return {name: tuple(t.shape) for name, t in policy.state_dict().items()}


def policy_kwargs(params, centralised: bool = False, recurrent: bool = False, inference: bool = False) -> dict:
    """SB3 ``policy_kwargs`` for the masked policies from ``TrainParams``-like ``params``.

    ``params.layout``: ``"paper"`` = CNN, two fully connected layers of ``hidden`` units inside the
    extractor, an empty ``net_arch`` (so the LSTM of the recurrent variants comes after the fully
    connected layers, where the paper puts its GRU); ``"sb3"`` = CNN, one linear layer of
    ``features_dim``, the LSTM, then ``net_arch`` = two layers of ``hidden`` (three fully
    connected layers in all). ``inference=True`` builds the actor only, as the shipped models need
    it: one window extractor shared with a (never used) critic.
    """
    if params.layout == "paper":
        width, fc_layers, net = params.hidden, 2, []
    else:
        width, fc_layers, net = params.features_dim, 1, [params.hidden, params.hidden]
    kwargs: dict[str, Any] = dict(
        features_extractor_class=WindowCNN,
        features_extractor_kwargs=dict(features_dim=width, channels=params.channels, fc_layers=fc_layers),
        net_arch=dict(pi=list(net), vf=list(net)),
        share_features_extractor=inference or not centralised,
    )
    if centralised and not inference:
        kwargs.update(critic_extractor_class=StateCNN,
                      critic_extractor_kwargs=dict(features_dim=width, fc_layers=fc_layers))
    if recurrent:
        kwargs.update(lstm_hidden_size=params.lstm_hidden, n_lstm_layers=1)
    return kwargs
