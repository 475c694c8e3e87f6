"""Closed-loop replanning: during a flight the planner is called again from the measured state, and its
plan takes over after a simulated planning latency.

Every ``1 / hz`` seconds of flight (``hz`` replans per second; on the tracker's clock, the first one
period after launch), every flight that is still farther than ``stop_distance_m`` from the surface along its normal
(measured), whose plan in effect reaches the surface ``stop_time_s`` or more after ``t`` (or the planner's
own :attr:`~perchbench.planning.Planner.replan_stop_time_s`, if longer: the length of its perch
manoeuvre), and that has no replan under way starts one at the control tick ``t``:

1. the start state, at ``t0 = t + L_0`` (when the plan is expected to take over): with
   ``start = "measured"`` the state the tracker sees at ``t``, carried to ``t0`` along the plan in effect
   (position, velocity and body rates plus the plan's change over ``[t, t0]``, the attitude turned by
   the plan's rotation over it; the motor entries are the thrusts last commanded: the vehicle knows its
   commands, not what its motors produce), so that the tracking error at ``t`` is what the new plan
   corrects; with ``start = "reference"`` the reference of the newest plan at ``t0`` (position,
   velocity, and the plan's attitude, body rates and motor thrusts, else flatness's), so that the new
   plan continues the old one where it takes over;
2. ``planner.replan(start_state, t0, previous)`` (:meth:`perchbench.planning.Planner.replan`), with
   ``previous`` the flight's newest plan; its wall time is measured (plus the retime with ``--retime``);
3. the plan takes over at the first control tick at or after ``t + L``, through
   :meth:`perchbench.tracking.Tracker.switch_plan`, before that tick's command.

The latency ``L`` (``latency``) is ``"period"`` (``1 / hz``, the default), a fixed time in seconds, or
``"measured"`` (that replan's own measured wall time). The first two are deterministic: a flight's
result depends on nothing but its launch, the seed and the settings. ``L_0`` is ``L`` for those two and
the period for ``"measured"``. A replan slower than the period is an overrun (counted under every
latency model). A replan that fails (:class:`~perchbench.errors.PlanFailed`, or any error of the planner)
leaves the flight on the plan it has and counts as a failure. A flight has at most one replan under way:
a replan tick that falls before the last one took over is skipped (with a latency of more than one
period the replans come less often).

Per flight the simulator keeps a :class:`ReplanRecord`: the wall time of every replan, the overruns and
failures, and the flight time at which each new plan took over (the flight logs mark them).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np

from perchbench.config import load_defaults, merge_config
from perchbench.errors import UserInputError
from perchbench.flatness import attitude_and_rates, flat_state
from perchbench.trajectory import ShiftedTrajectory, Trajectory
from perchbench.problem.vehicle import Vehicle

if TYPE_CHECKING:
    from perchbench.problem.launches import Target
    from perchbench.problem.surface_track import SurfacePoses

CONFIG_FILE = Path(__file__).with_name("replanning.toml")
LATENCY_MODES = ("period", "measured")
START_STATES = ("measured", "reference")
MAX_HZ = 1000.0
"""The highest replan rate accepted (Hz); the tracker's rate bounds it further."""
MAX_LATENCY_S = 10.0
"""The longest fixed latency accepted (s)."""


