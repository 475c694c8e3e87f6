"""Differential flatness of the quadrotor: flat outputs (position derivatives, yaw) -> attitude, thrust,
body rates, angular acceleration, torques and motor thrusts, batched over samples.

With the specific thrust ``f = a - g`` (m/s^2):

    T      = m |f|,                       b_z = f / |f|
    dT/dt  = m (j . b_z),                 db_z/dt = (j - (j . b_z) b_z) / |f|
    e_y    = (-sin psi, cos psi, 0),      b_x = e_y x b_z / |e_y x b_z|,   b_y = b_z x b_x   (paper, IV-A)
    Omega  = vee(R^T dR/dt)               with dR/dt from the derivatives of the three columns
    dOmega/dt = directional derivative of Omega along (j, s, psi_dot, psi_ddot) (central difference,
                step 1e-4 s; psi_ddot = 0 where the trajectory does not give it)
    tau    = J dOmega/dt + Omega x J Omega,     [T_1..T_4] = A^-1 [tau; T]

The jerk feed-forward of the trackers (``Omega_ref``, Tal & Karaman 2018) and the feasibility check
both come from here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from perchbench.model import numpy_backend

from perchbench.rotations import rotation_from_thrust_axis, vee
from perchbench.trajectory import FlatOutput
from perchbench.problem.vehicle import Vehicle

_DIRECTIONAL_STEP_S = 1e-4


@dataclass(frozen=True)
class FlatState:
    """Inputs and attitude implied by flat outputs; leading axis K.

    Attributes:
        attitude: (K, 3, 3) reference rotation R_ref.
        thrust_n: (K,) collective thrust; thrust_rate_nps: (K,) its derivative.
        body_rate_radps: (K, 3) Omega_ref in the body frame of R_ref.
        body_accel_radps2: (K, 3) dOmega_ref/dt.
        torque_nm: (K, 3) body torques; motor_thrust_n: (K, 4) motor thrusts [T1..T4].
    """

    attitude: np.ndarray
    thrust_n: np.ndarray
    thrust_rate_nps: np.ndarray
    body_rate_radps: np.ndarray
    body_accel_radps2: np.ndarray
    torque_nm: np.ndarray
    motor_thrust_n: np.ndarray


def attitude_and_rates(vehicle: Vehicle, acceleration_mps2, jerk_mps3, yaw_rad, yaw_rate_radps):
    """R (K, 3, 3), thrust (K,), thrust rate (K,), Omega (K, 3) from a, j (K, 3) and psi, psi_dot (K,)."""
    a = np.atleast_2d(acceleration_mps2)
    j = np.atleast_2d(jerk_mps3)
    yaw = np.atleast_1d(yaw_rad)
    yaw_rate = np.atleast_1d(yaw_rate_radps)
    f = numpy_backend.specific_thrust(vehicle.gravity_vector, a)
    f_norm = np.linalg.norm(f, axis=-1)
    b_z = f / f_norm[:, None]
    b_z_dot = (j - np.sum(j * b_z, axis=-1, keepdims=True) * b_z) / f_norm[:, None]
    r = rotation_from_thrust_axis(b_z, yaw)
    b_x = r[:, :, 0]
    e_y = np.stack([-np.sin(yaw), np.cos(yaw), np.zeros_like(yaw)], axis=-1)
    e_y_dot = yaw_rate[:, None] * np.stack([-np.cos(yaw), -np.sin(yaw), np.zeros_like(yaw)], axis=-1)
    u = np.cross(e_y, b_z)
    u_norm = np.linalg.norm(u, axis=-1, keepdims=True)
    u_dot = np.cross(e_y_dot, b_z) + np.cross(e_y, b_z_dot)
    b_x_dot = (u_dot - np.sum(u_dot * b_x, axis=-1, keepdims=True) * b_x) / u_norm
    b_y_dot = np.cross(b_z_dot, b_x) + np.cross(b_z, b_x_dot)
    r_dot = np.stack([b_x_dot, b_y_dot, b_z_dot], axis=-1)
    omega = vee(np.swapaxes(r, -1, -2) @ r_dot)
    thrust = vehicle.mass_kg * f_norm
    thrust_rate = vehicle.mass_kg * np.sum(j * b_z, axis=-1)
    return r, thrust, thrust_rate, omega


def flat_state(vehicle: Vehicle, ref: FlatOutput) -> FlatState:
    """Everything the flat outputs ``ref`` (leading axis K) imply for ``vehicle``."""
    a = np.atleast_2d(ref.acceleration_mps2)
    j = np.atleast_2d(ref.jerk_mps3)
    s = np.zeros_like(j) if ref.snap_mps4 is None else np.atleast_2d(ref.snap_mps4)
    yaw = np.atleast_1d(ref.yaw_rad)
    yaw_rate = np.atleast_1d(ref.yaw_rate_radps)
    yaw_acc = np.zeros_like(yaw_rate) if ref.yaw_accel_radps2 is None else np.atleast_1d(ref.yaw_accel_radps2)
    r, thrust, thrust_rate, omega = attitude_and_rates(vehicle, a, j, yaw, yaw_rate)
    h = _DIRECTIONAL_STEP_S
    _, _, _, w_plus = attitude_and_rates(vehicle, a + h * j, j + h * s, yaw + h * yaw_rate,
                                         yaw_rate + h * yaw_acc)
    _, _, _, w_minus = attitude_and_rates(vehicle, a - h * j, j - h * s, yaw - h * yaw_rate,
                                          yaw_rate - h * yaw_acc)
    omega_dot = (w_plus - w_minus) / (2 * h)
    torque = numpy_backend.body_torque(vehicle.inertia_kgm2, omega, omega_dot)
    motors = numpy_backend.motor_commands(vehicle.inverse_allocation_matrix,
                                          np.concatenate([torque, thrust[..., None]], axis=-1))
    return FlatState(attitude=r, thrust_n=thrust, thrust_rate_nps=thrust_rate, body_rate_radps=omega,
                     body_accel_radps2=omega_dot, torque_nm=torque, motor_thrust_n=motors)
