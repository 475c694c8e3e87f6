"""The benchmark harness: every planner x tracker x scenario on the same seeded launches.

    launches = launch_set.generate(n, seed)
    task = (planner, a chunk of launches):
        planner.setup() once per process (build time), plan(launch) per launch (planning time),
        [--retime toppra: the plan re-parameterised for the flown vehicle (retime time)],
        feasibility check, then fly the chunk with every tracker x scenario -> metrics -> rows

Everything the run needs is resolved and validated before anything is computed (a bad name or file
fails at once). A planner that raises on a launch gives a ``plan_failed`` row with the reason in
``detail``. Tasks run in this process (``workers = 1``) or in worker processes; rows are appended to
``results.csv`` as each task finishes, and at the end the file is rewritten in the canonical order
(planner, tracker, scenario, launch), so any number of workers gives the same file. A flight does not
depend on which other flights share its batch (noise and gusts are seeded per flight), so the results
do not depend on the chunking either.

Resuming (``resume=DIR``): the settings come from ``DIR/config.json``; every row already in
``DIR/results.csv`` is checked (:func:`perchbench.results_schema.read_results`: types, ranges, the run's
names, seed and launch states, a complete last line) and kept, and only the missing (planner, tracker,
scenario, launch) rows are computed, plus those whose flight file should exist and does not. A file
that fails the check is refused with its line number; nothing is dropped.

Faults (a full disk, a lost permission, a worker process that dies, an error in a plug-in) end the run
with :class:`~perchbench.errors.RunFault` after every row computed so far is committed; ``results.csv``
is only ever replaced atomically (:func:`perchbench.results.write_atomic`). Worker processes exit when
the main process dies, however it dies.
"""

from __future__ import annotations

import ctypes
import errno
import math
import os
import platform
import signal
import socket
import subprocess
import sys
import threading
import time
import warnings
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np
from tqdm import tqdm

from perchbench.config import merge_config
from perchbench.errors import PlanFailed, RunFault, UserInputError
from perchbench.feasibility import check_feasibility
from perchbench.launches import MAX_LAUNCHES, Launch, Target, load_launch_set
from perchbench.metrics import SuccessCriteria, flight_metrics
from perchbench.registry import planner_class, tracker_class
from perchbench.retime import RetimeConfig, check_method, retime_toppra
from perchbench.retime import prepare as prepare_retime
from perchbench.results import ResultsWriter, check_output_folder, flight_filename, write_flight, write_json
from perchbench.results_schema import ResultsFileError, RowExpectations, read_config, read_results
from perchbench.scenario import Scenario, load_scenario, scenario_from_dict
from perchbench.simulation import FlightLog, SimulationConfig, fly
from perchbench.timing import THREAD_VARIABLES, limit_threads, load_average, machine_info, thread_limits
from perchbench.trajectory import Trajectory
from perchbench.vehicle import Vehicle, load_vehicle

FIGURE_LAUNCHES = 4
"""The first launches of every combination are always flown with a trace (for the report figures)."""

SPEC_KEYS = ("planners", "trackers", "scenarios", "n", "seed", "launches", "vehicle", "save_flights",
             "overrides", "feasibility_margin", "retime", "point_overrides")
"""The settings that define a run's results (stored in config.json, checked on resume)."""

FEASIBILITY_MARGIN = 0.05
"""Default margin of the feasibility check of every plan (``perchbench.feasibility``)."""

SPEC_DEFAULTS = {"retime": "none", "point_overrides": {}}
"""Values of settings that older config.json files do not store (their runs had them at this value)."""


@dataclass
class RunSpec:
    """Everything that defines a run (the CLI builds one from its flags).

    ``scenarios`` holds preset names, TOML paths or :class:`Scenario` objects (sweeps build those).
    ``retime``: ``none`` or ``toppra`` (every plan re-parameterised for the flown vehicle, perchbench.retime).
    ``threads_per_worker``: the BLAS / OpenMP / numba threads of each worker, for planning timings that do
    not depend on ``workers`` (:mod:`perchbench.timing`).
    ``point_overrides``: per scenario name, planner / tracker settings that apply on that scenario only
    (``{scenario: {scope: {key: value}}}``, on top of ``overrides``; sweeps over settings build these).
    """

    planners: list[str]
    trackers: list[str] = field(default_factory=lambda: ["pd-geometric"])
    scenarios: list = field(default_factory=lambda: ["nominal"])
    n: int = 50
    seed: int = 0
    launches: str = "paper"
    vehicle: str = "default"
    out: Path | None = None
    save_flights: bool = False
    force: bool = False
    overrides: dict[str, dict] = field(default_factory=dict)
    batch_size: int = 64
    feasibility_margin: float = FEASIBILITY_MARGIN
    progress: bool = True
    command: str = ""
    skip_incompatible: bool = False
    workers: int = 1
    executor: str = "local"
    ray_address: str | None = None
    resume: bool = False
    extra_config: dict = field(default_factory=dict)
    retime: str = "none"
    point_overrides: dict[str, dict] = field(default_factory=dict)
    threads_per_worker: int = 1


