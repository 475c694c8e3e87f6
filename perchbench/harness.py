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

Resuming (``resume=DIR``): the settings come from ``DIR/config.json``; rows already in
``DIR/results.csv`` are kept (a torn last line from a killed run is dropped) and only the missing
(planner, tracker, scenario, launch) rows are computed.
"""

from __future__ import annotations

import math
import platform
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np
from tqdm import tqdm

from perchbench.config import merge_config
from perchbench.errors import PlanFailed, UserInputError
from perchbench.feasibility import check_feasibility
from perchbench.launches import Launch, Target, load_launch_set
from perchbench.metrics import SuccessCriteria, flight_metrics
from perchbench.registry import planner_class, tracker_class
from perchbench.retime import RetimeConfig, check_method, retime_toppra
from perchbench.retime import prepare as prepare_retime
from perchbench.results import (RESULT_COLUMNS, ResultsWriter, flight_filename, read_results, write_flight,
                                write_json)
from perchbench.scenario import Scenario, load_scenario
from perchbench.simulation import SimulationConfig, fly
from perchbench.trajectory import Trajectory
from perchbench.vehicle import Vehicle, load_vehicle

FIGURE_LAUNCHES = 4
"""The first launches of every combination are always flown with a trace (for the report figures)."""

SPEC_KEYS = ("planners", "trackers", "scenarios", "n", "seed", "launches", "vehicle", "save_flights",
             "overrides", "feasibility_margin", "retime", "point_overrides")
"""The settings that define a run's results (stored in config.json, checked on resume)."""

SPEC_DEFAULTS = {"retime": "none", "point_overrides": {}}
"""Values of settings that older config.json files do not store (their runs had them at this value)."""


