"""Contact with the surface: the first crossing of its plane by the centre of mass (the signed distance
``n . (p - p*)`` from > 0 to <= 0), located by linear interpolation between the two plant steps around it
(rotation re-projected onto SO(3), position projected onto the plane)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from perchbench.problem.launches import Target
from perchbench.rotations import project_to_so3
from perchbench.problem.task import interpolate_state, surface_crossing_fraction


@dataclass(frozen=True)
class ContactState:
    """Interpolated state on the surface: time (s), position (3,), velocity (3,), rotation (3, 3), rates (3,)."""

    time_s: float
    position_m: np.ndarray
    velocity_mps: np.ndarray
    rotation: np.ndarray
    body_rate_radps: np.ndarray


def interpolate_crossing(x_before: np.ndarray, x_after: np.ndarray, t_before_s: float, dt_s: float,
                         target: Target | None = None) -> ContactState:
    """State where the segment between two flat states (22,) crosses the plane of ``target``'s surface
    (default: the wall x = 0).

    Requires ``d(x_before) > 0 >= d(x_after)``, ``d`` the signed distance ``n . (p - p*)``.
    """
    target = Target.default() if target is None else target
    d_before, d_after = float(target.distance_m(x_before[0:3])), float(target.distance_m(x_after[0:3]))
    alpha = surface_crossing_fraction(d_before, d_after)
    x = np.empty_like(x_before)
    interpolate_state(x_before, x_after, alpha, x)
    rot = project_to_so3(x[6:15].reshape(3, 3))
    pos = x[0:3] - float(target.distance_m(x[0:3])) * target.normal
    return ContactState(float(t_before_s + alpha * dt_s), pos, x[3:6].copy(), rot, x[15:18].copy())
