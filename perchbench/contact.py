"""Contact with the wall: the first crossing of the plane ``x = x*`` by the centre of mass, located by
linear interpolation between the two plant steps around it (rotation re-projected onto SO(3))."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from perchbench.rotations import project_to_so3
from perchbench.task import crossing_fraction, interpolate_state


@dataclass(frozen=True)
class ContactState:
    """Interpolated state at the wall: time (s), position (3,), velocity (3,), rotation (3, 3), rates (3,)."""

    time_s: float
    position_m: np.ndarray
    velocity_mps: np.ndarray
    rotation: np.ndarray
    body_rate_radps: np.ndarray


def interpolate_crossing(x_before: np.ndarray, x_after: np.ndarray, t_before_s: float, dt_s: float,
                         wall_x_m: float = 0.0) -> ContactState:
    """State where the segment between two flat states (22,) crosses ``x = wall_x_m``.

    Requires ``x_before[0] < wall_x_m <= x_after[0]``.
    """
    alpha = crossing_fraction(x_before[0], x_after[0], wall_x_m)
    x = np.empty_like(x_before)
    interpolate_state(x_before, x_after, alpha, x)
    rot = project_to_so3(x[6:15].reshape(3, 3))
    pos = x[0:3].copy()
    pos[0] = wall_x_m
    return ContactState(float(t_before_s + alpha * dt_s), pos, x[3:6].copy(), rot, x[15:18].copy())
