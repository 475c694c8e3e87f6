"""PPO (Schulman et al. 2017), the baseline of ``algorithm = "ppo"`` in a training config.

Same environment, networks, collection and optimisers as the paper's actor-critic
(:mod:`perchbench.learning.train`); only the learning step differs. All arrays are time-major
``(T, B)`` as in :mod:`perchbench.learning.vtrace`.

**Advantages (GAE, generalised advantage estimation)**, computed once per iteration with the critic
before the update::

    delta_t = r_t + gamma (1 - done_t) V(s_{t+1}) - V(s_t)
    A_t     = delta_t + gamma lambda (1 - done_t) A_{t+1},      A_T = 0

with ``V(s_T)`` the bootstrap. ``lambda = 1`` gives ``A_t = sum_k gamma^k r_{t+k} + gamma^(T-t) V(s_T) - V(s_t)``
(the n-step return minus the baseline), ``lambda = 0`` gives ``A_t = delta_t`` (``tests/test_vtrace.py``).
The critic's target is ``A_t + V(s_t)``.

**Clipped surrogate**: with ``r_t = pi(a_t|s_t) / mu(a_t|s_t)`` (mu the policy that collected the
segment), ``L = -mean(min(r_t A_t, clip(r_t, 1 - eps, 1 + eps) A_t))``. A sample whose ratio already
moved past ``1 +- eps`` in the direction of its advantage gives no gradient.

PPO is on-policy: it learns from the segment just collected (``buffer_segments = 1``).
"""

from __future__ import annotations

import torch

from perchbench.learning.vtrace import backward_recursion


def gae(rewards, values, bootstrap, done, gamma: float, lam: float):
    """(advantages A_t, value targets A_t + V(s_t)), both (T, B); see the module docstring. No gradient."""
    with torch.no_grad():
        not_done = 1.0 - done.to(values.dtype)
        next_values = torch.cat([values[1:], bootstrap[None]], dim=0)
        deltas = rewards + gamma * not_done * next_values - values
        adv = backward_recursion(deltas, gamma * lam * not_done)
        return adv, adv + values


def clipped_surrogate_loss(advantages: torch.Tensor, log_ratio: torch.Tensor, clip: float) -> torch.Tensor:
    """``-mean(min(r A, clip(r, 1 - clip, 1 + clip) A))`` with ``r = exp(log_ratio)``; ``log_ratio`` carries
    the gradient."""
    ratio = torch.exp(log_ratio)
    return -torch.min(ratio * advantages, torch.clamp(ratio, 1.0 - clip, 1.0 + clip) * advantages).mean()
