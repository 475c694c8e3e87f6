"""The model on numpy arrays: :mod:`perchbench.model.equations` evaluated component-wise on a batch.

Each component of the equations is one array over the batch (``x[:, i]``), so the same source that
numba compiles runs here unchanged. Used where a batch is already numpy and small (the inverse
dynamics of trackers, flatness and feasibility along whole trajectories) and as the reference the
compiled step is tested against.
"""

from __future__ import annotations

import numpy as np

from perchbench.model import equations
from perchbench.model.parameters import ModelParameters
from perchbench.model.state import STATE_SIZE, Integrator
from perchbench.rotations import project_to_so3


def _components(a: np.ndarray, n: int) -> tuple:
    """The last axis of ``a`` (..., n) as a tuple of n arrays."""
    return tuple(a[..., i] for i in range(n))


def _stack(parts, like: np.ndarray) -> np.ndarray:
    """Components back into one array (..., k), scalars broadcast to the batch shape of ``like``."""
    return np.stack(np.broadcast_arrays(*parts, like), axis=-1)[..., :-1].copy()


def derivative(p: ModelParameters, x: np.ndarray, u: np.ndarray, force: np.ndarray | None = None) -> np.ndarray:
    """dx/dt (N, 22) of states x (N, 22) under commands u (N, 4) and world forces (N, 3) or None."""
    f = None if force is None else _components(np.asarray(force, dtype=float), 3)
    d = equations.state_derivative(_components(x, STATE_SIZE), _components(np.asarray(u, dtype=float), 4), p, f)
    return _stack(d, x[..., 0])


def step(p: ModelParameters, x: np.ndarray, u: np.ndarray, dt_s: float, integrator: str = "rk4",
         force: np.ndarray | None = None) -> np.ndarray:
    """One step of ``dt_s`` (Euler or RK4, commands and force held), R projected onto SO(3) by the SVD."""
    f = lambda y: derivative(p, y, u, force)  # noqa: E731
    if Integrator(integrator) is Integrator.EULER:
        x_new = x + dt_s * f(x)
    else:
        k1 = f(x)
        k2 = f(x + 0.5 * dt_s * k1)
        k3 = f(x + 0.5 * dt_s * k2)
        k4 = f(x + dt_s * k3)
        x_new = x + (dt_s / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    x_new[:, 6:15] = project_to_so3(x_new[:, 6:15].reshape(-1, 3, 3)).reshape(-1, 9)
    if p.motor_time_constant_s <= 0:
        x_new[:, 18:22] = u
    return x_new


def body_torque(inertia_kgm2: np.ndarray, omega: np.ndarray, omega_dot: np.ndarray) -> np.ndarray:
    """``tau = J dOmega/dt + Omega x J Omega`` (..., 3) for body rates and their derivatives (..., 3)."""
    omega, omega_dot = np.asarray(omega, dtype=float), np.asarray(omega_dot, dtype=float)
    tau = equations.body_torque(inertia_kgm2, _components(omega, 3), _components(omega_dot, 3))
    return _stack(tau, omega[..., 0] + omega_dot[..., 0])


def angular_acceleration(inertia_kgm2: np.ndarray, inertia_inverse: np.ndarray, omega: np.ndarray,
                         torque: np.ndarray) -> np.ndarray:
    """``dOmega/dt = J^-1 (tau - Omega x J Omega)`` (..., 3)."""
    omega, torque = np.asarray(omega, dtype=float), np.asarray(torque, dtype=float)
    acc = equations.angular_acceleration(inertia_kgm2, inertia_inverse, _components(omega, 3), _components(torque, 3))
    return _stack(acc, omega[..., 0] + torque[..., 0])


def wrench(allocation: np.ndarray, thrusts: np.ndarray) -> np.ndarray:
    """``[tau; T] = A [T_1..T_4]`` (..., 4) of motor thrusts (..., 4)."""
    thrusts = np.asarray(thrusts, dtype=float)
    return _stack(equations.wrench(allocation, _components(thrusts, 4)), thrusts[..., 0])


def motor_commands(allocation_inverse: np.ndarray, wrench_: np.ndarray) -> np.ndarray:
    """``A^-1 [tau; T]`` (..., 4): the motor thrusts of a wrench (..., 4), without limits."""
    wrench_ = np.asarray(wrench_, dtype=float)
    return _stack(equations.motor_commands(allocation_inverse, _components(wrench_, 4)), wrench_[..., 0])


def specific_thrust(gravity_mps2: np.ndarray, acceleration_mps2: np.ndarray) -> np.ndarray:
    """``(T / m) b_z = a - g`` (..., 3) for world accelerations (..., 3)."""
    a = np.asarray(acceleration_mps2, dtype=float)
    return _stack(equations.specific_thrust(gravity_mps2, _components(a, 3)), a[..., 0])


def translational_acceleration(mass_kg: float, gravity_mps2: np.ndarray, thrust_axis: np.ndarray,
                               collective_n: np.ndarray) -> np.ndarray:
    """``(T / m) b_z + g`` (..., 3) for thrust axes (..., 3) and collective thrusts (...)."""
    b = np.asarray(thrust_axis, dtype=float)
    return _stack(equations.translational_acceleration(mass_kg, gravity_mps2, _components(b, 3), collective_n), b[..., 0])


def jerk(mass_kg: float, rotation: np.ndarray, omega: np.ndarray, collective_n: np.ndarray,
         collective_rate_nps: np.ndarray) -> np.ndarray:
    """``(R (Omega x e3) T + R e3 dT/dt) / m`` (..., 3) for rotations (..., 3, 3), body rates (..., 3) and
    the collective thrust and its rate (...)."""
    r = np.asarray(rotation, dtype=float)
    r9 = _components(r.reshape(r.shape[:-2] + (9,)), 9)
    axis_rate = equations.thrust_axis_rate(r9, _components(np.asarray(omega, dtype=float), 3))
    j = equations.jerk(mass_kg, (r9[2], r9[5], r9[8]), axis_rate, collective_n, collective_rate_nps)
    return _stack(j, r[..., 0, 0])
