"""What the ``rl`` planner's rollout does to the policy's motor commands, written once for the planner and
the ``policy`` tracker that flies the same policy:

* planning margins: the thrusts changed as little as possible so that the next step keeps a thrust
  margin, a body-rate bound and an angular-acceleration bound. The ``rl`` planner holds its rollout's
  commands to the margins of ``rl.toml`` (each at least as strict as the policy was trained under), and
  the ``policy`` tracker holds the policy's commands to the limits it was trained under (its ``env``
  metadata): in both cases the limits are part of the policy's action;
* the pitch trim: a constant pitch angular acceleration added near the wall
  (:func:`pitch_trim_commands`), which the planner finds by rolling out and the tracker is handed.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from perchbench.kernels import limit_commands_batch, pitch_trim_batch


@dataclasses.dataclass(frozen=True)
class PlanningLimits:
    """The planning margins a rollout keeps (the ``rl`` settings of the same names; SI).

    Attributes:
        thrust_margin: each motor command stays in ``[T_min + m span, T_max - m span]`` (fraction of the span).
        body_rate_max_radps: bound on |Omega| (inf: none).
        angular_acceleration_max_radps2: bound on |dOmega/dt| (inf: none).
    """

    thrust_margin: float = 0.0
    body_rate_max_radps: float = math.inf
    angular_acceleration_max_radps2: float = math.inf

    @property
    def active(self) -> bool:
        return (self.thrust_margin > 0 or math.isfinite(self.body_rate_max_radps)
                or math.isfinite(self.angular_acceleration_max_radps2))

    def as_tuple(self) -> tuple[float, float, float]:
        return (float(self.thrust_margin), float(self.body_rate_max_radps), float(self.angular_acceleration_max_radps2))


def trained_limits(env: dict) -> PlanningLimits:
    """The action limits a policy was trained under (its ``env`` metadata; none for older policies)."""
    rate = float(env.get("action_body_rate_max_radps", 0.0))
    accel = float(env.get("action_angular_acceleration_max_radps2", 0.0))
    return PlanningLimits(float(env.get("action_thrust_margin", 0.0)), rate if rate > 0 else math.inf,
                          accel if accel > 0 else math.inf)


def tighter(a: PlanningLimits, b: PlanningLimits) -> PlanningLimits:
    """Each margin at the stricter of ``a`` and ``b``."""
    return PlanningLimits(max(a.thrust_margin, b.thrust_margin), min(a.body_rate_max_radps, b.body_rate_max_radps),
                          min(a.angular_acceleration_max_radps2, b.angular_acceleration_max_radps2))


def limit_commands(vehicle, x: np.ndarray, u: np.ndarray, dt: float, limits: PlanningLimits) -> np.ndarray:
    """The policy's motor commands ``u`` (N, 4) in states ``x`` (N, 22), changed as little as this
    construction allows to keep the planning margins over the next step of length ``dt``.

    With the wrench ``[tau; T] = A u`` and ``dOmega = J^-1 (tau - Omega x J Omega)``:

    1. ``|dOmega| <= alpha_max`` (scaled down along itself);
    2. ``|Omega + dt dOmega| <= Omega_max``: where the one-step prediction leaves the ball, dOmega is
       replaced by the one that lands on its surface along the predicted direction, then 1. again;
    3. ``u = A^-1 [J dOmega + Omega x J Omega; T]`` (the collective thrust is kept), clipped to the
       thrust margin.

    The clip of step 3 can undo a little of 1. and 2. when a motor saturates; with the margins off
    (``limits.active`` false) this is the identity. Runs the compiled
    :func:`perchbench.kernels.limit_commands_one` row by row (the rollout and the training transition
    apply the same function).
    """
    lo = vehicle.thrust_min_n + limits.thrust_margin * (vehicle.thrust_max_n - vehicle.thrust_min_n)
    hi = vehicle.thrust_max_n - limits.thrust_margin * (vehicle.thrust_max_n - vehicle.thrust_min_n)
    out = np.array(np.broadcast_to(u, np.shape(x)[:-1] + (4,)), dtype=float, order="C")
    limit_commands_batch(np.ascontiguousarray(x, dtype=float), out, float(dt), float(lo), float(hi),
                         float(limits.body_rate_max_radps), float(limits.angular_acceleration_max_radps2),
                         vehicle.model_parameters)
    return out


def pitch_trim_commands(vehicle, x: np.ndarray, u: np.ndarray, trim: np.ndarray, wall_x: float) -> np.ndarray:
    """The motor commands ``u`` (N, 4) in states ``x`` (N, 22) with each flight's pitch trim
    ``trim[i] = (alpha rad/s^2, distance m)`` added where it is within ``distance`` of the wall plane
    ``x = wall_x``: ``u + A^-1 [J R^T (-e_y) alpha; 0]``, the angular acceleration ``alpha`` about the
    world axis -y that turns the thrust axis towards -x, the collective thrust kept
    (:func:`perchbench.kernels.pitch_trim_one`, which the ``rl`` planner's rollout applies)."""
    out = np.array(np.broadcast_to(u, np.shape(x)[:-1] + (4,)), dtype=float, order="C")
    trim = np.asarray(trim, dtype=float).reshape(-1, 2)
    pitch_trim_batch(np.ascontiguousarray(x, dtype=float), out, np.ascontiguousarray(trim[:, 0]),
                     np.ascontiguousarray(trim[:, 1]), float(wall_x), vehicle.model_parameters)
    return out
