"""V-trace targets (Espeholt et al. 2018), the paper's advantage recursion and the hinge loss.

All arrays are time-major ``(T, B)``: T steps of B trajectories collected with the behaviour policy mu.
``done[t]`` is 1 where the transition t ended the episode (no bootstrap across it); ``bootstrap`` (B,) is
V(s_T) of the state after the last step.

**Critic targets (V-trace)**, with ``rho_t = min(rho_bar, pi/mu)`` and ``c_t = min(c_bar, pi/mu)``::

    delta_t = rho_t (r_t + gamma (1 - done_t) V(s_{t+1}) - V(s_t))
    v_t     = V(s_t) + delta_t + gamma (1 - done_t) c_t (v_{t+1} - V(s_{t+1}))

With pi = mu and rho_bar, c_bar >= 1 this is the n-step return
``sum_k gamma^k r_{t+k} + gamma^(T-t) V(s_T)`` (``tests/test_vtrace.py``).

**Actor advantages (the paper's recursion, Section II-C)**::

    A_t = r_t + gamma V(s_{t+1}) - V(s_t) + lambda (pi/mu)(a_{t+1}|s_{t+1}) A_{t+1}

The paper writes the factor of A_{t+1} as the bare ratio; here the ratio is truncated at ``c_bar`` (as
V-trace does, to bound the variance) and multiplied by ``lambda`` (``trace_decay``; 1 is the paper's
formula) and by ``1 - done_t``. ``A_T = 0`` past the end of the segment.

**Hinge loss (the paper's actor objective)**: ``max{0, xi - A_t log(pi(a_t|s_t) / mu(a_t|s_t))}``. Samples
whose log-ratio already moved by the margin ``xi`` in the direction of their advantage give neither loss
nor gradient.
"""

from __future__ import annotations

import torch


def backward_recursion(terms: torch.Tensor, factors: torch.Tensor) -> torch.Tensor:
    """``y_t = terms_t + factors_t y_{t+1}`` for t = T-1 .. 0 with ``y_T = 0``; (T, B) in and out. The scan
    behind V-trace, the paper's advantages and GAE (:mod:`perchbench.learning.ppo`)."""
    acc = torch.zeros_like(terms[0])
    out = torch.empty_like(terms)
    for t in range(terms.shape[0] - 1, -1, -1):
        acc = terms[t] + factors[t] * acc
        out[t] = acc
    return out


def vtrace_targets(rewards, values, bootstrap, done, log_rhos, gamma: float, rho_bar: float = 1.0,
                   c_bar: float = 1.0) -> torch.Tensor:
    """V-trace value targets v_t (T, B); see the module docstring. No gradient flows."""
    with torch.no_grad():
        ratios = torch.exp(log_rhos)
        rho = torch.clamp(ratios, max=rho_bar)
        c = torch.clamp(ratios, max=c_bar)
        not_done = 1.0 - done.to(values.dtype)
        next_values = torch.cat([values[1:], bootstrap[None]], dim=0)
        deltas = rho * (rewards + gamma * not_done * next_values - values)
        return values + backward_recursion(deltas, gamma * not_done * c)


def paper_advantages(rewards, values, bootstrap, done, log_rhos, gamma: float, c_bar: float = 1.0,
                     trace_decay: float = 1.0) -> torch.Tensor:
    """The paper's advantage recursion A_t (T, B); see the module docstring. No gradient flows."""
    with torch.no_grad():
        c = torch.clamp(torch.exp(log_rhos), max=c_bar)
        not_done = 1.0 - done.to(values.dtype)
        next_values = torch.cat([values[1:], bootstrap[None]], dim=0)
        td = rewards + gamma * not_done * next_values - values
        c_next = torch.cat([c[1:], torch.zeros_like(bootstrap)[None]], dim=0)  # (pi/mu)(a_{t+1}|s_{t+1}); 0 past T
        return backward_recursion(td, trace_decay * not_done * c_next)


def hinge_loss(advantages: torch.Tensor, log_ratio: torch.Tensor, margin: float) -> torch.Tensor:
    """Mean of ``max(0, xi - A log(pi/mu))``; ``log_ratio`` carries the gradient."""
    return torch.clamp(margin - advantages * log_ratio, min=0.0).mean()
