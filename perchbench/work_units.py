"""One unit of benchmark work: a planner and a chunk of launches, flown on every (tracker, scenario).

    run_task(task):
        planner.setup() once per process (build time, :class:`PlannerCache`),
        plan(launch) per launch (planning time, :func:`plan_launches`),
        [retime: the plan re-parameterised for the flown vehicle (retime time)], feasibility check,
        then per (tracker, scenario): fly the planned launches [replanning during the flights, with the
        scenario's ``replan`` settings] -> flight metrics -> result rows

A planner that raises on a launch gives a ``plan_failed`` row with the reason in ``detail``. A task
needs nothing but its own fields, so it runs the same in this process, a worker process or on a Ray
node; the rows and recorded flights come back in a :class:`TaskResult` for the main process to write.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from perchbench.errors import PlanFailed
from perchbench.feasibility import check_feasibility
from perchbench.problem.launches import Launch, Target
from perchbench.metrics import SuccessCriteria, flight_metrics
from perchbench.moving_frame import PlanningFrame
from perchbench.reference import SharedReferences
from perchbench.registry import planner_class, tracker_class
from perchbench.replanning import Replanner, ReplanSettings
from perchbench.results import flight_filename
from perchbench.retime import RetimeConfig, retime_toppra
from perchbench.retime import prepare as prepare_retime
from perchbench.problem.scenario import Scenario
from perchbench.problem.surface_sensing import launch_estimate
from perchbench.problem.surface_track import SurfaceTrack
from perchbench.simulation import FlightLog, SimulationConfig, fly
from perchbench.trajectory import Trajectory
from perchbench.problem.vehicle import Vehicle

FIGURE_LAUNCHES = 4
"""The first launches of every combination are always flown with a trace (for the report figures)."""


@dataclass
class PlanRecord:
    """The outcome of planning one launch: the plan (None when planning failed, ``detail`` says why),
    its timings and the feasibility check's verdict."""

    launch: Launch
    trajectory: Trajectory | None
    plan_time_ms: float
    detail: str
    feasible: bool | None
    retime_ms: float | None = None
    plan_cpu_ms: float | None = None


@dataclass(frozen=True)
class Task:
    """One unit of work: plan ``launches`` with ``planner`` and fly them on every (tracker, scenario)."""

    planner: str
    launches: tuple[Launch, ...]
    combos: tuple[tuple[str, int], ...]  # (tracker name, scenario index)
    vehicle: Vehicle
    target: Target
    scenarios: tuple[Scenario, ...]
    overrides: dict
    sim_config: SimulationConfig
    criteria: SuccessCriteria
    seed: int
    feasibility_margin: float
    save_flights: bool
    retime: RetimeConfig | None = None
    tracker_overrides: tuple[tuple[int, dict], ...] = ()  # (scenario index, overrides) where they differ
    replan: tuple[ReplanSettings, ...] = ()  # per scenario index (empty: no replanning)

    def overrides_for(self, scenario_index: int) -> dict:
        """The overrides the trackers get on scenario ``scenario_index``."""
        return dict(self.tracker_overrides).get(scenario_index, self.overrides)