@dataclass
class RunSpec:
    """Everything that defines a run (the CLI builds one from its flags).

    ``scenarios`` holds preset names, TOML paths or :class:`Scenario` objects (sweeps build those).
    ``retime``: ``none`` or ``toppra`` (every plan re-parameterised for the flown vehicle, perchbench.retime).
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
    feasibility_margin: float = 0.05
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
    flights_dir: str
    retime: RetimeConfig | None = None
    tracker_overrides: tuple[tuple[int, dict], ...] = ()  # (scenario index, overrides) where they differ

    def overrides_for(self, scenario_index: int) -> dict:
        """The overrides the trackers get on scenario ``scenario_index``."""
        return dict(self.tracker_overrides).get(scenario_index, self.overrides)


@dataclass
class TaskResult:
    rows: list[dict]
    build_time_ms: float | None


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
        data = dict(item)
        data["wind_mps"] = tuple(data.get("wind_mps", (0.0, 0.0, 0.0)))
        return Scenario(**data)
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
    """Plan each launch, timing the planner call alone; failures become records without a plan. With
    ``retime``, each plan is then re-parameterised for ``vehicle`` (:func:`perchbench.retime.retime_toppra`,
    timed apart as ``retime_ms``) and the feasibility check is of the retimed plan."""
    records = []
    for launch in launches:
        t0 = time.perf_counter()
        try:
            traj = planner.plan(launch)
            elapsed = 1e3 * (time.perf_counter() - t0)
            if not isinstance(traj, Trajectory):
                raise PlanFailed(f"planner returned {type(traj).__name__}, not a Trajectory")
            if not np.isfinite(traj.duration) or traj.duration <= 0:
                raise PlanFailed(f"plan duration {traj.duration} s is not positive")
        except PlanFailed as err:
            records.append(PlanRecord(launch, None, 1e3 * (time.perf_counter() - t0), str(err), None))
            continue
        except Exception as err:  # a broken plug-in must not end the run
            records.append(PlanRecord(launch, None, 1e3 * (time.perf_counter() - t0),
                                      f"planner error: {type(err).__name__}: {err}", None))
            continue
        retime_ms = None
        if retime is not None:
            t1 = time.perf_counter()
            try:
                traj = retime_toppra(traj, vehicle, retime)
            except PlanFailed as err:
                records.append(PlanRecord(launch, None, elapsed, str(err), None, 1e3 * (time.perf_counter() - t1)))
                continue
            except Exception as err:  # noqa: BLE001 - a numerical failure must not end the run
                records.append(PlanRecord(launch, None, elapsed, f"retime error: {type(err).__name__}: {err}", None,
                                          1e3 * (time.perf_counter() - t1)))
                continue
            retime_ms = 1e3 * (time.perf_counter() - t1)
        report = check_feasibility(traj, vehicle, margin)
        records.append(PlanRecord(launch, traj, elapsed, "" if report.feasible else report.detail,
                                  report.feasible, retime_ms))
    return records


def _base_row(task: Task, tracker: str, scenario: str, rec: PlanRecord) -> dict:
    la = rec.launch
    return {
        "planner": task.planner, "tracker": tracker, "scenario": scenario, "seed": task.seed,
        "launch": la.index, "detail": rec.detail, "plan_time_ms": rec.plan_time_ms, "retime_ms": rec.retime_ms,
        "feasible": rec.feasible,
        "x0": la.position_m[0], "y0": la.position_m[1], "z0": la.position_m[2],
        "vx0": la.velocity_mps[0], "vy0": la.velocity_mps[1], "vz0": la.velocity_mps[2],
        "plan_duration_s": None if rec.trajectory is None else rec.trajectory.duration,
    }


def run_task(task: Task, cache: _PlannerCache | None = None) -> TaskResult:
    """Plan and fly one task; returns its rows (in any order)."""
    planner, build_ms = (cache or _PROCESS_CACHE).get(task)
    if task.retime is not None:
        prepare_retime()  # toppra's import is set-up, not retime time
    plans = plan_launches(planner, task.launches, task.vehicle, task.feasibility_margin, task.retime)
    ok = [r for r in plans if r.trajectory is not None]
    rows = []
    for t_name, s_index in task.combos:
        scenario = task.scenarios[s_index]
        rows += [{**_base_row(task, t_name, scenario.name, r), "success": False, "reason": "plan_failed"}
                 for r in plans if r.trajectory is None]
        if not ok:
            continue
        tracker = tracker_class(t_name)(task.vehicle, task.target, task.overrides_for(s_index).get(t_name))
        record = [i for i, r in enumerate(ok) if task.save_flights or r.launch.index < FIGURE_LAUNCHES]
        results = fly(tracker, scenario.plant_vehicle(task.vehicle), scenario, task.target,
                      [r.trajectory for r in ok], [r.launch for r in ok], task.sim_config, record=record,
                      seed=task.seed)
        for rec, res in zip(ok, results):
            rows.append({**_base_row(task, t_name, scenario.name, rec),
                         **flight_metrics(res, task.target, task.criteria)})
            if res.log is not None:
                write_flight(Path(task.flights_dir) / flight_filename(task.planner, t_name, scenario.name,
                                                                      rec.launch.index), res.log)
    return TaskResult(rows, build_ms)


# ----------------------------------------------------------------------------------- the harness
class Harness:
    """Resolves a :class:`RunSpec` (raising :class:`UserInputError` on bad input) and runs it."""

    def __init__(self, spec: RunSpec):
        self.spec = spec
        if spec.n < 1:
            raise UserInputError(f"--n must be >= 1, got {spec.n}")
        if spec.workers < 1:
            raise UserInputError(f"--workers must be >= 1, got {spec.workers}")
        if spec.executor not in EXECUTORS:
            raise UserInputError(f"unknown executor '{spec.executor}'; allowed: {', '.join(EXECUTORS)}")
        if spec.executor == "ray":
            try:
                import ray  # noqa: F401
            except ImportError:
                raise UserInputError("--executor ray needs Ray: pip install 'perchbench[ray]'") from None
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
        self.planner_configs = {name: cls(self.vehicle, self.target, spec.overrides.get(name)).config
                                for name, cls in self.planner_classes.items()}
        self.tracker_configs = {}
        for t_name, cls in self.tracker_classes.items():
            self.tracker_configs[t_name] = cls(self.vehicle, self.target, spec.overrides.get(t_name)).config
        for point, table in spec.point_overrides.items():  # every swept value is accepted, before any work
            merged = merge_overrides(spec.overrides, table)
            for scope in table:
                cls = self.planner_classes.get(scope) or self.tracker_classes[scope]
                cls(self.vehicle, self.target, merged.get(scope))
        for t_name, cls in self.tracker_classes.items():
            needed = getattr(cls, "requires_planner", None)
            if needed is not None and not spec.skip_incompatible:
                bad = [p for p in spec.planners if p != needed]
                if bad:
                    raise UserInputError(f"tracker '{t_name}' only works with --planner {needed}, not {', '.join(bad)}")
        self.out = Path(spec.out) if spec.out else default_out_dir(spec)
        if spec.resume:
            if not (self.out / "results.csv").is_file():
                raise UserInputError(f"nothing to resume in {self.out}: no results.csv")
        elif self.out.exists() and any(self.out.iterdir()) and not spec.force:
            raise UserInputError(f"output folder {self.out} exists; pass --force to overwrite it or choose another --out")
        self.launches = self.launch_set.generate(spec.n, spec.seed)
        self.build_time_ms: dict[str, float] = {}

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
                        flights_dir=str(self.out / "flights"), retime=self.retime_config,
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
    def run(self) -> Path:
        """Run everything that is missing; returns the results folder."""
        spec = self.spec
        self.out.mkdir(parents=True, exist_ok=True)
        flights_dir = self.out / "flights"
        flights_dir.mkdir(exist_ok=True)
        results_path = self.out / "results.csv"
        if spec.resume:
            existing = _read_complete_rows(results_path)
            writer = ResultsWriter(results_path, rows=existing)
            previous = _load_json(self.out / "config.json")
            self.build_time_ms = {k: v.get("build_time_ms") for k, v in previous.get("planners", {}).items()
                                  if v.get("build_time_ms") is not None}
        else:
            for old in flights_dir.glob("*.csv"):
                old.unlink()
            existing = []
            writer = ResultsWriter(results_path)
        done = {_key(r) for r in existing}
        write_json(self.out / "config.json", self.config_dict())
        tasks = self.tasks(done)
        total = sum(len(t.launches) for t in tasks)
        bar = tqdm(total=total, desc="launches", disable=not spec.progress, leave=False)
        finished = 0

        def collect(task: Task, result: TaskResult) -> None:
            nonlocal finished
            rows = [r for r in result.rows if _key(r) not in done]
            done.update(_key(r) for r in rows)
            writer.append(rows)
            if result.build_time_ms is not None and task.planner not in self.build_time_ms:
                self.build_time_ms[task.planner] = result.build_time_ms
                write_json(self.out / "config.json", self.config_dict())
            finished += 1
            bar.update(len(task.launches))
            bar.set_postfix_str(f"tasks {finished}/{len(tasks)}")

        if spec.executor == "ray":
            for task, result in _run_on_ray(tasks, spec):
                collect(task, result)
        elif spec.workers == 1 or len(tasks) <= 1:
            cache = _PlannerCache()
            for task in tasks:
                collect(task, run_task(task, cache))
        else:
            with ProcessPoolExecutor(max_workers=spec.workers) as pool:
                futures = {pool.submit(run_task, task): task for task in tasks}
                for fut in as_completed(futures):
                    collect(futures[fut], fut.result())
        bar.close()
        writer.rewrite_sorted(self.expected_keys())
        write_json(self.out / "config.json", self.config_dict())
        return self.out


EXECUTORS = ("local", "ray")


def _run_on_ray(tasks: list[Task], spec: RunSpec):
    """Run ``tasks`` on a Ray cluster (``spec.ray_address``; None: a local instance with
    ``spec.workers`` CPUs), yielding (task, result) as they complete."""
    import ray

    started_here = not ray.is_initialized()
    if started_here:
        if spec.ray_address:
            ray.init(address=spec.ray_address, log_to_driver=False)
        else:
            ray.init(num_cpus=spec.workers, include_dashboard=False, log_to_driver=False)
    try:
        remote = ray.remote(num_cpus=1)(run_task)
        pending = {remote.remote(task): task for task in tasks}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                yield pending.pop(ref), ray.get(ref)
    finally:
        if started_here:
            ray.shutdown()


def _key(row: dict) -> tuple:
    return (row["planner"], row["tracker"], row["scenario"], int(row["launch"]))


def _load_json(path: Path) -> dict:
    import json
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return {}


def _read_complete_rows(path: Path) -> list[dict]:
    """Rows of a results.csv, without a torn last line (a run killed mid-write). A column added since
    the file was written (``retime_ms``) reads as empty."""
    rows = read_results(path)
    with open(path, newline="", encoding="utf-8") as fh:
        header = fh.readline().strip().split(",")
    needed = [c for c in RESULT_COLUMNS if c in header]
    return [{**{c: "" for c in RESULT_COLUMNS if c not in header}, **r} for r in rows
            if None not in r and all(r.get(c) is not None for c in needed) and r.get("reason")]


def resume_spec(out: Path, given: dict) -> dict:
    """The run settings stored in ``out/config.json``; ``given`` (flags the user set) must agree."""
    config = _load_json(Path(out) / "config.json")
    stored = config.get("spec")
    if not stored:
        raise UserInputError(f"cannot resume {out}: config.json has no run settings")
    stored = {**SPEC_DEFAULTS, **stored}
    for key, value in given.items():
        if value is None:
            continue
        if stored.get(key) != value:
            raise UserInputError(f"--resume {out}: {key} is {stored.get(key)!r} in that run, not {value!r}; "
                                 f"leave it out or give the same value")
    return {**stored, "extra_config": {k: config[k] for k in ("sweep",) if k in config}}


