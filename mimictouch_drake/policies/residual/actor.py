"""The residual actor: an MLP whose mean action, tanh-squashed, is the residual in [-1, 1]^6.

The same layers as Stable-Baselines3's SAC actor (`latent_pi`, then `mu`), so its weights copy
across (`ResidualActor.from_sb3`); inference needs only this module and torch. `zero_last_layer`
sets `mu` to zero: the fresh residual outputs exactly 0 (residual policy learning's initialization).
"""

from __future__ import annotations

import numpy as np
import torch
from numpy.typing import ArrayLike
from torch import nn

from mimictouch_drake.actions import ACTION_SIZE
from mimictouch_drake.systems.action_composer import (RESIDUAL_ROTATION_LIMIT,
                                                      RESIDUAL_TRANSLATION_LIMIT)

RESIDUAL_LIMITS = np.array([RESIDUAL_TRANSLATION_LIMIT] * 3 + [RESIDUAL_ROTATION_LIMIT] * 3)


class ResidualActor(nn.Module):
    """obs (n, obs_size) -> tanh(mu(latent(obs))) in [-1, 1]^6 (the deterministic action)."""

    def __init__(self, *, obs_size: int, hidden: tuple[int, ...] = (256, 256)):
        super().__init__()
        if obs_size < 1 or not hidden or min(hidden) < 1:
            raise ValueError(f"ResidualActor: need obs_size >= 1 and hidden sizes >= 1, got "
                             f"{obs_size}, {hidden}")
        self.obs_size = int(obs_size)
        self.hidden = tuple(int(h) for h in hidden)
        layers, width = [], self.obs_size
        for h in self.hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        self.latent_pi = nn.Sequential(*layers)
        self.mu = nn.Linear(width, ACTION_SIZE)

    def zero_last_layer(self) -> "ResidualActor":
        with torch.no_grad():
            self.mu.weight.zero_()
            self.mu.bias.zero_()
        return self

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.mu(self.latent_pi(obs)))

    def act(self, obs: ArrayLike) -> np.ndarray:
        """One observation (obs_size,) -> the squashed action (6,) in [-1, 1], float64."""
        with torch.no_grad():
            x = torch.as_tensor(np.asarray(obs, np.float32)[None])
            return self(x)[0].double().numpy()

    @classmethod
    def from_sb3(cls, sb3_actor: nn.Module) -> "ResidualActor":
        """A copy of a Stable-Baselines3 SAC actor's deterministic part (flatten features)."""
        linears = [m for m in sb3_actor.latent_pi if isinstance(m, nn.Linear)]
        actor = cls(obs_size=linears[0].in_features, hidden=tuple(m.out_features for m in linears))
        actor.latent_pi.load_state_dict(sb3_actor.latent_pi.state_dict())
        actor.mu.load_state_dict(sb3_actor.mu.state_dict())
        return actor.eval()


def ScaleResidual(u: ArrayLike) -> np.ndarray:
    """a_r = u * limits: [-1, 1]^6 -> +/-1.5 mm, +/-3 degrees."""
    return np.clip(np.asarray(u, dtype=float), -1.0, 1.0) * RESIDUAL_LIMITS
