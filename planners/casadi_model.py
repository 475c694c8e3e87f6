"""The rigid-body quadrotor model of :mod:`perchbench.dynamics`, written in CasADi for the
``collocation`` planner.

Same parameters (a :class:`perchbench.vehicle.Vehicle`), same equations::

    dp/dt     = v
    dv/dt     = (T / m) R e3 + g
    dR/dt     = R hat(Omega)
    dOmega/dt = J^-1 (tau - Omega x J Omega)
    dT_i/dt   = (u_i - T_i) / tau_m            (only when motor_time_constant_s > 0)

with ``[tau; T] = A [T_1..T_4]`` (``Vehicle.allocation_matrix``). Two forms:

* :func:`flat_rhs` - the 22-entry state of ``perchbench.dynamics.STATE_LAYOUT`` (R row-major), entry
  for entry the numpy ``derivative`` (the test compares them to 1e-9);
* :func:`quaternion_rhs` - the state the planner optimises over, ``[p (3), v (3), q (4), Omega (3)]``
  plus ``T (4)`` with motor lag. ``q = (w, x, y, z)`` enters the rotation through the *homogeneous* map
  :func:`rotation_from_quaternion` (``R(q) = R(q / |q|)``), which is a rotation for every q != 0, so the
  attitude is always on SO(3). The quaternion kinematics are ``dq/dt = 1/2 q (x) (0, Omega) +
  k (1 - |q|^2) q``: the first term makes ``d R(q)/dt = R(q) hat(Omega)`` exactly, the second (radial, so
  it leaves R(q) unchanged) pulls ``|q|`` back to 1 against the discretisation drift.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from perchbench.vehicle import Vehicle

QUATERNION_STABILISATION_PER_S = 1.0
"""k in dq/dt = ... + k (1 - |q|^2) q (1/s): pulls |q| back to 1; no effect on R(q)."""


def state_size(vehicle: Vehicle) -> int:
    """Length of the planner's state: 13, or 17 with motor lag."""
    return 13 + (4 if vehicle.motor_time_constant_s > 0 else 0)


