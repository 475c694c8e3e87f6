"""Held-out evaluation of a policy: the deterministic actor (its mean action) flown from the launches
of the ``paper`` set drawn with their own seed, in the training environment, until every episode ended.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from perchbench.problem.launches import load_launch_set
from perchbench.learning.env import OUTCOMES, EnvConfig, PerchEnv
from perchbench.problem.task import observation
from perchbench.learning.networks import Actor


def eval_states(env_cfg: EnvConfig, vehicle, n: int, seed: int) -> torch.Tensor:
    """Held-out launches: the ``paper`` set drawn with ``seed`` (float64 states (n, 22), hover motors)."""
    launches = load_launch_set("paper").generate(n, seed)
    x = np.zeros((n, 22))
    for i, la in enumerate(launches):
        x[i, 0:3], x[i, 3:6] = la.position_m, la.velocity_mps
        x[i, 6:15], x[i, 15:18] = la.rotation.reshape(9), la.body_rate_radps
    x[:, 18:22] = vehicle.hover_thrust_n / 4
    return torch.tensor(x)


def eval_plants(env_cfg: EnvConfig, vehicle, n: int, seed: int) -> torch.Tensor | None:
    """The plants of the held-out launches with domain randomisation (drawn from the training ranges
    with their own seed), else None (the nominal plant)."""
    if not env_cfg.domain_randomization:
        return None
    env = PerchEnv(vehicle, 1, env_cfg)
    return env.sample_plant(n, torch.Generator().manual_seed(int(seed) + 7919))


@torch.no_grad()
def evaluate(actor: Actor, vehicle, env_cfg: EnvConfig, states: torch.Tensor, dtype=torch.float32,
             plant: torch.Tensor | None = None) -> dict:
    """Fly the deterministic policy from ``states`` (on ``plant``, default nominal) until every episode
    ended; summary numbers: ``success`` (rate), ``return`` (mean), ``contact_error_cm`` (mean distance
    of the wall crossings from the perch point) and ``outcomes`` (episodes per outcome)."""
    env = PerchEnv(vehicle, states.shape[0], env_cfg, dtype=dtype)
    x = states.to(dtype).clone()
    n = x.shape[0]
    plant = env.nominal_plant(n) if plant is None else plant
    prev = env.plant_hover(plant)
    x[:, 18:22] = prev.to(dtype)
    t = torch.zeros(n, dtype=dtype)
    active = torch.ones(n, dtype=torch.bool)
    ret = torch.zeros(n, dtype=dtype)
    success = torch.zeros(n, dtype=torch.bool)
    outcome = torch.zeros(n, dtype=torch.long)
    contact_err = torch.full((n,), float("nan"), dtype=dtype)
    max_steps = int(math.ceil(env_cfg.max_time_s / env_cfg.dt_s)) + 1
    for _ in range(max_steps):
        obs = observation(x.detach().to(torch.float64).numpy(), env.perch_point.to(torch.float64).numpy())
        z = actor(torch.from_numpy(obs).float()).to(dtype)
        x_new, r, oc, ok, prev = env.transition_full(x, z, t, plant, prev)
        ret = ret + torch.where(active, r, torch.zeros_like(r))
        ended = active & (oc > 0)
        success |= ended & ok
        outcome = torch.where(ended, oc, outcome)
        crossed = ended & (oc == 1)
        if crossed.any():
            contact_err = torch.where(crossed, _wall_crossing_error_cm(x, x_new, env.perch_point), contact_err)
        active &= ~ended
        x = torch.where(active[:, None], x_new, x)
        t = t + env_cfg.dt_s
        if not active.any():
            break
    counts = {OUTCOMES[k]: int((outcome == k).sum()) for k in range(len(OUTCOMES))}
    return {"success": float(success.float().mean()), "return": float(ret.mean()),
            "contact_error_cm": float(torch.nanmean(contact_err)) if torch.isfinite(contact_err).any() else float("nan"),
            "outcomes": counts}


def _wall_crossing_error_cm(x: torch.Tensor, x_new: torch.Tensor, perch_point: torch.Tensor) -> torch.Tensor:
    """Distance (cm) from the perch point of where the straight line from ``x`` to ``x_new`` crosses the
    wall plane (position x = 0), per vehicle."""
    s = ((0.0 - x[:, 0]) / (x_new[:, 0] - x[:, 0]).clamp(min=1e-9)).clamp(0, 1)
    yz = x[:, 1:3] + s[:, None] * (x_new[:, 1:3] - x[:, 1:3])
    return torch.linalg.vector_norm(yz - perch_point[1:3], dim=1) * 100