@dataclass
class TaskResult:
    """The rows of a task and its recorded flights (file name, log); the main process writes both, so
    workers need no access to the results folder (a remote Ray cluster has none)."""

    rows: list[dict]
    build_time_ms: float | None
    flights: list[tuple[str, FlightLog]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


class PlannerCache:
    """Planners set up in this process, keyed by name, parameters, vehicle and target (a worker builds each
    once)."""

    def __init__(self):
        self._planners: dict = {}

    def get(self, task: Task):
        """(the set-up planner of ``task``, its build time in ms, or None when it was built before)."""
        key = (task.planner, repr(sorted(task.overrides.get(task.planner, {}).items())), task.vehicle,
               task.target.surface, tuple(task.target.point_m), task.target.floor_z_m)
        if key not in self._planners:
            planner = planner_class(task.planner)(task.vehicle, task.target, task.overrides.get(task.planner))
            t0 = time.perf_counter()
            planner.setup()
            self._planners[key] = (planner, 1e3 * (time.perf_counter() - t0))
            return self._planners[key][0], self._planners[key][1]
        return self._planners[key][0], None


_PROCESS_CACHE = PlannerCache()  # one per process: what lets a worker set a planner up only once


# ----------------------------------------------------------------------------------- planning
def plan_launches(planner, launches, vehicle: Vehicle, margin: float,
                  retime: RetimeConfig | None = None, target: Target | None = None, seed: int = 0,
                  scenario: Scenario | None = None) -> list[PlanRecord]:
    """Plan each launch, timing the planner call alone (wall and process CPU time); failures become
    records without a plan. With
    ``retime``, each plan is then re-parameterised for ``vehicle`` (:func:`perchbench.retime.retime_toppra`,
    timed apart as ``retime_ms``) and the feasibility check is of the retimed plan. On a moving surface
    (``target``'s, with the run's ``seed``), or one that ``scenario`` measures with error, each launch is
    planned in the frame of the surface's prediction from its state at launch as measured
    (:func:`planning_frames`)."""
    frames = (planning_frames(target, [la.index for la in launches], seed, scenario)
              if target is not None and surface_is_estimated(target, scenario) else [None] * len(launches))
    return [_plan_one(planner, launch, vehicle, margin, retime, frame) for launch, frame in zip(launches, frames)]


def surface_is_estimated(target: Target, scenario: Scenario | None) -> bool:
    """Whether the planners and trackers of ``scenario`` see ``target``'s surface through a prediction
    (it moves, or the scenario measures it with error) rather than as the fixed plane it is."""
    return target.surface.moves or (scenario is not None and scenario.senses_surface_with_error)


def planning_frames(target: Target, launch_indices, seed: int,
                    scenario: Scenario | None = None) -> list[PlanningFrame]:
    """The frames the launches of ``launch_indices`` of a run of ``seed`` are planned in: the prediction
    of ``target``'s surface from its state at t = 0, exactly as it is or, where ``scenario`` measures the
    surface with error, as measured (:mod:`perchbench.moving_frame`,
    :mod:`perchbench.problem.surface_sensing`)."""
    track = SurfaceTrack.of_launches(target.surface, target.point_m, launch_indices, seed)
    if scenario is not None and scenario.senses_surface_with_error:
        poses = launch_estimate(track, scenario, launch_indices, seed)
    else:
        poses = track.at(0.0)
    return [PlanningFrame.of_measurement(poses.displacement_m[i], poses.velocity_mps[i], 0.0)
            for i in range(len(launch_indices))]


def _plan_one(planner, launch: Launch, vehicle: Vehicle, margin: float, retime: RetimeConfig | None,
              frame: PlanningFrame | None = None) -> PlanRecord:
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        traj = planner.plan(launch) if frame is None else frame.to_world(planner.plan(frame.launch_in_frame(launch)))
        plan_ms = 1e3 * (time.perf_counter() - t0)
        cpu_ms = 1e3 * (time.process_time() - c0)
        _check_is_a_plan(traj)
    except Exception as err:  # a broken plug-in must not end the run
        failed_ms, failed_cpu_ms = 1e3 * (time.perf_counter() - t0), 1e3 * (time.process_time() - c0)
        detail = str(err) if isinstance(err, PlanFailed) else f"planner error: {type(err).__name__}: {err}"
        return PlanRecord(launch, None, failed_ms, detail, None, plan_cpu_ms=failed_cpu_ms)
    retime_ms = None
    if retime is not None:
        traj, retime_ms, failure = _retime_plan(traj, vehicle, retime)
        if traj is None:
            return PlanRecord(launch, None, plan_ms, failure, None, retime_ms, cpu_ms)
    report = check_feasibility(traj, vehicle, margin)
    return PlanRecord(launch, traj, plan_ms, "" if report.feasible else report.detail, report.feasible,
                      retime_ms, cpu_ms)


def replan_function(planner, vehicle: Vehicle, retime: RetimeConfig | None):
    """The function a :class:`~perchbench.replanning.Replanner` calls for one replan: ``planner.replan``,
    checked like a launch plan and, with ``retime``, re-parameterised for ``vehicle`` (its time counts)."""

    def make(state, t0_s, previous):
        traj = planner.replan(state, t0_s, previous)
        _check_is_a_plan(traj)
        if retime is not None:
            traj, _, failure = _retime_plan(traj, vehicle, retime)
            if traj is None:
                raise PlanFailed(failure)
        return traj

    return make


def _check_is_a_plan(traj) -> None:
    """Raise :class:`PlanFailed` unless ``traj`` is a Trajectory of positive, finite duration."""
    if not isinstance(traj, Trajectory):
        raise PlanFailed(f"planner returned {type(traj).__name__}, not a Trajectory")
    if not np.isfinite(traj.duration) or traj.duration <= 0:
        raise PlanFailed(f"plan duration {traj.duration} s is not positive")


def _retime_plan(traj: Trajectory, vehicle: Vehicle,
                 retime: RetimeConfig) -> tuple[Trajectory | None, float, str]:
    """(the retimed plan or None, the retime time in ms, why it failed or "")."""
    t1 = time.perf_counter()
    try:
        retimed = retime_toppra(traj, vehicle, retime)
    except Exception as err:  # noqa: BLE001 - a numerical failure must not end the run
        elapsed = 1e3 * (time.perf_counter() - t1)
        return None, elapsed, str(err) if isinstance(err, PlanFailed) else f"retime error: {type(err).__name__}: {err}"
    return retimed, 1e3 * (time.perf_counter() - t1), ""


# ----------------------------------------------------------------------------------- rows
def base_row(planner: str, tracker: str, scenario: str, seed: int, rec: PlanRecord, target: Target) -> dict:
    """The columns of a result row that come from the surface, the launch and its plan (the flight adds
    the rest)."""
    la = rec.launch
    return {
        "surface": target.surface.name, "incline_deg": float(target.surface.incline_deg),
        "planner": planner, "tracker": tracker, "scenario": scenario, "seed": seed,
        "launch": la.index, "detail": rec.detail, "plan_time_ms": rec.plan_time_ms,
        "plan_cpu_ms": rec.plan_cpu_ms, "retime_ms": rec.retime_ms,
        "feasible": rec.feasible,
        "x0": la.position_m[0], "y0": la.position_m[1], "z0": la.position_m[2],
        "vx0": la.velocity_mps[0], "vy0": la.velocity_mps[1], "vz0": la.velocity_mps[2],
        "plan_duration_s": None if rec.trajectory is None else rec.trajectory.duration,
    }


# ----------------------------------------------------------------------------------- a task
def run_task(task: Task, cache: PlannerCache | None = None) -> TaskResult:
    """Plan and fly one task; returns its rows (in any order), its recorded flights and the warnings it
    raised (the main process shows each once per run, wherever the task ran)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = _run_task(task, cache)
    result.warnings = list(dict.fromkeys(f"{w.category.__name__}: {w.message}" for w in caught))
    return result


def _run_task(task: Task, cache: PlannerCache | None) -> TaskResult:
    planner, build_ms = (cache or _PROCESS_CACHE).get(task)
    if task.retime is not None:
        prepare_retime()  # toppra's import is set-up, not retime time
    plans: dict[int | None, list[PlanRecord]] = {}  # None: the plans of the scenarios that see the surface exactly
    result = TaskResult([], build_ms)
    shared = SharedReferences()  # the plans' references, tabulated once for every (tracker, scenario)
    for tracker_name, scenario_index in task.combos:
        scenario = task.scenarios[scenario_index]
        key = scenario_index if scenario.senses_surface_with_error else None  # its own measurement: its own plans
        if key not in plans:
            plans[key] = plan_launches(planner, task.launches, task.vehicle, task.feasibility_margin, task.retime,
                                       task.target, task.seed, scenario if key is not None else None)
        rows, flights = _fly_plans(task, tracker_name, scenario, scenario_index, plans[key], planner,
                                   shared if key is None else None)
        result.rows += rows
        result.flights += flights
    return result


def _fly_plans(task: Task, tracker_name: str, scenario: Scenario, scenario_index: int,
               plans: list[PlanRecord], planner,
               shared: SharedReferences | None = None) -> tuple[list[dict], list[tuple[str, FlightLog]]]:
    """The rows of one (tracker, scenario): a ``plan_failed`` row per failed plan, then a row per flight
    of the others; and the flights recorded (every one with ``save_flights``, else the figure launches).
    With ``replan.hz > 0`` on this scenario, ``planner`` replans during the flights."""
    rows = [{**base_row(task.planner, tracker_name, scenario.name, task.seed, r, task.target), "success": False,
             "reason": "plan_failed"} for r in plans if r.trajectory is None]
    planned = [r for r in plans if r.trajectory is not None]
    if not planned:
        return rows, []
    overrides = task.overrides_for(scenario_index)
    tracker = tracker_class(tracker_name)(task.vehicle, task.target, overrides.get(tracker_name))
    record = [i for i, r in enumerate(planned) if task.save_flights or r.launch.index < FIGURE_LAUNCHES]
    settings = task.replan[scenario_index] if task.replan else None
    replanner = (Replanner(settings, replan_function(planner, task.vehicle, task.retime), task.vehicle,
                           task.target, planner_stop_time_s=planner.replan_stop_time_s)
                 if settings is not None and settings.enabled else None)
    flown = fly(tracker, scenario.plant_vehicle(task.vehicle), scenario, task.target,
                [r.trajectory for r in planned], [r.launch for r in planned], task.sim_config, record=record,
                seed=task.seed, replanner=replanner, shared=shared)
    flights = []
    for rec, res in zip(planned, flown):
        row = {**base_row(task.planner, tracker_name, scenario.name, task.seed, rec, task.target),
               **flight_metrics(res, task.target, task.criteria)}
        if res.replans is not None and res.replans.details and not row["detail"]:
            row["detail"] = res.replans.details
        rows.append(row)
        if res.log is not None:
            flights.append((flight_filename(task.planner, tracker_name, scenario.name, rec.launch.index), res.log))
    return rows, flights