@dataclass(frozen=True)
class ReplanSettings:
    """The ``replan`` settings (defaults in ``replanning.toml``; ``--replan``, ``--replan-latency``,
    ``--set replan.KEY=VALUE``, ``--param replan_hz=...``).

    Attributes:
        hz: replans per second of flight; 0 = none (the launch plan is flown to the end).
        latency: ``"period"``, ``"measured"`` or a time in seconds written as a string (``"0.02"``).
        start: ``"measured"`` or ``"reference"`` (see the module docstring).
        stop_distance_m: no replan starts once the measured distance to the surface along its normal is below this.
        stop_time_s: no replan starts once the plan in effect reaches the surface in less than this (s).
    """

    hz: float = 0.0
    latency: str = "period"
    start: str = "measured"
    stop_distance_m: float = 1.5
    stop_time_s: float = 0.8

    def __post_init__(self) -> None:
        if not (isinstance(self.hz, (int, float)) and 0.0 <= self.hz <= MAX_HZ):
            raise UserInputError(f"replan: 'hz' must be a number in [0, {MAX_HZ:g}] (replans per second; 0: off), "
                                 f"got {self.hz!r:.40}")
        if self.latency not in LATENCY_MODES:
            seconds = _seconds(self.latency)
            if seconds is None or not 0.0 <= seconds <= MAX_LATENCY_S:
                raise UserInputError(f"replan: 'latency' must be period, measured or a time in seconds in "
                                     f"[0, {MAX_LATENCY_S:g}], got {self.latency!r:.40}")
        if self.start not in START_STATES:
            raise UserInputError(f"replan: 'start' must be one of {', '.join(START_STATES)}, got {self.start!r:.40}")
        if not (isinstance(self.stop_distance_m, (int, float)) and 0.0 <= self.stop_distance_m <= 1e3):
            raise UserInputError(f"replan: 'stop_distance_m' must be a number in [0, 1000] (m), "
                                 f"got {self.stop_distance_m!r:.40}")
        if not (isinstance(self.stop_time_s, (int, float)) and 0.0 <= self.stop_time_s <= 1e3):
            raise UserInputError(f"replan: 'stop_time_s' must be a number in [0, 1000] (s), "
                                 f"got {self.stop_time_s!r:.40}")

    @classmethod
    def from_overrides(cls, overrides: dict | None = None) -> "ReplanSettings":
        """The defaults of ``replanning.toml`` updated by ``overrides`` (unknown keys, bad values:
        :class:`UserInputError`)."""
        merged = merge_config(load_defaults(CONFIG_FILE), overrides, "replan")
        merged["latency"] = _canonical_latency(merged["latency"])
        return cls(**merged)

    @property
    def enabled(self) -> bool:
        return self.hz > 0

    @property
    def period_s(self) -> float:
        """The replan period 1 / hz (s); inf when replanning is off."""
        return 1.0 / self.hz if self.hz > 0 else math.inf

    @property
    def deterministic(self) -> bool:
        """False with ``latency = "measured"``: results then depend on the machine's speed."""
        return not (self.enabled and self.latency == "measured")

    def latency_s(self, measured_s: float) -> float:
        """L for a replan that took ``measured_s`` of wall time."""
        if self.latency == "period":
            return self.period_s
        if self.latency == "measured":
            return measured_s
        return float(self.latency)

    def nominal_latency_s(self) -> float:
        """L_0: the latency assumed before the replan runs (the period for ``"measured"``)."""
        return self.period_s if self.latency in LATENCY_MODES else float(self.latency)

    def to_dict(self) -> dict:
        return {**asdict(self), "deterministic": self.deterministic}


def _seconds(text) -> float | None:
    try:
        value = float(text)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def _canonical_latency(value) -> str:
    """``"period"``, ``"measured"`` or seconds as the shortest string that reads back the same."""
    text = str(value).strip()
    seconds = _seconds(text)
    return text if seconds is None else repr(float(seconds))


def parse_latency(text: str) -> str:
    """``--replan-latency`` (period | measured | SECONDS) -> the setting's value; errors in one line."""
    value = _canonical_latency(text)
    ReplanSettings(hz=1.0, latency=value)  # checks it
    return value


@dataclass
class ReplanRecord:
    """The replans of one flight.

    Attributes:
        times_ms: wall time of every replan started (ms), failed ones included.
        overruns: replans slower than the period.
        failures: replans that returned no plan (the flight kept its plan).
        switch_times_s: flight time at which each new plan took over.
        details: the first failure's reason ("" when none failed).
    """

    times_ms: list[float] = field(default_factory=list)
    overruns: int = 0
    failures: int = 0
    switch_times_s: list[float] = field(default_factory=list)
    details: str = ""

    def columns(self) -> dict:
        """The result columns ``replans, replan_ms_median, replan_ms_max, replan_overruns,
        replan_failures``."""
        times = np.asarray(self.times_ms, dtype=float)
        return {"replans": len(times),
                "replan_ms_median": float(np.median(times)) if len(times) else None,
                "replan_ms_max": float(times.max()) if len(times) else None,
                "replan_overruns": self.overruns, "replan_failures": self.failures}


NO_REPLANS = {"replans": 0, "replan_ms_median": None, "replan_ms_max": None, "replan_overruns": 0,
              "replan_failures": 0}
"""The replan columns of a flight without replanning."""

PlanFunction = Callable[[np.ndarray, float, Trajectory], Trajectory]
"""``(start state (22,), t0, previous) -> the new plan`` in its own time (t = 0 at ``t0``)."""


@dataclass
class _Pending:
    effective_s: float
    plan: Trajectory


