"""The rigid-body quadrotor model of the paper (eq. rotor_dynamic), batched in numpy.

This is the one definition of the physics in perchbench: the plant, the trackers' inverse models, the
feasibility check and (later) the RL environment all use these equations::

    dx/dt     = v
    dv/dt     = (T / m) R e3 + g + f_ext / m
    dR/dt     = R hat(Omega)
    dOmega/dt = J^-1 (tau - Omega x J Omega)
    dT_i/dt   = (u_i - T_i) / tau_m          (motor lag; T_i = u_i when tau_m = 0)

with ``[tau; T] = A [T_1..T_4]`` (``Vehicle.allocation_matrix``), ``u`` the commanded motor thrusts
(held constant over a step), ``g = (0, 0, -9.81)`` m/s^2 and ``f_ext`` an optional world-frame force.

A batch of N vehicles is one array ``(N, 22)`` laid out as ``STATE_LAYOUT``: position (m), velocity
(m/s), R row-major (body -> world), body rates (rad/s, body frame), motor thrusts (N). Integrators:
explicit Euler (the paper's) and classical RK4 (the plant default); after every step R is projected
back onto SO(3) by the polar decomposition, which keeps the integrator's order.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

from perchbench.rotations import project_to_so3
from perchbench.vehicle import Vehicle

STATE_LAYOUT = {
    "position_m": slice(0, 3),
    "velocity_mps": slice(3, 6),
    "rotation": slice(6, 15),
    "body_rate_radps": slice(15, 18),
    "motor_thrust_n": slice(18, 22),
}
STATE_SIZE = 22


class Integrator(str, Enum):
    """Time-stepping schemes for :func:`step`."""

    EULER = "euler"
    RK4 = "rk4"


@dataclass
class State:
    """A batch of N vehicle states, views into one ``(N, 22)`` array.

    Attributes (views, writable):
        position_m: (N, 3) world position of the centre of mass.
        velocity_mps: (N, 3) world velocity.
        rotation: (N, 3, 3) body -> world rotation (columns b_x, b_y, b_z).
        body_rate_radps: (N, 3) angular velocity in the body frame.
        motor_thrust_n: (N, 4) thrust each motor produces now.
    """

    array: np.ndarray

    @classmethod
    def make(cls, position_m, velocity_mps, rotation, body_rate_radps=None, motor_thrust_n=None) -> "State":
        """Stack per-quantity arrays (leading axis N) into a state; omitted rates/thrusts are zero."""
        position_m = np.atleast_2d(np.asarray(position_m, dtype=float))
        n = position_m.shape[0]
        arr = np.zeros((n, STATE_SIZE))
        arr[:, 0:3] = position_m
        arr[:, 3:6] = np.atleast_2d(velocity_mps)
        arr[:, 6:15] = np.asarray(rotation, dtype=float).reshape(n, 9)
        if body_rate_radps is not None:
            arr[:, 15:18] = np.atleast_2d(body_rate_radps)
        if motor_thrust_n is not None:
            arr[:, 18:22] = np.atleast_2d(motor_thrust_n)
        return cls(arr)

    @classmethod
    def hover(cls, vehicle: Vehicle, position_m) -> "State":
        """Level hover at the given positions (N, 3), motors at hover thrust."""
        position_m = np.atleast_2d(np.asarray(position_m, dtype=float))
        n = position_m.shape[0]
        return cls.make(position_m, np.zeros((n, 3)), np.broadcast_to(np.eye(3), (n, 3, 3)),
                        motor_thrust_n=np.full((n, 4), vehicle.hover_thrust_n / 4))

    @property
    def n(self) -> int:
        return self.array.shape[0]

    @property
    def position_m(self) -> np.ndarray:
        return self.array[:, 0:3]

    @property
    def velocity_mps(self) -> np.ndarray:
        return self.array[:, 3:6]

    @property
    def rotation(self) -> np.ndarray:
        return self.array[:, 6:15].reshape(-1, 3, 3)

    @property
    def body_rate_radps(self) -> np.ndarray:
        return self.array[:, 15:18]

    @property
    def motor_thrust_n(self) -> np.ndarray:
        return self.array[:, 18:22]

    def copy(self) -> "State":
        return State(self.array.copy())


def wrench(vehicle: Vehicle, motor_thrust_n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Body torques (N, 3) in N m and collective thrust (N,) in N from motor thrusts (N, 4)."""
    w = motor_thrust_n @ vehicle.allocation_matrix.T
    return w[:, :3], w[:, 3]


