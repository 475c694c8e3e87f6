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


def transposed_forward(net: nn.Sequential, x: torch.Tensor) -> torch.Tensor:
    """``net(x)`` (N, out) for inputs x (N, in). Without autograd (the environment's rollouts) it runs on
    the transposed activations (features, N): each linear layer is ``addmm(b, W, h)``, fused with the
    ReLU after it into one ``torch._addmm_activation`` call, which on the CPU is faster inside the rollout
    loop (``docs/benchmarks.md``). For the actor's layers this gives the outputs of ``net(x)`` to float32
    round-off, and bit for bit only where the CPU's BLAS kernels round the two products alike (a layer of
    one output, the critic's, differs more). With autograd (the
    learning step) the layers run as they are: ``_addmm_activation`` has no backward, and the
    transposed products give other round-off in the gradients."""
    if torch.is_grad_enabled():
        return net(x)
    modules = list(net)
    h, i = x.t(), 0
    while i < len(modules):
        layer = modules[i]
        if isinstance(layer, nn.Linear):
            bias = layer.bias.unsqueeze(1)
            if i + 1 < len(modules) and isinstance(modules[i + 1], nn.ReLU):
                h = torch._addmm_activation(bias, layer.weight, h)
                i += 2
                continue
            h = torch.addmm(bias, layer.weight, h)
        else:
            h = layer(h)
        i += 1
    return h.t()


class Actor(nn.Module):
    """Gaussian policy over the pre-squash action z (see :mod:`perchbench.learning.env`)."""

    def __init__(self, hover_action: float = 0.0, init_log_std: float = -1.5, hidden=HIDDEN, obs_size: int = OBS_SIZE):
        super().__init__()
        self.net = mlp((obs_size, *hidden, ACT_SIZE))
        last = self.net[-1]
        with torch.no_grad():
            last.weight.mul_(0.1)
            last.bias.fill_(hover_action)
        self.log_std = nn.Parameter(torch.full((ACT_SIZE,), float(init_log_std)))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Mean of z (N, 4)."""
        return transposed_forward(self.net, obs)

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
        std = torch.exp(log_std)
        noise = torch.randn(mean.shape, generator=generator, dtype=mean.dtype, device=mean.device)
        z = noise.mul_(std).add_(mean)  # mean + std * noise
        return z, gaussian_log_prob(z, mean, log_std, std)


class Critic(nn.Module):
    """State-value function V(s)."""

    def __init__(self, hidden=HIDDEN, obs_size: int = OBS_SIZE):
        super().__init__()
        self.net = mlp((obs_size, *hidden, 1))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs).squeeze(-1)


def gaussian_log_prob(z: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor,
                      std: torch.Tensor | None = None) -> torch.Tensor:
    """Sum over the last axis of the diagonal Gaussian log density,
    ``sum(-(z - mean)^2 / (2 std^2) - log std - log(2 pi) / 2)``; ``std = exp(log_std)`` if not given."""
    if std is None:
        std = torch.exp(log_std)
    if torch.is_grad_enabled():
        return (-0.5 * ((z - mean) / std) ** 2 - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
    # the same operations in place on one buffer (no gradient to keep)
    d = (z - mean).div_(std).square_().mul_(-0.5).sub_(log_std).sub_(0.5 * math.log(2 * math.pi))
    return d.sum(-1)