class Replanner:
    """The replans of a batch of N flights (driven by :func:`perchbench.simulation.fly`).

    Args:
        settings: the ``replan`` settings (``settings.enabled`` must be true).
        plan_function: makes one replan (:data:`PlanFunction`).
        vehicle: the nominal vehicle (flatness of the ``"reference"`` start state).
        target: the perch target (its surface's signed distance decides the stop distance).
        clock: wall-clock function for the replan times (seconds); ``time.perf_counter`` by default.
        planner_stop_time_s: the planner's own stop time
            (:attr:`perchbench.planning.Planner.replan_stop_time_s`); the larger of it and
            ``settings.stop_time_s`` applies.
    """

    def __init__(self, settings: ReplanSettings, plan_function: PlanFunction, vehicle: Vehicle, target: Target,
                 clock: Callable[[], float] = time.perf_counter, planner_stop_time_s: float = 0.0):
        if not settings.enabled:
            raise ValueError("Replanner needs replan.hz > 0")
        self.settings = settings
        self.stop_time_s = max(settings.stop_time_s, float(planner_stop_time_s))
        """The stop time in effect: ``settings.stop_time_s`` or the planner's own, the larger."""
        self.plan_function = plan_function
        self.vehicle = vehicle
        self.target = target
        self.clock = clock

    def reset(self, trajectories: list[Trajectory], control_dt_s: float, relative_to_surface: bool = False) -> None:
        """Start N flights on ``trajectories`` (their launch plans, flight time = plan time). With
        ``relative_to_surface`` the trackers fly each plan relative to the surface as seen
        (:class:`perchbench.moving_frame.PlanFrames`), so a replan on a moving or measured surface
        starts from the state relative to the surface and continues the plan in effect as flown there."""
        n = len(trajectories)
        self.relative_to_surface = bool(relative_to_surface)
        self.dt = float(control_dt_s)
        self.every = max(1, int(round(self.settings.period_s / self.dt)))
        """Control ticks between replan ticks."""
        self.newest: list[Trajectory] = [ShiftedTrajectory(tr, 0.0) for tr in trajectories]
        self.pending: list[_Pending | None] = [None] * n
        self.records = [ReplanRecord() for _ in range(n)]

    def _tick_of(self, t_s: float) -> int:
        """The first control tick at or after ``t_s``."""
        return int(math.ceil(t_s / self.dt - 1e-9))

    def update(self, tick: int, measured: np.ndarray, active: np.ndarray,
               surface: "SurfacePoses | None" = None) -> list[tuple[int, Trajectory]]:
        """At control tick ``tick``: the plans that take over now, as (flight, plan in flight time), after
        starting the replans due from the measured states (N, 22; motor entries: the thrusts last
        commanded). On a moving surface ``surface`` is its measured poses at the tick: the stop distance
        is to the moving plane, and each replan is made in the frame of the surface's prediction from
        that measurement (:mod:`perchbench.moving_frame`). A plan due at this tick takes over
        before the next replan starts, so with ``latency = "period"`` each replan tick switches to the
        plan started one period before and starts the next."""
        switched = self._take_over(tick, active)
        if tick > 0 and tick % self.every == 0:
            t = tick * self.dt
            for i in np.flatnonzero(active):
                pose = None if surface is None else surface.row(int(i))
                if self.pending[i] is None and self._may_start(int(i), t, measured[i], pose):
                    self._start(int(i), t, measured[i], pose)
            switched.update(self._take_over(tick, active))  # latencies under one control tick
        return sorted(switched.items())

    def _may_start(self, i: int, t: float, measured: np.ndarray, pose: "SurfacePoses | None" = None) -> bool:
        """Whether flight ``i`` is still far enough from the surface, in distance and in time, to replan."""
        distance = (self.target.distance_m(measured[0:3]) if pose is None
                    else pose.distance_m(measured[None, 0:3])[0])
        far = float(distance) >= self.settings.stop_distance_m
        return far and self.newest[i].duration - t >= self.stop_time_s

    def _take_over(self, tick: int, active: np.ndarray) -> dict[int, Trajectory]:
        out = {}
        for i in np.flatnonzero(active):
            p = self.pending[i]
            if p is not None and self._tick_of(p.effective_s) <= tick:
                self.pending[i] = None
                self.records[i].switch_times_s.append(tick * self.dt)
                out[int(i)] = p.plan
        return out

    def _start(self, i: int, t: float, measured: np.ndarray, pose: "SurfacePoses | None" = None) -> None:
        settings = self.settings
        previous = self.newest[i]
        t0 = self._tick_of(t + settings.nominal_latency_s()) * self.dt  # on the tick grid, where it takes over
        record = self.records[i]
        frame = None
        if pose is not None:
            from perchbench.moving_frame import MovingFrameTrajectory, PlanningFrame, surface_relative

            frame = PlanningFrame.of_measurement(pose.displacement_m[0], pose.velocity_mps[0], t)
            if self.relative_to_surface:  # the plan in effect as it is flown: relative to the surface seen
                previous = surface_relative(previous)
                measured = frame.state_in_frame(measured, t)
            else:
                previous = frame.from_world(previous)
                measured = frame.state_in_frame(measured, t)
        if settings.start == "reference":
            state = reference_state(self.vehicle, previous, t0)
        else:
            state = predicted_state(self.vehicle, previous, measured, t, t0)
        c0 = self.clock()
        try:
            plan = self.plan_function(state, t0, previous)
            if frame is not None and isinstance(plan, Trajectory):  # the plan's t = 0 is flight time t0
                plan = MovingFrameTrajectory(plan, frame.displacement_m(t0), frame.velocity_mps)
            ok = isinstance(plan, Trajectory) and np.isfinite(plan.duration) and plan.duration > 0
            why = "" if ok else f"replan returned {type(plan).__name__} without a positive duration"
        except Exception as err:  # noqa: BLE001 - a failed replan keeps the plan in effect
            ok, why = False, str(err) or type(err).__name__
        elapsed = self.clock() - c0
        record.times_ms.append(1e3 * elapsed)
        if elapsed > settings.period_s:
            record.overruns += 1
        if not ok:
            record.failures += 1
            record.details = record.details or f"replan at {t:.3f} s failed: {why}"
            return
        shifted = ShiftedTrajectory(plan, t0)
        self.newest[i] = shifted
        self.pending[i] = _Pending(t + settings.latency_s(elapsed), shifted)