def merge_overrides(base: dict, extra: dict | None) -> dict:
    """``base`` overrides ``{scope: {key: value}}`` with ``extra`` on top (nested tables merge)."""
    out = {scope: dict(table) for scope, table in base.items()}
    for scope, table in (extra or {}).items():
        out[scope] = _merge_tables(out.get(scope, {}), table)
    return out


def _merge_tables(a: dict, b: dict) -> dict:
    out = dict(a)
    for key, value in b.items():
        out[key] = _merge_tables(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


@dataclass
class PlanRecord:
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


def default_out_dir(spec: RunSpec) -> Path:
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    label = spec.planners[0] if len(spec.planners) == 1 else "compare"
    return Path("runs") / f"{stamp}-{label}"


def _versions() -> dict:
    out = {"python": platform.python_version(), "platform": platform.platform()}
    for pkg in ("perchbench", "numpy", "scipy", "osqp", "toppra", "matplotlib"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = None
    return out


def _resolve_scenario(item) -> Scenario:
    if isinstance(item, Scenario):
        return item
    if isinstance(item, dict):
        return scenario_from_dict(item, "stored scenario")
    if not isinstance(item, str):
        raise UserInputError(f"a scenario is a preset name, a TOML file or a table, got {item!r:.40}")
    return load_scenario(item)


# ----------------------------------------------------------------------------------- the work
class _PlannerCache:
    """Planners set up in this process, keyed by name and parameters (a worker builds each once)."""

    def __init__(self):
        self._planners: dict = {}

    def get(self, task: Task):
        key = (task.planner, repr(sorted(task.overrides.get(task.planner, {}).items())), task.vehicle)
        if key not in self._planners:
            planner = planner_class(task.planner)(task.vehicle, task.target, task.overrides.get(task.planner))
            t0 = time.perf_counter()
            planner.setup()
            self._planners[key] = (planner, 1e3 * (time.perf_counter() - t0))
            return self._planners[key][0], self._planners[key][1]
        return self._planners[key][0], None


_PROCESS_CACHE = _PlannerCache()  # one per process: what lets a worker set a planner up only once


def plan_launches(planner, launches, vehicle: Vehicle, margin: float,
                  retime: RetimeConfig | None = None) -> list[PlanRecord]:
    """Plan each launch, timing the planner call alone (wall and process CPU time); failures become
    records without a plan. With
    ``retime``, each plan is then re-parameterised for ``vehicle`` (:func:`perchbench.retime.retime_toppra`,
    timed apart as ``retime_ms``) and the feasibility check is of the retimed plan."""
    records = []
    for launch in launches:
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            traj = planner.plan(launch)
            elapsed = 1e3 * (time.perf_counter() - t0)
            cpu_ms = 1e3 * (time.process_time() - c0)
            if not isinstance(traj, Trajectory):
                raise PlanFailed(f"planner returned {type(traj).__name__}, not a Trajectory")
            if not np.isfinite(traj.duration) or traj.duration <= 0:
                raise PlanFailed(f"plan duration {traj.duration} s is not positive")
        except PlanFailed as err:
            records.append(PlanRecord(launch, None, 1e3 * (time.perf_counter() - t0), str(err), None,
                                      plan_cpu_ms=1e3 * (time.process_time() - c0)))
            continue
        except Exception as err:  # a broken plug-in must not end the run
            records.append(PlanRecord(launch, None, 1e3 * (time.perf_counter() - t0),
                                      f"planner error: {type(err).__name__}: {err}", None,
                                      plan_cpu_ms=1e3 * (time.process_time() - c0)))
            continue
        retime_ms = None
        if retime is not None:
            t1 = time.perf_counter()
            try:
                traj = retime_toppra(traj, vehicle, retime)
            except PlanFailed as err:
                records.append(PlanRecord(launch, None, elapsed, str(err), None, 1e3 * (time.perf_counter() - t1),
                                          cpu_ms))
                continue
            except Exception as err:  # noqa: BLE001 - a numerical failure must not end the run
                records.append(PlanRecord(launch, None, elapsed, f"retime error: {type(err).__name__}: {err}", None,
                                          1e3 * (time.perf_counter() - t1), cpu_ms))
                continue
            retime_ms = 1e3 * (time.perf_counter() - t1)
        report = check_feasibility(traj, vehicle, margin)
        records.append(PlanRecord(launch, traj, elapsed, "" if report.feasible else report.detail,
                                  report.feasible, retime_ms, cpu_ms))
    return records


def base_row(planner: str, tracker: str, scenario: str, seed: int, rec: PlanRecord) -> dict:
    """The columns of a result row that come from the launch and its plan (the flight adds the rest)."""
    la = rec.launch
    return {
        "planner": planner, "tracker": tracker, "scenario": scenario, "seed": seed,
        "launch": la.index, "detail": rec.detail, "plan_time_ms": rec.plan_time_ms,
        "plan_cpu_ms": rec.plan_cpu_ms, "retime_ms": rec.retime_ms,
        "feasible": rec.feasible,
        "x0": la.position_m[0], "y0": la.position_m[1], "z0": la.position_m[2],
        "vx0": la.velocity_mps[0], "vy0": la.velocity_mps[1], "vz0": la.velocity_mps[2],
        "plan_duration_s": None if rec.trajectory is None else rec.trajectory.duration,
    }


def run_task(task: Task, cache: _PlannerCache | None = None) -> TaskResult:
    """Plan and fly one task; returns its rows (in any order), its recorded flights and the warnings it
    raised (the main process shows each once per run, wherever the task ran)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = _run_task(task, cache)
    result.warnings = list(dict.fromkeys(f"{w.category.__name__}: {w.message}" for w in caught))
    return result


def _run_task(task: Task, cache: _PlannerCache | None) -> TaskResult:
    planner, build_ms = (cache or _PROCESS_CACHE).get(task)
    if task.retime is not None:
        prepare_retime()  # toppra's import is set-up, not retime time
    plans = plan_launches(planner, task.launches, task.vehicle, task.feasibility_margin, task.retime)
    ok = [r for r in plans if r.trajectory is not None]
    rows, flights = [], []
    for t_name, s_index in task.combos:
        scenario = task.scenarios[s_index]
        rows += [{**base_row(task.planner, t_name, scenario.name, task.seed, r), "success": False, "reason": "plan_failed"}
                 for r in plans if r.trajectory is None]
        if not ok:
            continue
        tracker = tracker_class(t_name)(task.vehicle, task.target, task.overrides_for(s_index).get(t_name))
        record = [i for i, r in enumerate(ok) if task.save_flights or r.launch.index < FIGURE_LAUNCHES]
        results = fly(tracker, scenario.plant_vehicle(task.vehicle), scenario, task.target,
                      [r.trajectory for r in ok], [r.launch for r in ok], task.sim_config, record=record,
                      seed=task.seed)
        for rec, res in zip(ok, results):
            rows.append({**base_row(task.planner, t_name, scenario.name, task.seed, rec),
                         **flight_metrics(res, task.target, task.criteria)})
            if res.log is not None:
                flights.append((flight_filename(task.planner, t_name, scenario.name, rec.launch.index), res.log))
    return TaskResult(rows, build_ms, flights)


# ----------------------------------------------------------------------------------- the harness
class Harness:
    """Resolves a :class:`RunSpec` (raising :class:`UserInputError` on bad input) and runs it."""

    def __init__(self, spec: RunSpec):
        self.spec = spec
        if not 1 <= spec.n <= MAX_LAUNCHES:
            raise UserInputError(f"--n must be in [1, {MAX_LAUNCHES}], got {spec.n}")
        if spec.workers < 1:
            raise UserInputError(f"--workers must be >= 1, got {spec.workers}")
        if spec.executor not in EXECUTORS:
            raise UserInputError(f"unknown executor '{spec.executor}'; allowed: {', '.join(EXECUTORS)}")
        if spec.executor == "ray":
            try:
                import ray  # noqa: F401
            except ImportError:
                raise UserInputError("--executor ray needs Ray: pip install 'perchbench[ray]'") from None
            if spec.ray_address:
                check_ray_address(spec.ray_address)
        elif spec.ray_address:
            raise UserInputError("--ray-address needs --executor ray")
        if not spec.planners:
            raise UserInputError("no planner given")
        check_method(spec.retime)
        self.vehicle = load_vehicle(spec.vehicle)
        self.launch_set = load_launch_set(spec.launches)
        self.target = self.launch_set.target
        self.scenarios = [_resolve_scenario(s) for s in spec.scenarios]
        names = [s.name for s in self.scenarios]
        if len(set(names)) != len(names):
            raise UserInputError(f"scenario names must be distinct, got {', '.join(names)}")
        self.planner_classes = {p: planner_class(p) for p in spec.planners}
        self.tracker_classes = {t: tracker_class(t) for t in spec.trackers}
        known = set(spec.planners) | set(spec.trackers) | {"criteria", "simulation"}
        if spec.retime != "none":
            known.add("retime")
        for scope in spec.overrides:
            if scope not in known:
                raise UserInputError(
                    f"--set scope '{scope}' is not in this run; allowed: {', '.join(sorted(known))}"
                )
        components = set(spec.planners) | set(spec.trackers)
        for point, table in spec.point_overrides.items():
            if point not in names:
                raise UserInputError(f"settings given for scenario '{point}', which is not in this run")
            for scope in table:
                if scope not in components:
                    raise UserInputError(f"--param: '{scope}' is not a planner or tracker of this run; "
                                         f"allowed: {', '.join(sorted(components))}")
        self.criteria = SuccessCriteria.from_overrides(spec.overrides.get("criteria"))
        sim_defaults = asdict(SimulationConfig())
        self.sim_config = SimulationConfig(**merge_config(sim_defaults, spec.overrides.get("simulation"),
                                                          "simulation"))
        self.retime_config = (RetimeConfig.from_overrides(spec.overrides.get("retime"))
                              if spec.retime == "toppra" else None)
        # construct every component now so bad parameters fail before any work
        planners = {name: cls(self.vehicle, self.target, spec.overrides.get(name))
                    for name, cls in self.planner_classes.items()}
        self.planner_configs = {name: planner.config for name, planner in planners.items()}
        compiling = any(planner.needs_compiling() for planner in planners.values())
        self.tracker_configs = {}
        for t_name, cls in self.tracker_classes.items():
            self.tracker_configs[t_name] = cls(self.vehicle, self.target, spec.overrides.get(t_name)).config
        for point, table in spec.point_overrides.items():  # every swept value is accepted, before any work
            merged = merge_overrides(spec.overrides, table)
            for scope in table:
                cls = self.planner_classes.get(scope) or self.tracker_classes[scope]
                cls(self.vehicle, self.target, merged.get(scope))
        self.notes: list[str] = ["compiling kernels (first run only)..."] if compiling else []
        """One-line notes for the user (kernels to compile, pairs skipped); the CLI prints them."""
        incompatible = [(p, t, getattr(cls, "requires_planner")) for t, cls in self.tracker_classes.items()
                        for p in spec.planners if getattr(cls, "requires_planner", None) not in (None, p)]
        if incompatible and not spec.skip_incompatible:
            t_name, needed = incompatible[0][1], incompatible[0][2]
            bad = [p for p, t, _ in incompatible if t == t_name]
            raise UserInputError(f"tracker '{t_name}' only works with --planner {needed}, not {', '.join(bad)}")
        if incompatible:
            pairs = ", ".join(f"{p} x {t} ({t} flies only with {needed})" for p, t, needed in incompatible)
            if len(incompatible) == len(spec.planners) * len(spec.trackers):
                raise UserInputError(f"no planner x tracker pair of this run can fly: {pairs}")
            self.notes.append(f"skipping {pairs}")
        self.out = Path(spec.out) if spec.out else default_out_dir(spec)
        if spec.resume:
            if not (self.out / "results.csv").is_file():
                raise UserInputError(f"nothing to resume in {self.out}: no results.csv")
        else:
            check_output_folder(self.out, spec.force)
        self.launches = self.launch_set.generate(spec.n, spec.seed)
        self.build_time_ms: dict[str, float] = {}
        if not 1 <= spec.threads_per_worker <= 1024:
            raise UserInputError(f"threads per worker must be in [1, 1024], got {spec.threads_per_worker}")
        self.timing = {**machine_info(spec.workers, spec.threads_per_worker),
                       "thread_environment": {k: os.environ.get(k) for k in THREAD_VARIABLES}}

    # ------------------------------------------------------------------ config
    def spec_dict(self) -> dict:
        spec = self.spec
        out = {k: getattr(spec, k) for k in SPEC_KEYS}
        out["scenarios"] = [s.to_dict() if isinstance(s, Scenario) else s for s in spec.scenarios]
        return out

    def config_dict(self) -> dict:
        spec = self.spec
        scenarios = {}
        for sc in self.scenarios:
            plant = sc.plant_vehicle(self.vehicle)
            scenarios[sc.name] = {
                **sc.to_dict(),
                "mass_kg": plant.mass_kg,
                "inertia_kgm2": plant.inertia_kgm2.tolist(),
                "gravity_mps2": plant.gravity_vector.tolist(),
                "allocation_matrix": plant.allocation_matrix.tolist(),
                "motor_time_constant_s": plant.motor_time_constant_s,
                "actuation_delay_s": sc.actuation_delay_s,
            }
        return {
            "command": spec.command,
            "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "versions": _versions(),
            "seed": spec.seed,
            "n": spec.n,
            "launch_set": self.launch_set.to_dict(),
            "vehicle": self.vehicle.to_dict(),
            "planners": {name: {"config": cfg, "build_time_ms": self.build_time_ms.get(name)}
                         for name, cfg in self.planner_configs.items()},
            "trackers": {name: {"config": cfg} for name, cfg in self.tracker_configs.items()},
            "scenarios": scenarios,
            "simulation": asdict(self.sim_config),
            "criteria": self.criteria.to_dict(),
            "retime": {"method": spec.retime,
                       "config": None if self.retime_config is None else self.retime_config.to_dict()},
            "feasibility_margin": spec.feasibility_margin,
            "save_flights": spec.save_flights,
            "workers": spec.workers,
            "timing": self.timing,
            "executor": spec.executor,
            "spec": self.spec_dict(),
            **spec.extra_config,
        }

    # ------------------------------------------------------------------ tasks
    def combos(self, planner: str) -> list[tuple[str, int]]:
        out = []
        for t_name, cls in self.tracker_classes.items():
            if getattr(cls, "requires_planner", None) not in (None, planner):
                continue  # compare: a tracker tied to another planner (e.g. policy -> rl)
            out += [(t_name, i) for i in range(len(self.scenarios))]
        return out

    def tasks(self, done: set[tuple]) -> list[Task]:
        """Tasks for every (planner, tracker, scenario, launch) not in ``done``."""
        spec = self.spec
        # a flight batch costs about the same for 1 or 64 launches, so one chunk per worker at most
        chunk = max(1, min(spec.batch_size, math.ceil(spec.n / spec.workers)))
        names = [s.name for s in self.scenarios]
        tasks = []
        for p_name in spec.planners:
            # scenarios whose settings give this planner the same configuration share its plans
            groups: dict[str, list[int]] = {}
            for i, name in enumerate(names):
                own = spec.point_overrides.get(name, {}).get(p_name)
                groups.setdefault(repr(sorted((own or {}).items())), []).append(i)
            for indices in groups.values():
                point = spec.point_overrides.get(names[indices[0]], {})
                planner_overrides = merge_overrides(spec.overrides, {p_name: point[p_name]} if p_name in point else {})
                tracker_overrides = tuple(
                    (i, merge_overrides(spec.overrides, {k: v for k, v in spec.point_overrides[names[i]].items()
                                                         if k != p_name}))
                    for i in indices if names[i] in spec.point_overrides)
                combos = [c for c in self.combos(p_name) if c[1] in indices]
                missing = [la for la in self.launches
                           if any((p_name, t, names[s], la.index) not in done for t, s in combos)]
                for start in range(0, len(missing), chunk):
                    part = missing[start:start + chunk]
                    need = tuple(c for c in combos
                                 if any((p_name, c[0], names[c[1]], la.index) not in done for la in part))
                    tasks.append(Task(
                        planner=p_name, launches=tuple(part), combos=need, vehicle=self.vehicle,
                        target=self.target, scenarios=tuple(self.scenarios), overrides=planner_overrides,
                        sim_config=self.sim_config, criteria=self.criteria, seed=spec.seed,
                        feasibility_margin=spec.feasibility_margin, save_flights=spec.save_flights,
                        retime=self.retime_config,
                        tracker_overrides=tracker_overrides))
        return tasks

    def expected_keys(self) -> list[tuple]:
        names = [s.name for s in self.scenarios]
        keys = []
        for p in self.spec.planners:
            for t, s in self.combos(p):
                keys += [(p, t, names[s], la.index) for la in self.launches]
        return keys

    # ------------------------------------------------------------------ run
    def expectations(self) -> RowExpectations:
        """What every row of this run agrees with (checked on resume)."""
        return RowExpectations(
            planners=frozenset(self.spec.planners), trackers=frozenset(self.spec.trackers),
            scenarios=frozenset(s.name for s in self.scenarios), seed=self.spec.seed, n=self.spec.n,
            launch_states={la.index: (*la.position_m, *la.velocity_mps) for la in self.launches})

    def _flight_expected(self, row: dict) -> bool:
        return row["reason"] != "plan_failed" and (self.spec.save_flights or int(row["launch"]) < FIGURE_LAUNCHES)

    def _prepare_out(self) -> None:
        """Create the results folder; an OSError here is bad input (nothing has been computed)."""
        try:
            self.out.mkdir(parents=True, exist_ok=True)
            (self.out / "flights").mkdir(exist_ok=True)
            if not self.spec.resume:
                for old in (self.out / "flights").glob("*.csv"):
                    old.unlink()
        except OSError as err:
            raise UserInputError(f"cannot create the results folder {self.out}: {err.strerror or err}") from None

    def run(self) -> Path:
        """Run everything that is missing; returns the results folder.

        Raises :class:`UserInputError` when a resumed folder's files fail their check (nothing is
        changed then), and :class:`RunFault` on a fault during the run (every row computed before it
        is in ``results.csv``)."""
        spec = self.spec
        results_path = self.out / "results.csv"
        if spec.resume:
            existing = read_results(results_path, self.expectations())
            previous = read_config(self.out / "config.json")
            self.build_time_ms = {k: v.get("build_time_ms") for k, v in previous.get("planners", {}).items()
                                  if v.get("build_time_ms") is not None}
        else:
            existing = []
        self._prepare_out()
        flights_dir = self.out / "flights"
        try:
            writer = ResultsWriter(results_path, rows=existing)
            write_json(self.out / "config.json", self.config_dict())
        except OSError as err:
            raise RunFault(f"cannot write to {self.out}: {err.strerror or err}; nothing was computed"
                           + ("; results.csv is as it was" if spec.resume else "")) from None
        done = {_key(r) for r in existing if not self._flight_expected(r)
                or (flights_dir / flight_filename(r["planner"], r["tracker"], r["scenario"], int(r["launch"]))).is_file()}
        tasks = self.tasks(done)
        total = sum(len(t.launches) for t in tasks)
        bar = tqdm(total=total, desc="launches", disable=not spec.progress, leave=False)
        finished = 0

        def collect(task: Task, result: TaskResult) -> None:
            nonlocal finished
            for message in result.warnings:
                category, _, text = message.partition(": ")
                warnings.warn(text, _WARNING_CATEGORIES.get(category, UserWarning), stacklevel=1)
            rows = [r for r in result.rows if _key(r) not in done]
            writer.append(rows)
            done.update(_key(r) for r in rows)
            if result.build_time_ms is not None and task.planner not in self.build_time_ms:
                self.build_time_ms[task.planner] = result.build_time_ms
                write_json(self.out / "config.json", self.config_dict())
            for name, log in result.flights:  # after the rows: a flight without its file is flown again on resume
                try:
                    write_flight(flights_dir / name, log)
                except OSError as err:
                    raise _WriteFault(f"cannot write flights/{name}: {err.strerror or err}") from None
            finished += 1
            bar.update(len(task.launches))
            bar.set_postfix_str(f"tasks {finished}/{len(tasks)}")

        try:
            if spec.executor == "ray":
                for task, result in _run_on_ray(tasks, spec):
                    collect(task, result)
            elif spec.workers == 1 or len(tasks) <= 1:
                cache = _PlannerCache()
                with thread_limits(spec.threads_per_worker):
                    for task in tasks:
                        collect(task, _guarded(run_task, task, cache))
            else:
                with _worker_pool(spec.workers, spec.threads_per_worker) as pool:
                    futures = {pool.submit(run_task, task): task for task in tasks}
                    for fut in as_completed(futures):
                        task = futures[fut]
                        try:
                            result = fut.result()
                        except BrokenProcessPool:
                            raise _WorkerDied() from None
                        except Exception as err:  # noqa: BLE001 - a plug-in's error, raised in a worker
                            if os.environ.get("PERCHBENCH_DEBUG"):
                                raise
                            raise _TaskError(task, err) from err
                        collect(task, result)
            writer.rewrite_sorted(self.expected_keys())
            self.timing["load_average_1min_end"] = load_average()
            write_json(self.out / "config.json", self.config_dict())
        except (OSError, _WriteFault, _WorkerDied, _TaskError) as err:
            raise RunFault(self._fault_message(err, len(writer))) from err
        finally:
            bar.close()
        return self.out

    def _fault_message(self, err: BaseException, rows_safe: int) -> str:
        if isinstance(err, OSError):
            what = f"cannot write to {self.out}: {err.strerror or err}"
            if err.errno in (errno.ENOSPC, errno.EDQUOT):
                what += " (free some space)"
        else:
            what = str(err)
        return (f"{what}; the {rows_safe} rows computed so far are safe in {self.out / 'results.csv'}; "
                f"finish the run with: perchbench {self._command_name()} --resume {self.out}")

    def _command_name(self) -> str:
        words = self.spec.command.split()
        return words[1] if len(words) > 1 and words[1] in ("run", "compare", "sweep") else "compare"


_WARNING_CATEGORIES = {c.__name__: c for c in (UserWarning, RuntimeWarning, DeprecationWarning, FutureWarning)}


class _WriteFault(Exception):
    """A flight file could not be written (the rows of its task were kept)."""


class _WorkerDied(Exception):
    def __str__(self) -> str:
        return "a worker process died (killed, or out of memory)"


class _TaskError(Exception):
    """A planner, tracker or other plug-in raised while running a task."""

    def __init__(self, task: Task, err: BaseException):
        super().__init__(task, err)
        self.task, self.err = task, err

    def __str__(self) -> str:
        la = self.task.launches
        message = " ".join(str(self.err).split())[:200]
        return (f"planner '{self.task.planner}', launches {la[0].index}-{la[-1].index}: "
                f"{type(self.err).__name__}: {message} (set PERCHBENCH_DEBUG=1 for the traceback)")


def _guarded(fn, task: Task, *args):
    """``fn(task, *args)``, its errors other than OSError wrapped as :class:`_TaskError` (unless
    ``PERCHBENCH_DEBUG`` is set, for plug-in authors who want the traceback)."""
    try:
        return fn(task, *args)
    except OSError:
        raise
    except Exception as err:  # noqa: BLE001
        if os.environ.get("PERCHBENCH_DEBUG"):
            raise
        raise _TaskError(task, err) from err


def _worker_init(parent_pid: int, threads: int) -> None:
    """Worker set-up: ``threads`` threads for BLAS / OpenMP / numba (:func:`perchbench.timing.limit_threads`),
    and exit as soon as the main process is gone (SIGKILL included). On Linux the kernel sends SIGKILL
    when the parent dies (``PR_SET_PDEATHSIG``); everywhere a watchdog thread polls the parent id."""
    limit_threads(threads)
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent_pid:  # the parent died before the line above took effect
        os._exit(1)

    def watch() -> None:
        while True:
            if os.getppid() != parent_pid:
                os._exit(1)
            time.sleep(0.5)

    threading.Thread(target=watch, name="perchbench-parent-watch", daemon=True).start()


class _worker_pool:
    """A ProcessPoolExecutor whose workers die with the main process, and are killed (not waited for)
    when the run stops early."""

    def __init__(self, workers: int, threads: int):
        self.pool = ProcessPoolExecutor(max_workers=workers, initializer=_worker_init,
                                        initargs=(os.getpid(), threads))

    def __enter__(self) -> ProcessPoolExecutor:
        return self.pool

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.pool.shutdown(wait=True)
            return
        processes = list(getattr(self.pool, "_processes", {}).values())  # no public handle on the workers
        self.pool.shutdown(wait=False, cancel_futures=True)
        for proc in processes:
            proc.kill()
        for proc in processes:
            proc.join(timeout=5)


EXECUTORS = ("local", "ray")


def _run_on_ray(tasks: list[Task], spec: RunSpec):
    """Run ``tasks`` on a Ray cluster (``spec.ray_address``; None: a local instance with
    ``spec.workers`` CPUs), yielding (task, result) as they complete."""
    import ray

    started_here = not ray.is_initialized()
    if started_here:
        if spec.ray_address:
            try:
                ray.init(address=spec.ray_address, log_to_driver=False)
            except (ConnectionError, TimeoutError, RuntimeError, ValueError) as err:
                raise UserInputError(f"--ray-address {spec.ray_address}: cannot connect "
                                     f"({' '.join(str(err).split())[:160]})") from None
        else:
            ray.init(num_cpus=spec.workers, include_dashboard=False, log_to_driver=False)
    try:
        remote = ray.remote(num_cpus=1)(run_task)
        pending = {remote.remote(task): task for task in tasks}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                task = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except Exception as err:  # noqa: BLE001 - a task that raised, or a node that died
                    raise _TaskError(task, err) from err
                yield task, result
    finally:
        if started_here:
            ray.shutdown()


RAY_CONNECT_TIMEOUT_S = 30.0
"""How long connecting to ``--ray-address`` may take before the run is refused (Ray itself retries for
minutes)."""

_RAY_PROBE = "import sys, ray; ray.init(address=sys.argv[1], log_to_driver=False); ray.shutdown()"


def check_ray_address(address: str, timeout_s: float = RAY_CONNECT_TIMEOUT_S) -> None:
    """Refuse, within ``timeout_s``, a Ray address that cannot be joined: a malformed one, a ``ray://``
    address without the Ray Client (``ray[client]``), a port that refuses the connection, or a cluster
    that does not answer. The last is probed by joining it from a child process that is killed at the
    timeout, so a hanging connection attempt never hangs the run."""
    if address not in ("auto", "local"):
        hostport = address[len("ray://"):] if address.startswith("ray://") else address
        host, sep, port_text = hostport.rpartition(":")
        if not sep or not host or not port_text.isdigit() or not 0 < int(port_text) < 65536:
            raise UserInputError(f"--ray-address {address!r:.60}: expected HOST:PORT, ray://HOST:PORT or auto")
        if address.startswith("ray://"):
            try:
                import grpc  # noqa: F401
            except ImportError:
                raise UserInputError("--ray-address ray://... needs the Ray Client: pip install 'perchbench[ray]'") from None
        try:
            with socket.create_connection((host.strip("[]"), int(port_text)), timeout=timeout_s):
                pass
        except OSError as err:
            reason = "timed out" if isinstance(err, socket.timeout) else (err.strerror or str(err))
            raise UserInputError(f"--ray-address {address}: cannot connect within {timeout_s:g} s ({reason})") from None
    try:
        probe = subprocess.run([sys.executable, "-c", _RAY_PROBE, address], capture_output=True, text=True,
                               timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise UserInputError(f"--ray-address {address}: cannot connect within {timeout_s:g} s "
                             "(no Ray cluster answered)") from None
    if probe.returncode != 0:
        lines = [line for line in probe.stderr.splitlines() if line.strip()]
        raise UserInputError(f"--ray-address {address}: cannot connect ({(lines[-1] if lines else 'no output')[:160]})")


def _key(row: dict) -> tuple:
    return (row["planner"], row["tracker"], row["scenario"], int(row["launch"]))


SPEC_TYPES = {"planners": list, "trackers": list, "scenarios": list, "n": int, "seed": int, "launches": str,
              "vehicle": str, "save_flights": bool, "overrides": dict, "feasibility_margin": (int, float),
              "retime": str, "point_overrides": dict}


def _check_spec(stored: dict, where: str) -> None:
    missing = [k for k in SPEC_KEYS if k not in stored]
    if missing:
        raise ResultsFileError(f"{where}: spec lacks {', '.join(missing)}")
    for key, kind in SPEC_TYPES.items():
        value = stored[key]
        if not isinstance(value, kind) or (isinstance(value, bool) and kind is not bool):
            raise ResultsFileError(f"{where}: spec.{key} has the wrong type ({type(value).__name__})")
    for key in ("planners", "trackers"):
        if not stored[key] or not all(isinstance(v, str) for v in stored[key]):
            raise ResultsFileError(f"{where}: spec.{key} must be a non-empty list of names")
    if not stored["scenarios"] or not all(isinstance(v, (str, dict)) for v in stored["scenarios"]):
        raise ResultsFileError(f"{where}: spec.scenarios must be a non-empty list of names or tables")
    for key in ("overrides", "point_overrides"):
        if not all(isinstance(v, dict) for v in stored[key].values()):
            raise ResultsFileError(f"{where}: spec.{key} must map names to tables")


def resume_spec(out: Path, given: dict) -> dict:
    """The run settings stored in ``out/config.json``; ``given`` (flags the user set) must agree."""
    where = str(Path(out) / "config.json")
    if not Path(out).is_dir():
        raise UserInputError(f"nothing to resume in {out}: folder not found")
    if not (Path(out) / "config.json").is_file():
        raise UserInputError(f"nothing to resume in {out}: no config.json")
    config = read_config(Path(out) / "config.json")
    stored = config.get("spec")
    if not stored:
        raise UserInputError(f"cannot resume {out}: config.json has no run settings")
    stored = {**SPEC_DEFAULTS, **stored}
    _check_spec(stored, where)
    for key, value in given.items():
        if value is None:
            continue
        if stored.get(key) != value:
            raise UserInputError(f"--resume {out}: {key} is {stored.get(key)!r} in that run, not {value!r}; "
                                 f"leave it out or give the same value")
    return {**{k: stored[k] for k in SPEC_KEYS}, "extra_config": {k: config[k] for k in ("sweep",) if k in config}}


