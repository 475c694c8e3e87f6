"""The flat state every backend shares: a batch of N vehicles as one array ``(N, 22)``.

Layout (:data:`STATE_LAYOUT`): position (m), velocity (m/s), R row-major (body -> world), body rates
(rad/s, body frame), motor thrusts (N). :class:`State` gives named views into it.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

STATE_LAYOUT = {
    "position_m": slice(0, 3),
    "velocity_mps": slice(3, 6),
    "rotation": slice(6, 15),
    "body_rate_radps": slice(15, 18),
    "motor_thrust_n": slice(18, 22),
}
STATE_SIZE = 22


class Integrator(str, Enum):
    """Time-stepping schemes: explicit Euler (the paper's) and classical RK4 (the plant default)."""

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
    def hover(cls, vehicle, position_m) -> "State":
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
