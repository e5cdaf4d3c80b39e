"""One policy family for IPPO, MAPPO and their recurrent variants, on SB3's own mechanisms.

- ``WindowCNN``: features extractor over the ``(3, L_o, L_o)`` window (two 3x3 convolutions and a
  linear layer); the actor always reads it, and so does the critic of IPPO.
- ``StateCNN``: features extractor over the agent-specific global state ``(4, W, H)`` (strided 3x3
  convolutions, adaptive pooling, a linear layer) for the centralised critic of MAPPO.
- ``MaskedActorCriticPolicy`` / ``MaskedRecurrentActorCriticPolicy``: SB3's ``MultiInput`` policies
  (sb3-contrib's for the LSTM) with unavailable actions masked in the logits, for acting and for
  training (the mask travels in the observation, so the rollout buffer keeps it), and an optional
  critic extractor of its own class (``critic_extractor_class``) when
  ``share_features_extractor=False``. Both extractors output ``features_dim`` features; the two
  fully connected layers of the paper are ``net_arch``.
"""

from __future__ import annotations

from typing import Any

import torch as th
from gymnasium import spaces
from sb3_contrib.common.recurrent.policies import RecurrentMultiInputActorCriticPolicy
from stable_baselines3.common.policies import MultiInputActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

MASKED_LOGIT = -1e8


class WindowCNN(BaseFeaturesExtractor):
    """Reads ``obs["obs"]`` (3, L_o, L_o); keeps ``obs["action_mask"]`` for the masked policy."""

    def __init__(self, observation_space: spaces.Dict, features_dim: int = 128, channels: int = 32):
        super().__init__(observation_space, features_dim)
        c, w, h = observation_space["obs"].shape
        self.cnn = nn.Sequential(
            nn.Conv2d(c, channels, 3, padding=1), nn.ReLU(),
            nn.Conv2d(channels, 2 * channels, 3), nn.ReLU(),
            nn.Flatten(),
        )
        with th.no_grad():
            n_flat = self.cnn(th.zeros(1, c, w, h)).shape[1]
        self.linear = nn.Sequential(nn.Linear(n_flat, features_dim), nn.ReLU())
        self.action_mask: th.Tensor | None = None

    def forward(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        self.action_mask = observations.get("action_mask")
        return self.linear(self.cnn(observations["obs"]))


class StateCNN(BaseFeaturesExtractor):
    """Reads ``obs["state"]`` (4, W, H): the centralised critic's input."""

    def __init__(self, observation_space: spaces.Dict, features_dim: int = 128, channels: int = 8, pooled: int = 5):
        super().__init__(observation_space, features_dim)
        c = observation_space["state"].shape[0]
        self.cnn = nn.Sequential(
            nn.Conv2d(c, channels, 3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(channels, 2 * channels, 3, stride=2, padding=1), nn.ReLU(),
            nn.AdaptiveAvgPool2d(pooled), nn.Flatten(),
        )
        self.linear = nn.Sequential(nn.Linear(2 * channels * pooled * pooled, features_dim), nn.ReLU())

    def forward(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        return self.linear(self.cnn(observations["state"]))


class _MaskedLogits:
    """Mixin: masks the logits with the action mask the actor's extractor just read, and builds
    the critic's extractor from ``critic_extractor_class`` when features are not shared."""

    def __init__(self, *args, critic_extractor_class=None, critic_extractor_kwargs=None, **kwargs):
        self._critic_extractor = (critic_extractor_class, dict(critic_extractor_kwargs or {}))
        self._extractors_made = 0
        super().__init__(*args, **kwargs)

    def make_features_extractor(self) -> BaseFeaturesExtractor:
        self._extractors_made += 1
        cls, kwargs = self._critic_extractor
        if self._extractors_made == 2 and cls is not None:  # the second one is the critic's
            kwargs = {"features_dim": self.features_extractor_kwargs.get("features_dim", 128), **kwargs}
            return cls(self.observation_space, **kwargs)
        return super().make_features_extractor()

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        cls, kwargs = self._critic_extractor
        data.update(critic_extractor_class=cls, critic_extractor_kwargs=kwargs)
        return data

    def _get_action_dist_from_latent(self, latent_pi: th.Tensor):
        logits = self.action_net(latent_pi)
        mask = self.pi_features_extractor.action_mask
        if mask is not None:
            logits = th.where(mask > 0.5, logits, th.full_like(logits, MASKED_LOGIT))
        return self.action_dist.proba_distribution(action_logits=logits)


class MaskedActorCriticPolicy(_MaskedLogits, MultiInputActorCriticPolicy):
    """PPO policy (IPPO / MAPPO) with masked logits."""


class MaskedRecurrentActorCriticPolicy(_MaskedLogits, RecurrentMultiInputActorCriticPolicy):
    """sb3-contrib RecurrentPPO policy (LSTM; the paper used a GRU) with masked logits."""
