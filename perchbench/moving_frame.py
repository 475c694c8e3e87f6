"""Planning to a moving surface in the frame that moves with its prediction.

A planner plans to a fixed target. For a moving surface it plans in the frame that translates with the
surface's constant-velocity prediction (:func:`perchbench.problem.surface_motion.predict`): measured at
flight time ``t_m`` with displacement ``d_m`` and velocity ``w``, the surface is predicted at
``D(t) = d_m + w (t - t_m)``, and a world point ``p`` at time ``t`` is ``p - D(t)`` in the frame, where
the surface sits still at its nominal pose. In that frame the launch (or replan) state is::

    p_F = p - D(t0),      v_F = v - w,      R, Omega, motors unchanged

the planner plans to its fixed target as usual (the arrival time stays free: it is the planner's own
duration), and its plan is carried back to the world by :class:`MovingFrameTrajectory`::

    p(t) = p_F(t) + D(t),  v(t) = v_F(t) + w,  a, jerk, snap, attitude, rates, thrust unchanged

The frame does not rotate and moves at a constant velocity, so it is inertial: gravity and the rigid
body's dynamics are the same in it (the wind's drag is not: it depends on the velocity through the air),
and a plan in the frame is a flight of the world's model, whatever the planner. The ground is the
planner's own (a fixed floor in the frame); the predicted orientation is the surface's nominal one (a
rocking normal is followed by the trackers' stage III, which see the measured surface).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from perchbench.problem.launches import Launch
from perchbench.trajectory import FlatOutput, ShiftedTrajectory, Trajectory

SAME_FRAME_M = 1e-12
"""Frames whose offsets differ by less than this (m, round-off of ``d_m - w t_m``) are the same frame."""


@dataclass(frozen=True)
class PlanningFrame:
    """The frame of a surface prediction: world position = frame position + ``offset_m + velocity_mps t``.

    Attributes:
        offset_m: (3,) the prediction's displacement at flight time 0 (``d_m - w t_m``).
        velocity_mps: (3,) the predicted surface velocity ``w``.
    """

    offset_m: np.ndarray
    velocity_mps: np.ndarray

    @classmethod
    def of_measurement(cls, displacement_m, velocity_mps, t_measured_s: float) -> "PlanningFrame":
        """The frame of the prediction from a measurement at ``t_measured_s`` (displacement and velocity (3,))."""
        w = np.asarray(velocity_mps, dtype=float)
        return cls(np.asarray(displacement_m, dtype=float) - w * float(t_measured_s), w.copy())

    def displacement_m(self, t_s: float) -> np.ndarray:
        """``D(t)`` (3,): the predicted surface displacement at flight time ``t_s``."""
        return self.offset_m + self.velocity_mps * float(t_s)

    def state_in_frame(self, x: np.ndarray, t_s: float) -> np.ndarray:
        """A flat world state (22,) at flight time ``t_s`` in the frame (a copy)."""
        out = np.array(x, dtype=float)
        out[0:3] -= self.displacement_m(t_s)
        out[3:6] -= self.velocity_mps
        return out

    def launch_in_frame(self, launch: Launch) -> Launch:
        """The launch (at flight time 0) in the frame."""
        return Launch(launch.index, np.asarray(launch.position_m, dtype=float) - self.offset_m,
                      np.asarray(launch.velocity_mps, dtype=float) - self.velocity_mps,
                      launch.rotation, launch.body_rate_radps)

    def to_world(self, plan: Trajectory) -> "MovingFrameTrajectory":
        """A plan made in the frame, in the world."""
        return MovingFrameTrajectory(plan, self.offset_m, self.velocity_mps)

    def from_world(self, plan: Trajectory) -> Trajectory:
        """A world plan in the frame (a replan's previous plan, as its planner sees it). A plan made in
        this same frame (the prediction unchanged, as on a constant-velocity surface) is handed back as
        the planner made it, so that a planner finds its own plan there (collocation's warm start);
        any other is carried over."""
        inner, start = (plan.plan, plan.start_s) if isinstance(plan, ShiftedTrajectory) else (plan, None)
        if isinstance(inner, MovingFrameTrajectory) and np.array_equal(inner.velocity_mps, self.velocity_mps):
            own_offset = inner.offset_m - self.velocity_mps * (start or 0.0)  # the plan's frame, at flight time 0
            if np.allclose(own_offset, self.offset_m, rtol=0.0, atol=SAME_FRAME_M):
                return inner.plan if start is None else ShiftedTrajectory(inner.plan, start)
        return MovingFrameTrajectory(plan, 0.0 - self.offset_m, 0.0 - self.velocity_mps)


class MovingFrameTrajectory(Trajectory):
    """A plan made in a :class:`PlanningFrame`, in the world: ``p(t) = p_F(t) + offset + w t``,
    ``v(t) = v_F(t) + w``, every other flat output unchanged (module docstring); in flight time, as its
    ``plan`` is.

    Attributes:
        plan: the plan in the frame; offset_m, velocity_mps: (3,) the frame's.
    """

    def __init__(self, plan: Trajectory, offset_m, velocity_mps):
        self.plan = plan
        self.offset_m = np.asarray(offset_m, dtype=float).copy()
        self.velocity_mps = np.asarray(velocity_mps, dtype=float).copy()
        aim = plan.aim_point_m
        self.aim_point_m = None if aim is None else np.asarray(aim, dtype=float) + self.offset_m \
            + self.velocity_mps * plan.duration

    @property
    def duration(self) -> float:
        return self.plan.duration

    def _sample_inside(self, t: np.ndarray) -> FlatOutput:
        return self.sample(t)

    def sample(self, t) -> FlatOutput:
        scalar = np.ndim(t) == 0
        t = np.atleast_1d(np.asarray(t, dtype=float))
        out = self.plan.sample(t)
        out = replace(out, position_m=out.position_m + self.offset_m + t[:, None] * self.velocity_mps,
                      velocity_mps=out.velocity_mps + self.velocity_mps)
        return out.at(0) if scalar else out


def surface_relative(plan: Trajectory) -> Trajectory:
    """A plan as it is flown relative to the surface: a plan made in a frame (or a replan of one, in
    flight time) is the planner's own plan, whose coordinates are the surface's at its nominal pose
    (the frame only says where that pose was predicted to be); any other plan is returned as it is."""
    inner, start = (plan.plan, plan.start_s) if isinstance(plan, ShiftedTrajectory) else (plan, None)
    if isinstance(inner, MovingFrameTrajectory):
        return inner.plan if start is None else ShiftedTrajectory(inner.plan, start)
    return plan


class PlanFrames:
    """The frames a batch of flights is tracked in, and the measured state carried into them by the
    surface as seen, so that a tracker flies each plan relative to the surface.

    Flight ``i`` is tracked in the frame of its launch plan (:class:`MovingFrameTrajectory`), which
    places the surface at ``D(t) = D_0 + w t``. Where the surface seen at ``t`` (displacement ``d_s``,
    velocity ``w_s``) departs from that prediction by ``delta = d_s - D(t)``, ``delta' = w_s - w``, the
    tracker is handed the vehicle at ``p - delta``, ``v - delta'`` and the surface at ``D(t)`` with the
    seen orientation: the vehicle's position relative to the surface (and so its distance to the plane)
    is the same, and the plan's reference ``p_F(t) + D(t)`` is flown as ``p_F(t) + d_s(t)``, relative to
    the surface as it is seen. That frame accelerates with the surface (``delta'' = d_s''``, the
    prediction's own acceleration being 0): the poses handed over carry ``d_s''``, which the staged
    trackers add to the plan's acceleration as a feed-forward (``feedforward = False``: the poses carry
    none, and the trackers' feedback alone follows the frame). A replan, made in the frame of its own
    measurement, is handed to the tracker in the launch frame (:meth:`in_frame`): its plan relative to
    the surface continues the one before it, so the switch is no jump of the reference. On a surface
    that moves as predicted (a constant velocity, exactly seen) ``delta`` is 0 and the plans are the
    planners' own.
    """

    def __init__(self, trajectories, feedforward: bool = True):
        n = len(trajectories)
        self.feedforward = feedforward
        self.offset_m = np.zeros((n, 3))
        self.velocity_mps = np.zeros((n, 3))
        for i, plan in enumerate(trajectories):
            inner = plan.plan if isinstance(plan, ShiftedTrajectory) else plan
            if isinstance(inner, MovingFrameTrajectory):
                self.offset_m[i] = inner.offset_m
                self.velocity_mps[i] = inner.velocity_mps

    def in_frame(self, i: int, plan: Trajectory) -> Trajectory:
        """Flight ``i``'s plan ``plan`` (a replan in flight time) in the flight's tracking frame."""
        return MovingFrameTrajectory(surface_relative(plan), self.offset_m[i], self.velocity_mps[i])

    def carry(self, measured, seen, t_s: float):
        """The measured states (a :class:`~perchbench.model.state.State` of N flights) and the seen
        surface (:class:`~perchbench.problem.surface_track.SurfacePoses`) carried into the flights'
        tracking frames at flight time ``t_s``: (states, poses)."""
        from perchbench.problem.surface_track import SurfacePoses

        predicted = self.offset_m + self.velocity_mps * float(t_s)
        delta = seen.displacement_m - predicted
        delta_v = seen.velocity_mps - self.velocity_mps
        acceleration = seen.acceleration_mps2 if self.feedforward else None
        if not (np.any(delta) or np.any(delta_v)):
            return measured, replace(seen, acceleration_mps2=acceleration)
        out = measured.copy()
        out.array[:, 0:3] -= delta
        out.array[:, 3:6] -= delta_v
        return out, SurfacePoses(seen.point_m - delta, seen.frame, predicted, self.velocity_mps.copy(), acceleration)
