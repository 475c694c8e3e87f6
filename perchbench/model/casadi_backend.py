"""The model as CasADi symbols (SX), for the ``collocation`` planner: the equations of
:mod:`perchbench.model.equations` evaluated on symbolic components.

Two state forms:

* :func:`flat_rhs` - the 22-entry flat state of :data:`perchbench.model.state.STATE_LAYOUT` (R row-major);
* :func:`quaternion_rhs` - the state the planner optimises over, ``[p (3), v (3), q (4), Omega (3)]``
  plus ``T (4)`` with motor lag. ``q = (w, x, y, z)`` enters the rotation through the homogeneous map
  :func:`perchbench.model.equations.rotation_from_quaternion` (``R(q) = R(q / |q|)``), a rotation for
  every q != 0, so the attitude is always on SO(3). The quaternion kinematics are
  ``dq/dt = 1/2 q (x) (0, Omega) + k (1 - |q|^2) q``: the first term makes ``d R(q)/dt = R(q) hat(Omega)``
  exactly, the second (radial, so it leaves R(q) unchanged) pulls ``|q|`` back to 1 against the
  discretisation drift.
"""

from __future__ import annotations

import casadi as ca

from perchbench.model import equations
from perchbench.model.parameters import model_parameters

QUATERNION_STABILISATION_PER_S = 1.0
"""k in dq/dt = ... + k (1 - |q|^2) q (1/s): pulls |q| back to 1; no effect on R(q)."""


def state_size(vehicle) -> int:
    """Length of the planner's state: 13, or 17 with motor lag."""
    return 13 + (4 if vehicle.motor_time_constant_s > 0 else 0)


def _parts(v, start: int, n: int) -> tuple:
    return tuple(v[start + i] for i in range(n))


def rotation_from_quaternion(q) -> ca.SX:
    """R(q) (3 x 3 CasADi expression) of a quaternion expression (4)."""
    r = equations.rotation_from_quaternion(_parts(q, 0, 4))
    return ca.vertcat(ca.horzcat(*r[0:3]), ca.horzcat(*r[3:6]), ca.horzcat(*r[6:9]))


def _thrusts(p, x, u, first_motor: int) -> tuple:
    """The thrusts the motors produce: the motor states of ``x`` from ``first_motor`` with lag, else ``u``."""
    motors = _parts(x, first_motor, 4) if p.motor_time_constant_s > 0 else None
    return equations.produced_thrusts(p.motor_time_constant_s, motors, _parts(u, 0, 4))


def angular_acceleration(vehicle, x, u):
    """dOmega/dt (3) on the planner's state ``x`` with commands ``u``: the torque of the motor states
    with motor lag, of the commands without."""
    p = model_parameters(vehicle)
    w = equations.wrench(p.allocation, _thrusts(p, x, u, 13))
    return ca.vertcat(*equations.angular_acceleration(p.inertia_kgm2, p.inertia_inverse, _parts(x, 10, 3), w[0:3]))


def flat_rhs(vehicle) -> ca.Function:
    """``f(x22, u4) -> dx22/dt``: :func:`perchbench.model.equations.state_derivative` in SX."""
    x = ca.SX.sym("x", 22)
    u = ca.SX.sym("u", 4)
    dx = equations.state_derivative(_parts(x, 0, 22), _parts(u, 0, 4), model_parameters(vehicle))
    return ca.Function("flat_rhs", [x, u], [ca.vertcat(*dx)], ["x", "u"], ["xdot"])


def quaternion_rhs(vehicle, stabilisation_per_s: float = QUATERNION_STABILISATION_PER_S) -> ca.Function:
    """``f(x, u) -> dx/dt`` on the planner's quaternion state (see the module docstring), SX."""
    p = model_parameters(vehicle)
    x = ca.SX.sym("x", state_size(vehicle))
    u = ca.SX.sym("u", 4)
    q, omega = _parts(x, 6, 4), _parts(x, 10, 3)
    w = equations.wrench(p.allocation, _thrusts(p, x, u, 13))
    r = equations.rotation_from_quaternion(q)
    acc = equations.translational_acceleration(p.mass_kg, p.gravity_mps2, (r[2], r[5], r[8]), w[3])
    radial = stabilisation_per_s * (1 - (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]))
    q_dot = tuple(d + radial * qi for d, qi in zip(equations.quaternion_rate(q, omega), q))
    omega_dot = equations.angular_acceleration(p.inertia_kgm2, p.inertia_inverse, omega, w[0:3])
    parts = _parts(x, 3, 3) + acc + q_dot + omega_dot
    if p.motor_time_constant_s > 0:
        parts = parts + equations.motor_rate(p.motor_time_constant_s, _parts(u, 0, 4), _parts(x, 13, 4))
    return ca.Function("quaternion_rhs", [x, u], [ca.vertcat(*parts)], ["x", "u"], ["xdot"])


def outputs(vehicle) -> ca.Function:
    """``g(x, u, dT/dt, d2T/dt2) -> (R (3x3), a (3), T, jerk (3), snap (3))`` along the model.

    With the collective thrust T and its derivatives (inputs: from the control polynomial or the motor
    lag), ``e = R e3`` and ``de/dt = R (Omega x e3)``::

        a    = (T / m) R e3 + g
        jerk = (R hat(Omega) e3 T + R e3 dT/dt) / m
        snap = (R (hat(Omega)^2 e3 T + hat(dOmega/dt) e3 T + 2 hat(Omega) e3 dT/dt) + R e3 d2T/dt2) / m

    with ``dOmega/dt`` from the model (the motor thrusts of x or u).
    """
    p = model_parameters(vehicle)
    x = ca.SX.sym("x", state_size(vehicle))
    u = ca.SX.sym("u", 4)
    t_dot = ca.SX.sym("tdot")
    t_ddot = ca.SX.sym("tddot")
    m = p.mass_kg
    w = equations.wrench(p.allocation, _thrusts(p, x, u, 13))
    collective = w[3]
    r = rotation_from_quaternion(x[6:10])
    omega = _parts(x, 10, 3)
    omega_dot = ca.vertcat(*equations.angular_acceleration(p.inertia_kgm2, p.inertia_inverse, omega, w[0:3]))
    e3 = (0.0, 0.0, 1.0)
    w_e3 = equations.cross(omega, e3)
    acc = ca.vertcat(*equations.translational_acceleration(m, p.gravity_mps2, (r[0, 2], r[1, 2], r[2, 2]), collective))
    r9 = tuple(r[i, j] for i in range(3) for j in range(3))
    jerk = ca.vertcat(*equations.jerk(m, (r9[2], r9[5], r9[8]), equations.thrust_axis_rate(r9, omega), collective, t_dot))
    snap = (ca.mtimes(r, ca.vertcat(*equations.cross(omega, w_e3)) * collective
                      + ca.vertcat(*equations.cross(_parts(omega_dot, 0, 3), e3)) * collective
                      + 2 * ca.vertcat(*w_e3) * t_dot) + r[:, 2] * t_ddot) / m
    return ca.Function("outputs", [x, u, t_dot, t_ddot], [r, acc, collective, jerk, snap],
                       ["x", "u", "tdot", "tddot"], ["R", "a", "T", "j", "s"])
