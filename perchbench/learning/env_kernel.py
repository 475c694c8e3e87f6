"""The perching environment's transition compiled with numba: one loop over the vehicles, in parallel.

:meth:`perchbench.learning.env.PerchEnv.transition` in torch is ~150 small elementwise ops on (N, k)
tensors per step (four RK4 stages, the polar projection, the reward and the episode ends); on two CPU
cores their dispatch and memory traffic cost ~7 ms per step at N = 4096. This kernel computes the same
transition vehicle by vehicle (``numba.prange`` over N, float64 inside whatever the tensors' dtype):

* the motor thrusts from the pre-squash action, ``T_min + (tanh z + 1)/2 (T_max - T_min)``;
* the step of :func:`perchbench.learning.env.step_torch` (= :func:`perchbench.dynamics.step`): Euler or
  RK4 of eq. rotor_dynamic, R projected onto SO(3) by Newton-Schulz iterations
  ``X <- X (3 I - X^T X) / 2`` run to convergence (|X^T X - I| < 1e-14, at most 8), the orthogonal polar
  factor that the SVD gives;
* the reward, the contact terms, the success test and the outcome codes of ``PerchEnv.transition``
  (each line mirrors one there).

``tests/test_learning_env.py`` checks the kernel against the torch transition in float64 to 1e-10
(states, rewards, outcomes, success) on random states that reach every outcome.
"""

from __future__ import annotations

import numpy as np

from perchbench.kernels import AVAILABLE, transition_kernel


def pack_params(vehicle, config, hover_motor: float) -> np.ndarray:
    """The float64 parameter vector of :func:`transition_kernel` from a Vehicle and an EnvConfig."""
    c = config
    return np.array([vehicle.mass_kg, vehicle.motor_time_constant_s, vehicle.thrust_min_n, vehicle.thrust_max_n,
                     hover_motor, c.dt_s, 1.0 if c.integrator == "rk4" else 0.0, c.w1, c.w2, c.w3, c.contact_bonus,
                     c.k_e, c.k_att, c.k_vn, c.k_vt, c.k_rate, c.target_normal_speed_mps, c.crash_penalty,
                     c.k_progress, c.gamma_shaping, c.floor_z, c.box_x_min, c.box_yz_max, c.max_body_rate_radps,
                     c.max_time_s, c.w_action_rate, c.w_body_rate, c.action_thrust_margin,
                     c.action_body_rate_max_radps, c.action_angular_acceleration_max_radps2], dtype=float)


__all__ = ["AVAILABLE", "transition_kernel", "pack_params"]