def rotation_from_quaternion(q):
    """Homogeneous quaternion -> rotation map (3 x 3 CasADi expression); a rotation for any q != 0."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    n = w * w + x * x + y * y + z * z
    r = ca.vertcat(
        ca.horzcat(w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)),
        ca.horzcat(2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)),
        ca.horzcat(2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z),
    )
    return r / n


def _wrench(vehicle: Vehicle, thrusts):
    """(torque (3), collective thrust) from the four motor thrusts."""
    w = ca.mtimes(ca.DM(vehicle.allocation_matrix), thrusts)
    return w[0:3], w[3]


def _body_accel(vehicle: Vehicle, omega, torque):
    j = ca.DM(vehicle.inertia_kgm2)
    j_inv = ca.DM(np.linalg.inv(vehicle.inertia_kgm2))
    return ca.mtimes(j_inv, torque - ca.cross(omega, ca.mtimes(j, omega)))


def angular_acceleration(vehicle: Vehicle, x, u):
    """dOmega/dt = J^-1 (tau - Omega x J Omega) (3,) on the planner's state ``x`` with commands ``u``:
    the torque of the motor states with motor lag, of the commands without."""
    thrusts = x[13:17] if vehicle.motor_time_constant_s > 0 else u
    torque, _ = _wrench(vehicle, thrusts)
    return _body_accel(vehicle, x[10:13], torque)


def flat_rhs(vehicle: Vehicle) -> ca.Function:
    """``f(x22, u4) -> dx22/dt``, the numpy ``perchbench.dynamics.derivative`` in CasADi (SX)."""
    x = ca.SX.sym("x", 22)
    u = ca.SX.sym("u", 4)
    m = vehicle.mass_kg
    tau_m = vehicle.motor_time_constant_s
    thrusts = x[18:22] if tau_m > 0 else u
    torque, collective = _wrench(vehicle, thrusts)
    r = ca.reshape(x[6:15], 3, 3).T  # row-major storage
    omega = x[15:18]
    acc = r[:, 2] * (collective / m) + ca.DM(vehicle.gravity_vector)
    r_dot = ca.mtimes(r, ca.skew(omega))
    dx = ca.vertcat(
        x[3:6], acc, ca.reshape(r_dot.T, 9, 1), _body_accel(vehicle, omega, torque),
        (u - x[18:22]) / tau_m if tau_m > 0 else ca.SX.zeros(4),
    )
    return ca.Function("flat_rhs", [x, u], [dx], ["x", "u"], ["xdot"])


def quaternion_rhs(vehicle: Vehicle, stabilisation_per_s: float = QUATERNION_STABILISATION_PER_S) -> ca.Function:
    """``f(x, u) -> dx/dt`` on the planner's state (see the module docstring), SX."""
    nx = state_size(vehicle)
    x = ca.SX.sym("x", nx)
    u = ca.SX.sym("u", 4)
    m = vehicle.mass_kg
    tau_m = vehicle.motor_time_constant_s
    thrusts = x[13:17] if tau_m > 0 else u
    torque, collective = _wrench(vehicle, thrusts)
    q = x[6:10]
    omega = x[10:13]
    r = rotation_from_quaternion(q)
    acc = r[:, 2] * (collective / m) + ca.DM(vehicle.gravity_vector)
    w, qx, qy, qz = q[0], q[1], q[2], q[3]
    ox, oy, oz = omega[0], omega[1], omega[2]
    q_dot = 0.5 * ca.vertcat(
        -qx * ox - qy * oy - qz * oz,
        w * ox + qy * oz - qz * oy,
        w * oy - qx * oz + qz * ox,
        w * oz + qx * oy - qy * ox,
    ) + stabilisation_per_s * (1 - ca.sumsqr(q)) * q
    parts = [x[3:6], acc, q_dot, _body_accel(vehicle, omega, torque)]
    if tau_m > 0:
        parts.append((u - x[13:17]) / tau_m)
    return ca.Function("quaternion_rhs", [x, u], [ca.vertcat(*parts)], ["x", "u"], ["xdot"])


def outputs(vehicle: Vehicle) -> ca.Function:
    """``g(x, u, dT/dt, d2T/dt2) -> (R (3x3), a (3), T, jerk (3), snap (3))`` along the model.

    With the collective thrust T and its derivatives (inputs: from the control polynomial or the motor
    lag), ``e = R e3`` and ``de/dt = R (Omega x e3)``::

        a    = (T / m) R e3 + g
        jerk = (R hat(Omega) e3 T + R e3 dT/dt) / m
        snap = (R (hat(Omega)^2 e3 T + hat(dOmega/dt) e3 T + 2 hat(Omega) e3 dT/dt) + R e3 d2T/dt2) / m

    with ``dOmega/dt`` from the model (the motor thrusts of x or u).
    """
    nx = state_size(vehicle)
    x = ca.SX.sym("x", nx)
    u = ca.SX.sym("u", 4)
    t_dot = ca.SX.sym("tdot")
    t_ddot = ca.SX.sym("tddot")
    m = vehicle.mass_kg
    thrusts = x[13:17] if vehicle.motor_time_constant_s > 0 else u
    torque, collective = _wrench(vehicle, thrusts)
    r = rotation_from_quaternion(x[6:10])
    omega = x[10:13]
    omega_dot = _body_accel(vehicle, omega, torque)
    e3 = ca.DM([0, 0, 1])
    w_e3 = ca.cross(omega, e3)
    acc = r[:, 2] * (collective / m) + ca.DM(vehicle.gravity_vector)
    jerk = (ca.mtimes(r, w_e3) * collective + r[:, 2] * t_dot) / m
    snap = (ca.mtimes(r, ca.cross(omega, w_e3) * collective + ca.cross(omega_dot, e3) * collective
                      + 2 * w_e3 * t_dot) + r[:, 2] * t_ddot) / m
    return ca.Function("outputs", [x, u, t_dot, t_ddot], [r, acc, collective, jerk, snap],
                       ["x", "u", "tdot", "tddot"], ["R", "a", "T", "j", "s"])
