"""The training environment's transition, compiled: :func:`perchbench.kernels.transition_kernel` and the
named parameters it reads.

The kernel computes ``PerchEnv.transition`` vehicle by vehicle (``numba.prange`` over N, float64
inside whatever the tensors' dtype): the motor thrusts from the pre-squash action, the model step of
:mod:`perchbench.model.numba_backend` on each vehicle's plant, the reward, the contact terms, the success
rules and the outcome codes of :mod:`perchbench.problem.task`.
"""

from __future__ import annotations

from typing import NamedTuple

from perchbench.kernels import AVAILABLE, transition_kernel
from perchbench.metrics import SuccessCriteria
from perchbench.problem.task import Bounds


class EnvParameters(NamedTuple):
    """The numbers of one environment step (SI; see :class:`perchbench.learning.env.EnvConfig`)."""

    thrust_min_n: float
    thrust_max_n: float
    hover_motor_n: float
    dt_s: float
    rk4: bool
    max_time_s: float
    bounds: Bounds
    w1: float
    w2: float
    w3: float
    contact_bonus: float
    success_bonus: float
    k_e: float
    k_att: float
    k_vn: float
    k_vt: float
    k_rate: float
    target_normal_speed_mps: float
    crash_penalty: float
    k_progress: float
    gamma_shaping: float
    w_action_rate: float
    w_body_rate: float
    action_thrust_margin: float
    action_body_rate_max_radps: float
    action_angular_acceleration_max_radps2: float
    contact_error_max_m: float
    pitch_error_max_deg: float
    normal_speed_max_mps: float


def env_parameters(vehicle, config, hover_motor: float, criteria: SuccessCriteria = SuccessCriteria()) -> EnvParameters:
    """The :class:`EnvParameters` of a Vehicle, an EnvConfig and the success criteria."""
    c = config
    f = float
    bounds = Bounds(f(c.floor_z), f(c.box_x_min), f(c.box_yz_max), f(c.max_body_rate_radps))
    return EnvParameters(
        f(vehicle.thrust_min_n), f(vehicle.thrust_max_n), f(hover_motor), f(c.dt_s), c.integrator == "rk4",
        f(c.max_time_s), bounds, f(c.w1), f(c.w2), f(c.w3), f(c.contact_bonus), f(c.success_bonus), f(c.k_e), f(c.k_att), f(c.k_vn),
        f(c.k_vt), f(c.k_rate), f(c.target_normal_speed_mps), f(c.crash_penalty), f(c.k_progress),
        f(c.gamma_shaping), f(c.w_action_rate), f(c.w_body_rate), f(c.action_thrust_margin),
        f(c.action_body_rate_max_radps), f(c.action_angular_acceleration_max_radps2),
        f(criteria.contact_error_max_cm) / 100.0, f(criteria.pitch_error_max_deg), f(criteria.normal_speed_max_mps))


__all__ = ["AVAILABLE", "transition_kernel", "EnvParameters", "env_parameters"]
