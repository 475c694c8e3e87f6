"""Actor and critic MLPs.

The paper (Section III): "For RL value and policy neural network construction, 3-layer with 32 and 128
nodes were used." Read here as: each network has **three linear layers** with hidden widths **32 and
128**, in that order, ReLU between them::

    actor:  obs (18) -> 32 -> ReLU -> 128 -> ReLU -> 4   (mean of the Gaussian over the pre-squash action z)
    critic: obs (18) -> 32 -> ReLU -> 128 -> ReLU -> 1   (V(s))

The actor's standard deviation is a state-independent learned vector ``log_std`` (4,), clamped to
``[LOG_STD_MIN, LOG_STD_MAX]``. The actor's last bias is initialised to the hover thrust's pre-squash
action, and its last weights are scaled down, so the untrained policy hovers (noisily).
The paper does not name the activation; ReLU is used because torch's tanh on the CPU costs far more
than a ReLU and dominated the training step (figures: ``docs/rl.md``).
"""

from __future__ import annotations

import math

import torch
from torch import nn

from perchbench.learning.env import ACT_SIZE, OBS_SIZE

HIDDEN = (32, 128)
LOG_STD_MIN, LOG_STD_MAX = -5.0, 1.0


def mlp(sizes: tuple[int, ...]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU(inplace=True))  # in place: no new buffer per layer and call
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """Gaussian policy over the pre-squash action z (see :mod:`perchbench.learning.env`)."""

    def __init__(self, hover_action: float = 0.0, init_log_std: float = -1.5, hidden=HIDDEN):
        super().__init__()
        self.net = mlp((OBS_SIZE, *hidden, ACT_SIZE))
        last = self.net[-1]
        with torch.no_grad():
            last.weight.mul_(0.1)
            last.bias.fill_(hover_action)
        self.log_std = nn.Parameter(torch.full((ACT_SIZE,), float(init_log_std)))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Mean of z (N, 4)."""
        return self.net(obs)

    def std(self) -> torch.Tensor:
        return torch.exp(torch.clamp(self.log_std, LOG_STD_MIN, LOG_STD_MAX))

    def log_prob(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """log pi(z | obs) (N,), the Gaussian density over z."""
        mean = self.forward(obs)
        log_std = torch.clamp(self.log_std, LOG_STD_MIN, LOG_STD_MAX)
        return gaussian_log_prob(z, mean, log_std)

    def sample(self, obs: torch.Tensor, generator: torch.Generator | None = None):
        """(z, log mu(z|obs)) for a batch of observations."""
        mean = self.forward(obs)
        log_std = torch.clamp(self.log_std, LOG_STD_MIN, LOG_STD_MAX)
        noise = torch.randn(mean.shape, generator=generator, dtype=mean.dtype, device=mean.device)
        z = mean + torch.exp(log_std) * noise
        return z, gaussian_log_prob(z, mean, log_std)


class Critic(nn.Module):
    """State-value function V(s)."""

    def __init__(self, hidden=HIDDEN):
        super().__init__()
        self.net = mlp((OBS_SIZE, *hidden, 1))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs).squeeze(-1)


def gaussian_log_prob(z: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """Sum over the last axis of the diagonal Gaussian log density."""
    return (-0.5 * ((z - mean) / torch.exp(log_std)) ** 2 - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
