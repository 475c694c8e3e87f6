"""Held-out evaluation of a policy: the deterministic actor (its mean action) flown from the launches
of the ``paper`` set drawn with their own seed, in the training environment, until every episode ended.
A surface-conditioned env is evaluated on :func:`eval_inclines`, launch i in front of incline
``inclines[i % 7]`` (in that surface's frame, as the env flies it).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from perchbench.problem.launches import load_launch_set
from perchbench.problem.surface import Surface
from perchbench.learning.env import OUTCOMES, EnvConfig, PerchEnv
from perchbench.learning.networks import Actor

EVAL_INCLINES = 7
"""A surface-conditioned policy is evaluated at this many inclines spread evenly over its range."""


def eval_inclines(env_cfg: EnvConfig) -> np.ndarray:
    """The inclines (deg) of the held-out launches: ``EVAL_INCLINES`` evenly over the training range
    (0, 30, ..., 180 for [0, 180]); (90,) for a wall env."""
    if not env_cfg.surface_conditioned:
        return np.array([90.0])
    low, high = (float(v) for v in env_cfg.incline_range_deg)
    return np.linspace(low, high, EVAL_INCLINES)


def eval_states(env_cfg: EnvConfig, vehicle, n: int, seed: int) -> torch.Tensor:
    """Held-out launches: the ``paper`` set drawn with ``seed`` (float64 states (n, 22), hover motors); in
    a surface-conditioned env launch i in front of the surface at incline ``eval_inclines[i % 7]``,
    expressed in that surface's frame about the perch point."""
    inclines = eval_inclines(env_cfg)
    x = np.zeros((n, 22))
    paper = load_launch_set("paper")
    for j, incline in enumerate(inclines):
        floor_below = float(paper.target.point_m[2]) - float(env_cfg.floor_z)  # the env's ground
        surface = Surface(f"incline-{incline:g}", incline_deg=float(incline), floor_below_perch_m=floor_below)
        launches = paper.on_surface(surface).generate(n, seed)
        rows = np.arange(j, n, len(inclines))
        for i in rows:
            la = launches[i]
            x[i, 0:3], x[i, 3:6] = la.position_m, la.velocity_mps
            x[i, 6:15], x[i, 15:18] = la.rotation.reshape(9), la.body_rate_radps
        x[rows] = surface.to_frame(x[rows], paper.target.point_m)
    x[:, 18:22] = vehicle.hover_thrust_n / 4
    return torch.tensor(x)


def eval_gravity(env_cfg: EnvConfig, vehicle, n: int) -> np.ndarray | None:
    """The gravity vectors (n, 3) of :func:`eval_states`' launches in their surfaces' frames; None (the
    model's) in a wall env."""
    if not env_cfg.surface_conditioned:
        return None
    inclines = eval_inclines(env_cfg)
    return PerchEnv(vehicle, 1, env_cfg).surface_gravity(inclines[np.arange(n) % len(inclines)])


def eval_plants(env_cfg: EnvConfig, vehicle, n: int, seed: int) -> torch.Tensor | None:
    """The plants of the held-out launches with domain randomisation (drawn from the training ranges
    with their own seed), else None (the nominal plant)."""
    if not env_cfg.domain_randomization:
        return None
    env = PerchEnv(vehicle, 1, env_cfg)
    return env.sample_plant(n, torch.Generator().manual_seed(int(seed) + 7919))


@torch.no_grad()
def evaluate(actor: Actor, vehicle, env_cfg: EnvConfig, states: torch.Tensor, dtype=torch.float32,
             plant: torch.Tensor | None = None, gravity: np.ndarray | None = None) -> dict:
    """Fly the deterministic policy from ``states`` (on ``plant``, default nominal; with ``gravity`` (N, 3),
    default the model's, see :func:`eval_gravity`) until every episode ended; summary numbers:
    ``success`` (rate), ``return`` (mean), ``contact_error_cm`` (mean distance of the wall crossings
    from the perch point), ``outcomes`` (episodes per outcome) and, surface-conditioned, ``success_by_incline``
    ({incline: rate})."""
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
        obs = env.observation_of(x.detach().to(torch.float64).numpy(), gravity)
        z = actor(torch.from_numpy(obs).float()).to(dtype)
        x_new, r, oc, ok, prev = env.transition_full(x, z, t, plant, prev, gravity)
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
    result = {"success": float(success.float().mean()), "return": float(ret.mean()),
              "contact_error_cm": float(torch.nanmean(contact_err)) if torch.isfinite(contact_err).any() else float("nan"),
              "outcomes": counts}
    if env_cfg.surface_conditioned:
        inclines = eval_inclines(env_cfg)
        of = np.arange(n) % len(inclines)
        result["success_by_incline"] = {float(a): float(success.numpy()[of == j].mean()) for j, a in enumerate(inclines)}
    return result


def _wall_crossing_error_cm(x: torch.Tensor, x_new: torch.Tensor, perch_point: torch.Tensor) -> torch.Tensor:
    """Distance (cm) from the perch point of where the straight line from ``x`` to ``x_new`` crosses the
    wall plane (position x = 0), per vehicle."""
    s = ((0.0 - x[:, 0]) / (x_new[:, 0] - x[:, 0]).clamp(min=1e-9)).clamp(0, 1)
    yz = x[:, 1:3] + s[:, None] * (x_new[:, 1:3] - x[:, 1:3])
    return torch.linalg.vector_norm(yz - perch_point[1:3], dim=1) * 100