def reference_state(vehicle: Vehicle, trajectory: Trajectory, t_s: float) -> np.ndarray:
    """The flat state (22,) the plan ``trajectory`` assumes at ``t_s``: its position and velocity, its own
    attitude and body rates where it has them (else flatness's), and flatness's motor thrusts."""
    s = trajectory.sample(np.array([t_s]))
    fs = flat_state(vehicle, s)
    p, v, r, w = _kinematics(vehicle, s, fs)
    return np.concatenate([p[0], v[0], r[0].reshape(9), w[0], fs.motor_thrust_n[0]])


def predicted_state(vehicle: Vehicle, trajectory: Trajectory, measured: np.ndarray, t_s: float,
                    t0_s: float) -> np.ndarray:
    """The state ``measured`` (22,) at ``t_s`` carried to ``t0_s`` along the plan ``trajectory``: position,
    velocity and body rates plus the plan's change over ``[t_s, t0_s]``, the attitude turned by the plan's
    rotation over it (``R_ref(t0) R_ref(t)^T R``); the motor entries are kept. For ``t0_s = t_s`` this is
    ``measured`` itself."""
    x = np.array(measured, dtype=float)
    if t0_s == t_s:
        return x
    p, v, r, w = reference_kinematics(vehicle, trajectory, np.array([t_s, t0_s]))
    x[0:3] += p[1] - p[0]
    x[3:6] += v[1] - v[0]
    x[6:15] = (r[1] @ r[0].T @ x[6:15].reshape(3, 3)).reshape(9)
    x[15:18] += w[1] - w[0]
    return x


def reference_kinematics(vehicle: Vehicle, trajectory: Trajectory, t_s: np.ndarray):
    """Position (K, 3), velocity (K, 3), attitude (K, 3, 3) and body rates (K, 3) the plan assumes at the
    times ``t_s`` (K,), from one sample of it (the entries of :func:`reference_state`, without the motor
    thrusts and the angular acceleration they need)."""
    return _kinematics(vehicle, trajectory.sample(np.asarray(t_s, dtype=float)))


def _kinematics(vehicle: Vehicle, s, flat=None):
    """Position, velocity, attitude and body rates of the plan sample ``s``: the plan's own attitude and
    body rates where it has them, else flatness's (from ``flat``, a :class:`FlatState` of ``s``, when
    the caller has one)."""
    r, w = s.attitude, s.body_rate_radps
    if r is None or w is None:
        if flat is None:
            flat_r, _, _, flat_w = attitude_and_rates(vehicle, s.acceleration_mps2, s.jerk_mps3, s.yaw_rad,
                                                      s.yaw_rate_radps)
        else:
            flat_r, flat_w = flat.attitude, flat.body_rate_radps
        r = flat_r if r is None else r
        w = flat_w if w is None else w
    return s.position_m, s.velocity_mps, r, w
