"""Template planner: copy this file to write your own (it is a complete, working planner).

``QuinticPlanner`` joins the launch state to the perch state with one quintic polynomial per axis of a
fixed duration. It is the simplest planner that meets the perching boundary conditions:

* start: launch position p0 and velocity v0, acceleration a0 = g (R0 e3) - g e_z (hover thrust along the
  launch attitude's thrust axis);
* end: perch point p*, velocity ``-v_n n`` into the surface and acceleration ``a_h n - g e_z``, i.e. the
  thrust along the surface's outward normal ``n = target.normal`` (on the wall: (v_n, 0, 0) and
  (-a_h, 0, -g), thrust horizontal, b_z = -x), at the heading of a vehicle facing the surface.

It does not check feasibility or choose its duration; ``minsnap`` does both. To register a copy in your
own package, add to its ``pyproject.toml``::

    [project.entry-points."perchbench.planners"]
    quintic = "mypkg.template:QuinticPlanner"
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perchbench.config import POSITIVE, Range, setting
from perchbench.problem.launches import Launch
from perchbench.planning import PlanFailed, Planner
from perchbench.trajectory import PiecewisePolynomialTrajectory, hermite_matrix


def perch_boundary(vehicle, target, launch: Launch, normal_speed_mps: float, horizontal_decel_mps2: float):
    """Start and end (p, v, a), each (3, 3) with rows p, v, a, for the perching problem."""
    g = vehicle.gravity_mps2
    start = np.stack([launch.position_m, launch.velocity_mps, g * launch.rotation[:, 2] - np.array([0, 0, g])])
    n = target.normal
    end = np.stack([target.point_m, normal_speed_mps * (0.0 - n), horizontal_decel_mps2 * n - np.array([0, 0, g])])
    return start, end


@dataclass(frozen=True)
class QuinticSettings:
    """The settings of ``quintic``: one field per key of ``template.toml`` (which holds the defaults),
    with its type and allowed values."""

    duration_s: float = setting(Range(1e-3, 1e3))
    normal_speed_mps: float = setting(POSITIVE)
    horizontal_decel_mps2: float = setting(POSITIVE)


class QuinticPlanner(Planner):
    """One quintic per axis over ``duration_s`` (parameters in ``template.toml``)."""

    name = "quintic"
    config_file = Path(__file__).with_name("template.toml")
    config_schema = QuinticSettings

    def plan(self, launch: Launch) -> PiecewisePolynomialTrajectory:
        duration = float(self.config["duration_s"])
        if duration <= 0:
            raise PlanFailed(f"duration_s must be positive, got {duration}")
        start, end = perch_boundary(self.vehicle, self.target, launch, self.config["normal_speed_mps"],
                                    self.config["horizontal_decel_mps2"])
        scale = duration ** np.arange(3)[:, None]  # d^k/ds^k = T^k d^k/dt^k
        rhs = np.concatenate([start * scale, end * scale])  # (6, 3): rows p0, v0, a0, p1, v1, a1
        c_s = hermite_matrix(3) @ rhs  # coefficients in s = t / T, (6, 3)
        c_t = (c_s / duration ** np.arange(6)[:, None]).T  # (3, 6), coefficients in seconds
        yaw = np.radians(self.target.surface.yaw_deg)  # facing the surface (0 on the wall)
        return PiecewisePolynomialTrajectory(np.array([0.0, duration]), c_t[None],
                                             None if yaw == 0.0 else np.array([[yaw]]))
