"""The flatness map of :mod:`perchbench.flatness` compiled, row by row: what the trackers' reference
tables need of it (attitude, collective thrust, body rates and their derivative).

The numpy map in :mod:`perchbench.flatness` is the definition (its module docstring has the equations);
this is the same sequence of operations on one sample at a time, so that a table of a batch's plans
over every control tick (~10^5 samples) costs a fraction of a millisecond a plan instead of ~3 ms of numpy
passes. ``tests/test_flatness.py`` checks the two against each other (attitude, thrust and rates to
1e-12, the finite-difference angular acceleration to 1e-9).
"""

from __future__ import annotations

import math

import numpy as np

from perchbench.flatness import _DIRECTIONAL_STEP_S
from perchbench.model.compile import compiled, jitable
from perchbench.trajectory import FlatOutput
from perchbench.problem.vehicle import Vehicle


@jitable
def _attitude_and_rate(a0, a1, a2, j0, j1, j2, yaw, yaw_rate, g, r, omega):
    """``flatness.attitude_and_rates`` of one sample: R into r (3, 3), Omega into omega (3,); returns
    |f| (the specific thrust's norm)."""
    f0, f1, f2 = a0 - g[0], a1 - g[1], a2 - g[2]
    fn = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
    z0, z1, z2 = f0 / fn, f1 / fn, f2 / fn
    jz = j0 * z0 + j1 * z1 + j2 * z2
    zd0, zd1, zd2 = (j0 - jz * z0) / fn, (j1 - jz * z1) / fn, (j2 - jz * z2) / fn
    # rotation_from_thrust_axis: the axis normalised again, e_y, b_x = e_y x b_z / |.|, b_y = b_z x b_x
    nz = math.sqrt(z0 * z0 + z1 * z1 + z2 * z2)
    c0, c1, c2 = z0 / nz, z1 / nz, z2 / nz
    s, c = math.sin(yaw), math.cos(yaw)
    e0, e1 = -s, c
    x0, x1, x2 = e1 * c2 - 0.0 * c1, 0.0 * c0 - e0 * c2, e0 * c1 - e1 * c0
    nx = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    x0, x1, x2 = x0 / nx, x1 / nx, x2 / nx
    y0, y1, y2 = c1 * x2 - c2 * x1, c2 * x0 - c0 * x2, c0 * x1 - c1 * x0
    r[0, 0], r[1, 0], r[2, 0] = x0, x1, x2
    r[0, 1], r[1, 1], r[2, 1] = y0, y1, y2
    r[0, 2], r[1, 2], r[2, 2] = c0, c1, c2
    # derivatives of the columns (with the once-normalised axis, as the numpy map)
    ed0, ed1 = yaw_rate * -c, yaw_rate * -s
    u0, u1, u2 = e1 * z2 - 0.0 * z1, 0.0 * z0 - e0 * z2, e0 * z1 - e1 * z0
    un = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    ud0 = (ed1 * z2 - 0.0 * z1) + (e1 * zd2 - 0.0 * zd1)
    ud1 = (0.0 * z0 - ed0 * z2) + (0.0 * zd0 - e0 * zd2)
    ud2 = (ed0 * z1 - ed1 * z0) + (e0 * zd1 - e1 * zd0)
    ux = ud0 * x0 + ud1 * x1 + ud2 * x2
    xd0, xd1, xd2 = (ud0 - ux * x0) / un, (ud1 - ux * x1) / un, (ud2 - ux * x2) / un
    yd0 = (zd1 * x2 - zd2 * x1) + (z1 * xd2 - z2 * xd1)
    yd1 = (zd2 * x0 - zd0 * x2) + (z2 * xd0 - z0 * xd2)
    yd2 = (zd0 * x1 - zd1 * x0) + (z0 * xd1 - z1 * xd0)
    # Omega = vee(R^T dR/dt), dR/dt = [b_x', b_y', b_z'] as columns
    m21 = c0 * yd0 + c1 * yd1 + c2 * yd2    # b_z . b_y'
    m12 = y0 * zd0 + y1 * zd1 + y2 * zd2    # b_y . b_z'
    m02 = x0 * zd0 + x1 * zd1 + x2 * zd2    # b_x . b_z'
    m20 = c0 * xd0 + c1 * xd1 + c2 * xd2    # b_z . b_x'
    m10 = y0 * xd0 + y1 * xd1 + y2 * xd2    # b_y . b_x'
    m01 = x0 * yd0 + x1 * yd1 + x2 * yd2    # b_x . b_y'
    omega[0] = 0.5 * (m21 - m12)
    omega[1] = 0.5 * (m02 - m20)
    omega[2] = 0.5 * (m10 - m01)
    return fn