def derivative(vehicle: Vehicle, x: np.ndarray, command_n: np.ndarray,
               external_force_n: np.ndarray | None = None) -> np.ndarray:
    """Time derivative of the flat state ``x`` (N, 22) under motor commands ``command_n`` (N, 4).

    With an ideal motor (``motor_time_constant_s == 0``) the thrust is the command and the motor
    entries of the derivative are zero (:func:`step` writes the command into the state).
    """
    m = vehicle.mass_kg
    j = vehicle.inertia_kgm2
    j_inv = vehicle.inverse_inertia_kgm2
    tau_m = vehicle.motor_time_constant_s
    thrust_motor = x[:, 18:22] if tau_m > 0 else command_n
    torque, collective = wrench(vehicle, thrust_motor)
    r = x[:, 6:15].reshape(-1, 3, 3)
    omega = x[:, 15:18]

    dx = np.empty_like(x)
    dx[:, 0:3] = x[:, 3:6]
    acc = r[:, :, 2] * (collective / m)[:, None] + vehicle.gravity_vector
    if external_force_n is not None:
        acc = acc + external_force_n / m
    dx[:, 3:6] = acc
    # R hat(w): column k of hat(w) is w x e_k, so (R hat(w)) = [R (w x e1), R (w x e2), R (w x e3)].
    wx, wy, wz = omega[:, 0], omega[:, 1], omega[:, 2]
    r_dot = np.empty_like(r)
    r_dot[:, :, 0] = r[:, :, 1] * wz[:, None] - r[:, :, 2] * wy[:, None]
    r_dot[:, :, 1] = -r[:, :, 0] * wz[:, None] + r[:, :, 2] * wx[:, None]
    r_dot[:, :, 2] = r[:, :, 0] * wy[:, None] - r[:, :, 1] * wx[:, None]
    dx[:, 6:15] = r_dot.reshape(-1, 9)
    jw = omega @ j.T  # Omega x J Omega, written out (np.cross is slow on small batches)
    gyro = np.empty_like(omega)
    gyro[:, 0] = wy * jw[:, 2] - wz * jw[:, 1]
    gyro[:, 1] = wz * jw[:, 0] - wx * jw[:, 2]
    gyro[:, 2] = wx * jw[:, 1] - wy * jw[:, 0]
    dx[:, 15:18] = (torque - gyro) @ j_inv.T
    if tau_m > 0:
        dx[:, 18:22] = (command_n - x[:, 18:22]) / tau_m
    else:
        dx[:, 18:22] = 0.0
    return dx


def step(vehicle: Vehicle, state: State, command_n: np.ndarray, dt_s: float,
         integrator: Integrator | str = Integrator.RK4,
         external_force_n: np.ndarray | None = None) -> State:
    """Advance a batch by one step of ``dt_s`` with the commands held constant; returns a new state.

    Args:
        vehicle: the physical parameters of the integrated model.
        state: N vehicles.
        command_n: (N, 4) commanded motor thrusts (N); clipped to the motor limits by the caller.
        dt_s: step length.
        integrator: ``"euler"`` or ``"rk4"``.
        external_force_n: optional (N, 3) world-frame force held over the step.
    """
    x = state.array
    command_n = np.asarray(command_n, dtype=float)
    integrator = Integrator(integrator)
    f = lambda y: derivative(vehicle, y, command_n, external_force_n)  # noqa: E731
    if integrator is Integrator.EULER:
        x_new = x + dt_s * f(x)
    else:
        k1 = f(x)
        k2 = f(x + 0.5 * dt_s * k1)
        k3 = f(x + 0.5 * dt_s * k2)
        k4 = f(x + dt_s * k3)
        x_new = x + (dt_s / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    x_new[:, 6:15] = project_to_so3(x_new[:, 6:15].reshape(-1, 3, 3)).reshape(-1, 9)
    if vehicle.motor_time_constant_s <= 0:
        x_new[:, 18:22] = command_n
    return State(x_new)


def specific_thrust_acceleration(vehicle: Vehicle, acceleration_mps2: np.ndarray) -> np.ndarray:
    """Thrust vector per unit mass ``a - g`` (..., 3) needed for a world acceleration (..., 3)."""
    return np.asarray(acceleration_mps2) - vehicle.gravity_vector