@compiled
def flat_rows(a, j, s, yaw, yaw_rate, yaw_accel, g, mass, h, attitude, thrust, omega, omega_dot):
    """``flatness.flat_state``'s attitude (K, 3, 3), thrust (K,), Omega (K, 3) and dOmega/dt (K, 3) of K
    samples a, j, s (K, 3), yaw, yaw_rate, yaw_accel (K,), into the output arrays; ``h`` the directional
    step."""
    r_tmp = np.empty((3, 3))
    w_plus = np.empty(3)
    w_minus = np.empty(3)
    for k in range(a.shape[0]):
        fn = _attitude_and_rate(a[k, 0], a[k, 1], a[k, 2], j[k, 0], j[k, 1], j[k, 2], yaw[k], yaw_rate[k], g,
                                attitude[k], omega[k])
        thrust[k] = mass * fn
        _attitude_and_rate(a[k, 0] + h * j[k, 0], a[k, 1] + h * j[k, 1], a[k, 2] + h * j[k, 2],
                           j[k, 0] + h * s[k, 0], j[k, 1] + h * s[k, 1], j[k, 2] + h * s[k, 2],
                           yaw[k] + h * yaw_rate[k], yaw_rate[k] + h * yaw_accel[k], g, r_tmp, w_plus)
        _attitude_and_rate(a[k, 0] - h * j[k, 0], a[k, 1] - h * j[k, 1], a[k, 2] - h * j[k, 2],
                           j[k, 0] - h * s[k, 0], j[k, 1] - h * s[k, 1], j[k, 2] - h * s[k, 2],
                           yaw[k] - h * yaw_rate[k], yaw_rate[k] - h * yaw_accel[k], g, r_tmp, w_minus)
        for i in range(3):
            omega_dot[k, i] = (w_plus[i] - w_minus[i]) / (2 * h)


def reference_flatness(vehicle: Vehicle, ref: FlatOutput) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(attitude (K, 3, 3), thrust (K,), body rate (K, 3), body acceleration (K, 3)) of the samples
    ``ref`` (leading axis K; snap and yaw acceleration 0 where absent), as ``flatness.flat_state``."""
    a = np.ascontiguousarray(np.atleast_2d(ref.acceleration_mps2), dtype=float)
    j = np.ascontiguousarray(np.atleast_2d(ref.jerk_mps3), dtype=float)
    s = np.zeros_like(j) if ref.snap_mps4 is None else np.ascontiguousarray(np.atleast_2d(ref.snap_mps4), dtype=float)
    yaw = np.ascontiguousarray(np.atleast_1d(ref.yaw_rad), dtype=float)
    yaw_rate = np.ascontiguousarray(np.atleast_1d(ref.yaw_rate_radps), dtype=float)
    yaw_accel = (np.zeros_like(yaw_rate) if ref.yaw_accel_radps2 is None
                 else np.ascontiguousarray(np.atleast_1d(ref.yaw_accel_radps2), dtype=float))
    k = a.shape[0]
    attitude, thrust = np.empty((k, 3, 3)), np.empty(k)
    omega, omega_dot = np.empty((k, 3)), np.empty((k, 3))
    flat_rows(a, j, s, yaw, yaw_rate, yaw_accel, np.asarray(vehicle.gravity_vector, dtype=float),
              float(vehicle.mass_kg), _DIRECTIONAL_STEP_S, attitude, thrust, omega, omega_dot)
    return attitude, thrust, omega, omega_dot
