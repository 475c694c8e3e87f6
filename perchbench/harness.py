"""The benchmark harness: every planner x tracker x scenario on the same seeded launches.

    launches = launch_set.generate(n, seed)
    task = (planner, a chunk of launches):                                        perchbench.work_units
        planner.setup() once per process (build time), plan(launch) per launch (planning time),
        [--retime toppra: the plan re-parameterised for the flown vehicle (retime time)],
        feasibility check, then fly the chunk with every tracker x scenario [--replan HZ: replanning
        during the flights, perchbench.replanning] -> metrics -> rows
    tasks run here, in worker processes or on Ray                                 perchbench.executors
    rows -> results.csv, flights -> flights/, settings -> config.json             this module

Everything the run needs (a :class:`~perchbench.run_spec.RunSpec`) is resolved and validated before
anything is computed (a bad name or file fails at once). A planner that raises on a launch gives a
``plan_failed`` row with the reason in ``detail``. Tasks run in this process (``workers = 1``) or in
worker processes; rows are appended to ``results.csv`` as each task finishes, and at the end the file is
rewritten in the canonical order (planner, tracker, scenario, launch), so any number of workers gives
the same file. A flight does not depend on which other flights share its batch (noise and gusts are
seeded per flight), so the results do not depend on the chunking either.

Resuming (``resume=DIR``): the settings come from ``DIR/config.json``
(:func:`~perchbench.run_spec.resume_spec`); every row already in ``DIR/results.csv`` is checked
(:func:`perchbench.results_schema.read_results`: types, ranges, the run's names, seed and launch
states, a complete last line) and kept, and only the missing (planner, tracker, scenario, launch) rows
are computed, plus those whose flight file should exist and does not. A file that fails the check is
refused with its line number; nothing is dropped. The settings the resumed run resolves to, defaults
included (the launch set, vehicle, planner and tracker settings, scenarios and their plants, simulation,
criteria, retime, replanning: :data:`~perchbench.run_spec.RESOLVED_KEYS`), must equal those in
``config.json``: a perchbench whose defaults moved since the folder was started refuses to add rows
flown otherwise, and names the first setting that differs.

Faults (a full disk, a lost permission, a worker process that dies, an error in a plug-in) end the run
with :class:`~perchbench.errors.RunFault` after every row computed so far is committed; ``results.csv``
is only ever replaced atomically (:func:`perchbench.results.write_atomic`). Worker processes exit when
the main process dies, however it dies.
"""

from __future__ import annotations

import errno
import json
import math
import os
import platform
import warnings
from contextlib import closing
from dataclasses import asdict
from datetime import datetime, timezone
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from tqdm import tqdm

from perchbench.config import merge_config
from perchbench.errors import RunFault, UserInputError
from perchbench.executors import (EXECUTORS, RAY_CONNECT_TIMEOUT_S, TaskError, WorkerDied, check_executor,
                                  check_ray_address, run_tasks)
from perchbench.folder_lock import locked_folder
from perchbench.problem.launches import MAX_LAUNCHES, load_launch_set
from perchbench.problem.surface import load_surface

SWEEP_SURFACE_FIELDS = ("incline_deg", "heading_deg", "speed_mps")
"""The surface fields a sweep takes (``--param surface.incline_deg=0:180:7``)."""
from perchbench.metrics import SuccessCriteria
from perchbench.registry import planner_class, tracker_class
from perchbench.replanning import ReplanSettings
from perchbench.results import (ResultsWriter, check_output_folder, flight_filename, json_default, write_flight,
                                write_json)
from perchbench.results_schema import SEED_MAX, RowExpectations, read_config, read_results
from perchbench.retime import RetimeConfig, check_method
from perchbench.run_spec import (FEASIBILITY_MARGIN, SPEC_DEFAULTS, SPEC_KEYS, SPEC_TYPES, RunSpec,
                                 default_out_dir, merge_overrides, resolved_settings, resume_spec,
                                 settings_difference)
from perchbench.problem.scenario import Scenario, load_scenario, scenario_from_dict
from perchbench.simulation import FlightLog, SimulationConfig
from perchbench.work_units import FIGURE_LAUNCHES, PlanRecord, Task, TaskResult, base_row, plan_launches, run_task
from perchbench.timing import THREAD_VARIABLES, load_average, machine_info
from perchbench.problem.vehicle import load_vehicle

__all__ = [
    # the harness
    "Harness",
    # the run's settings (perchbench.run_spec)
    "RunSpec", "merge_overrides", "resume_spec", "default_out_dir", "SPEC_KEYS", "SPEC_DEFAULTS", "SPEC_TYPES",
    "FEASIBILITY_MARGIN",
    # the work (perchbench.work_units)
    "Task", "TaskResult", "PlanRecord", "plan_launches", "base_row", "run_task", "FIGURE_LAUNCHES",
    # where it runs (perchbench.executors)
    "EXECUTORS", "RAY_CONNECT_TIMEOUT_S", "check_ray_address",
]

_WARNING_CATEGORIES = {c.__name__: c for c in (UserWarning, RuntimeWarning, DeprecationWarning, FutureWarning)}


class FlightWriteFault(Exception):
    """A flight file could not be written (the rows of its task were kept)."""


class Harness:
    """Resolves a :class:`RunSpec` (raising :class:`UserInputError` on bad input) and runs it."""

    def __init__(self, spec: RunSpec):
        self.spec = spec
        self._check_run_settings()
        self._load_inputs()
        self._resolve_components()
        self._resolve_flight_settings()
        compiling = self._build_every_component()
        self._check_replanning()
        self.notes: list[str] = ["compiling kernels (first run only)..."] if compiling else []
        """One-line notes for the user (kernels to compile, pairs skipped); the CLI prints them."""
        self._check_planner_tracker_pairs()
        self.out = self._checked_out_dir()
        self.launches = self.launch_set.generate(spec.n, spec.seed)
        self.point_launches = {name: ls.generate(spec.n, spec.seed) for name, ls in self.point_launch_sets.items()}
        """The launches of the sweep points with a surface of their own (drawn in front of it)."""
        self.build_time_ms: dict[str, float] = {}
        if not 1 <= spec.threads_per_worker <= 1024:
            raise UserInputError(f"threads per worker must be in [1, 1024], got {spec.threads_per_worker}")
        self.timing = {**machine_info(spec.workers, spec.threads_per_worker),
                       "thread_environment": {k: os.environ.get(k) for k in THREAD_VARIABLES}}

    # ------------------------------------------------------------------ resolving the spec
    def _check_run_settings(self) -> None:
        """The settings that need no file: launch count, executor and workers, planners, retime method."""
        spec = self.spec
        if not 1 <= spec.n <= MAX_LAUNCHES:
            raise UserInputError(f"--n must be in [1, {MAX_LAUNCHES}], got {spec.n}")
        if isinstance(spec.seed, bool) or not isinstance(spec.seed, int) or not 0 <= spec.seed <= SEED_MAX:
            raise UserInputError(f"--seed must be a whole number in [0, {SEED_MAX}] (what results.csv holds), got {spec.seed!r:.40}")
        check_executor(spec)
        if not spec.planners:
            raise UserInputError("no planner given")
        check_method(spec.retime)

    def _load_inputs(self) -> None:
        """The vehicle, the launch set (and its target) and the scenarios, which must have distinct names."""
        spec = self.spec
        self.vehicle = load_vehicle(spec.vehicle)
        self.surface = load_surface(spec.surface)
        self.base_launch_set = load_launch_set(spec.launches)
        self.launch_set = self.base_launch_set.on_surface(self.surface)
        self.target = self.launch_set.target
        if self.surface.moves and spec.retime != "none":
            raise UserInputError(f"--retime {spec.retime} re-times a plan in the world, where a moving surface's perch "
                                 f"point moves with time; allowed on surface '{self.surface.name}': --retime none")
        self.scenarios = [_resolve_scenario(s) for s in spec.scenarios]
        sensed = [s.name for s in self.scenarios if s.senses_surface_with_error]
        if sensed and spec.retime != "none":
            raise UserInputError(f"--retime {spec.retime} re-times a plan in the world, while scenario '{sensed[0]}' "
                                 f"measures the surface with error (its plans aim at the estimate); allowed there: "
                                 f"--retime none")
        names = self._scenario_names()
        if len(set(names)) != len(names):
            raise UserInputError(f"scenario names must be distinct, got {', '.join(names)}")

    def _resolve_components(self) -> None:
        """The planner and tracker classes; every ``--set`` scope and per-scenario setting must name a
        part of this run."""
        spec = self.spec
        self.planner_classes = {p: planner_class(p) for p in spec.planners}
        self.tracker_classes = {t: tracker_class(t) for t in spec.trackers}
        sensed = [s.name for s in self.scenarios if s.senses_surface_with_error]
        for name, cls in self.tracker_classes.items():
            if sensed and not getattr(cls, "follows_surface", True):
                raise UserInputError(f"tracker '{name}' flies the fixed surface of its target only, while scenario "
                                     f"'{sensed[0]}' measures the surface with error; use a tracker that follows "
                                     f"the surface (pd-geometric, se3, indi) or a scenario without surface_* noise")
        known = set(spec.planners) | set(spec.trackers) | {"criteria", "simulation", "replan"}
        if spec.retime != "none":
            known.add("retime")
        for scope in spec.overrides:
            if scope not in known:
                raise UserInputError(
                    f"--set / --settings scope '{scope}' is not in this run; allowed: {', '.join(sorted(known))}"
                )
        components = set(spec.planners) | set(spec.trackers)
        names = self._scenario_names()
        for point, table in spec.point_overrides.items():
            if point not in names:
                raise UserInputError(f"settings given for scenario '{point}', which is not in this run")
            for scope in table:
                if scope not in components | {"replan", "surface"}:
                    raise UserInputError(f"--param: '{scope}' is not a planner or tracker of this run; "
                                         f"allowed: {', '.join(sorted(components))} or surface")
        self.point_launch_sets = {name: self._point_launch_set(table["surface"])
                                  for name, table in spec.point_overrides.items() if "surface" in table}

    def _resolve_flight_settings(self) -> None:
        """Success criteria, simulation and retime settings (defaults with the run's overrides)."""
        overrides = self.spec.overrides
        self.criteria = SuccessCriteria.from_overrides(overrides.get("criteria"))
        sim_defaults = asdict(SimulationConfig())
        self.sim_config = SimulationConfig(**merge_config(sim_defaults, overrides.get("simulation"), "simulation"))
        self.retime_config = (RetimeConfig.from_overrides(overrides.get("retime"))
                              if self.spec.retime == "toppra" else None)
        self.replan_settings = ReplanSettings.from_overrides(overrides.get("replan"))
        self.replan_points = {name: ReplanSettings.from_overrides(merge_overrides(overrides, table).get("replan"))
                              for name, table in self.spec.point_overrides.items() if "replan" in table}

    def _check_replanning(self) -> None:
        """With replanning anywhere in the run: every tracker must switch plans, at a rate at least the
        replan rate."""
        every = [self.replan_settings, *self.replan_points.values()]
        fastest = max(s.hz for s in every)
        if fastest <= 0:
            return
        for name, cls in self.tracker_classes.items():
            if not cls.can_switch_plans():
                raise UserInputError(f"tracker '{name}' cannot switch plans during a flight (no switch_plan), so it "
                                     "cannot fly with --replan; leave it out or replan at 0 Hz")
            rate = float(self.tracker_configs[name]["rate_hz"])
            if fastest > rate:
                raise UserInputError(f"replan rate {fastest:g} Hz is above tracker '{name}''s control rate {rate:g} Hz; "
                                     f"allowed: at most {rate:g} Hz")

    def _build_every_component(self) -> bool:
        """Construct every planner and tracker, with the run's settings and with each scenario's own, so
        bad parameters fail before any work; keeps their resolved configs. True when a planner, or the
        compiled loop of a tracker (:mod:`perchbench.compiled_flight`), has kernels to compile."""
        spec = self.spec
        planners = {name: cls(self.vehicle, self.target, spec.overrides.get(name))
                    for name, cls in self.planner_classes.items()}
        self.planner_configs = {name: planner.config for name, planner in planners.items()}
        compiling = any(planner.needs_compiling() for planner in planners.values())
        self.tracker_configs = {}
        for t_name, cls in self.tracker_classes.items():
            self.tracker_configs[t_name] = cls(self.vehicle, self.target, spec.overrides.get(t_name)).config
        if self.sim_config.compiled_loop and not compiling:
            from perchbench import compiled_flight

            compiling = (any(compiled_flight.flies(cls) for cls in self.tracker_classes.values())
                         and not compiled_flight.is_compiled())
        for name, table in spec.point_overrides.items():  # every swept value is accepted, before any work
            merged = merge_overrides(spec.overrides, table)
            target = self.target_of(name)
            for scope in table:
                if scope in ("replan", "surface"):
                    continue  # checked with the flight settings, and with the point's launch set
                cls = self.planner_classes.get(scope) or self.tracker_classes[scope]
                cls(self.vehicle, target, merged.get(scope))
            if "surface" in table:  # every planner and tracker of the run plans to and flies onto it
                for p_name, cls in self.planner_classes.items():
                    cls(self.vehicle, target, merged.get(p_name))
                for t_name, cls in self.tracker_classes.items():
                    cls(self.vehicle, target, merged.get(t_name))
        return compiling

    def _point_launch_set(self, fields: dict):
        """The launch set in front of the run's surface with the swept ``fields`` changed (a sweep point)."""
        import dataclasses

        unknown = sorted(set(fields) - set(SWEEP_SURFACE_FIELDS))
        if unknown:
            raise UserInputError(f"--param surface.{unknown[0]}: not a surface field; allowed: "
                                 + ", ".join(f"surface.{k}" for k in SWEEP_SURFACE_FIELDS))
        values = {k: float(v) for k, v in fields.items()}
        label = ";".join(f"{k}={v:g}" for k, v in values.items())
        speed = values.pop("speed_mps", None)  # the speed of its constant-velocity motion
        motion = self.surface.motion if speed is None else self.surface.motion.with_speed(speed)
        surface = dataclasses.replace(self.surface, name=f"{self.surface.name}({label})", motion=motion, **values)
        try:
            return self.base_launch_set.on_surface(surface)
        except UserInputError as err:
            if "floor_below_perch_m" not in str(err):
                raise
            raise UserInputError(f"{err}, or sweep from a surface whose ground lies deeper (e.g. --surface ceiling: "
                                 "2.5 m)") from None

    def target_of(self, scenario_name: str):
        """The target the flights of a scenario (or sweep point) perch on."""
        ls = self.point_launch_sets.get(scenario_name)
        return self.target if ls is None else ls.target

    def launches_of(self, scenario_name: str):
        """The launches of a scenario (or sweep point): the run's, or those in front of the point's surface."""
        return self.point_launches.get(scenario_name, self.launches)

    def _check_planner_tracker_pairs(self) -> None:
        """A tracker tied to one planner cannot fly another's plans: an error, or with
        ``skip_incompatible`` a note naming the pairs left out (an error when no pair is left)."""
        spec = self.spec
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

    def _checked_out_dir(self) -> Path:
        """The results folder: one holding ``results.csv`` to resume, else one that can be used
        (:func:`perchbench.results.check_output_folder`; nothing is created yet)."""
        out = Path(self.spec.out) if self.spec.out else default_out_dir(self.spec)
        if self.spec.resume:
            if not (out / "results.csv").is_file():
                raise UserInputError(f"nothing to resume in {out}: no results.csv")
        else:
            check_output_folder(out, self.spec.force)
        return out

    def _scenario_names(self) -> list[str]:
        return [s.name for s in self.scenarios]

    # ------------------------------------------------------------------ config
    def spec_dict(self) -> dict:
        spec = self.spec
        out = {k: getattr(spec, k) for k in SPEC_KEYS}
        out["scenarios"] = [s.to_dict() if isinstance(s, Scenario) else s for s in spec.scenarios]
        return out

    def config_dict(self) -> dict:
        """The contents of ``config.json``: the resolved settings of every part, versions, timing
        conditions and the spec that :func:`resume_spec` reads back."""
        spec = self.spec
        return {
            "command": spec.command,
            "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "versions": _versions(),
            "seed": spec.seed,
            "n": spec.n,
            "launch_set": self.launch_set.to_dict(),
            "surface": self.surface.to_dict(),
            "vehicle": self.vehicle.to_dict(),
            "planners": {name: {"config": cfg, "build_time_ms": self.build_time_ms.get(name)}
                         for name, cfg in self.planner_configs.items()},
            "trackers": {name: {"config": cfg} for name, cfg in self.tracker_configs.items()},
            "scenarios": {sc.name: self._scenario_record(sc) for sc in self.scenarios},
            "simulation": asdict(self.sim_config),
            "criteria": self.criteria.to_dict(),
            "retime": {"method": spec.retime,
                       "config": None if self.retime_config is None else self.retime_config.to_dict()},
            "replanning": {**self.replan_settings.to_dict(),
                           "per_scenario": {k: v.to_dict() for k, v in self.replan_points.items()},
                           "deterministic": all(s.deterministic for s in
                                                [self.replan_settings, *self.replan_points.values()])},
            "feasibility_margin": spec.feasibility_margin,
            "save_flights": spec.save_flights,
            "workers": spec.workers,
            "timing": self.timing,
            "executor": spec.executor,
            "spec": self.spec_dict(),
            **spec.extra_config,
        }

    def _scenario_record(self, sc: Scenario) -> dict:
        """A scenario's settings and the plant it flies (the vehicle with the scenario's changes)."""
        plant = sc.plant_vehicle(self.vehicle)
        return {
            **sc.to_dict(),
            "mass_kg": plant.mass_kg,
            "inertia_kgm2": plant.inertia_kgm2.tolist(),
            "gravity_mps2": plant.gravity_vector.tolist(),
            "allocation_matrix": plant.allocation_matrix.tolist(),
            "motor_time_constant_s": plant.motor_time_constant_s,
            "actuation_delay_s": sc.actuation_delay_s,
        }

    # ------------------------------------------------------------------ tasks
    def combos(self, planner: str) -> list[tuple[str, int]]:
        """The (tracker, scenario index) pairs that fly ``planner``'s plans."""
        out = []
        for t_name, cls in self.tracker_classes.items():
            if getattr(cls, "requires_planner", None) not in (None, planner):
                continue  # compare: a tracker tied to another planner (e.g. policy -> rl)
            out += [(t_name, i) for i in range(len(self.scenarios))]
        return out

    def tasks(self, done: set[tuple]) -> list[Task]:
        """Tasks for every (planner, tracker, scenario, launch) not in ``done``."""
        # a flight batch costs about the same for 1 or 64 launches, so one chunk per worker at most
        chunk = max(1, min(self.spec.batch_size, math.ceil(self.spec.n / self.spec.workers)))
        tasks = []
        for p_name in self.spec.planners:
            for indices in self._scenarios_sharing_plans(p_name):
                tasks += self._planner_tasks(p_name, indices, done, chunk)
        return tasks

    def _scenarios_sharing_plans(self, planner: str) -> list[list[int]]:
        """Scenario indices grouped by the settings ``planner`` gets on them: a group shares its plans."""
        groups: dict[str, list[int]] = {}
        for i, name in enumerate(self._scenario_names()):
            point = self.spec.point_overrides.get(name, {})
            own, surface = point.get(planner), point.get("surface")
            groups.setdefault(repr((sorted((own or {}).items()), sorted((surface or {}).items()))), []).append(i)
        return list(groups.values())

    def _planner_tasks(self, planner: str, indices: list[int], done: set[tuple], chunk: int) -> list[Task]:
        """The tasks of ``planner`` on the scenarios ``indices`` (which share its plans): the launches
        with a row missing, ``chunk`` at a time, each flown on the (tracker, scenario) pairs it lacks."""
        spec = self.spec
        names = self._scenario_names()
        point = spec.point_overrides.get(names[indices[0]], {})
        planner_overrides = merge_overrides(spec.overrides, {planner: point[planner]} if planner in point else {})
        tracker_overrides = tuple(
            (i, merge_overrides(spec.overrides, {k: v for k, v in spec.point_overrides[names[i]].items()
                                                 if k != planner}))
            for i in indices if names[i] in spec.point_overrides)
        combos = [c for c in self.combos(planner) if c[1] in indices]
        target, launches = self.target_of(names[indices[0]]), self.launches_of(names[indices[0]])
        missing = [la for la in launches
                   if any((planner, t, names[s], la.index) not in done for t, s in combos)]
        tasks = []
        for start in range(0, len(missing), chunk):
            part = missing[start:start + chunk]
            need = tuple(c for c in combos
                         if any((planner, c[0], names[c[1]], la.index) not in done for la in part))
            tasks.append(Task(
                planner=planner, launches=tuple(part), combos=need, vehicle=self.vehicle,
                target=target, scenarios=tuple(self.scenarios), overrides=planner_overrides,
                sim_config=self.sim_config, criteria=self.criteria, seed=spec.seed,
                feasibility_margin=spec.feasibility_margin, save_flights=spec.save_flights,
                retime=self.retime_config,
                tracker_overrides=tracker_overrides,
                replan=tuple(self.replan_points.get(name, self.replan_settings) for name in names)))
        return tasks

    def expected_keys(self) -> list[tuple]:
        """The (planner, tracker, scenario, launch) of every row of the finished run, in canonical order."""
        names = self._scenario_names()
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
            launch_states={la.index: (*la.position_m, *la.velocity_mps) for la in self.launches},
            point_launch_states={name: {la.index: (*la.position_m, *la.velocity_mps) for la in launches}
                                 for name, launches in self.point_launches.items()})

    def run(self) -> Path:
        """Run everything that is missing; returns the results folder.

        Raises :class:`UserInputError` when a resumed folder's files fail their check (nothing is
        changed then), and :class:`RunFault` on a fault during the run (every row computed before it
        is in ``results.csv``)."""
        self._prepare_out()
        with locked_folder(self.out):  # one writer per folder (perchbench.folder_lock)
            existing = self._rows_to_keep()
            self._clear_old_flights()
            writer = self._open_results(existing)
            done = self._completed_keys(existing)
            tasks = self.tasks(done)
            bar = tqdm(total=sum(len(t.launches) for t in tasks), desc="launches", disable=not self.spec.progress,
                       leave=False)
            try:
                with closing(run_tasks(tasks, self.spec)) as finished:
                    for count, (task, result) in enumerate(finished, start=1):
                        self._commit(task, result, writer, done)
                        bar.update(len(task.launches))
                        bar.set_postfix_str(f"tasks {count}/{len(tasks)}")
                self._finish(writer)
            except (OSError, FlightWriteFault, WorkerDied, TaskError) as err:
                raise RunFault(self._fault_message(err, len(writer))) from err
            finally:
                bar.close()
        return self.out

    def _rows_to_keep(self) -> list[dict]:
        """On resume, the checked rows of ``results.csv`` (and the build times the run recorded); else none."""
        if not self.spec.resume:
            return []
        existing = read_results(self.out / "results.csv", self.expectations())
        previous = read_config(self.out / "config.json")
        self._check_same_settings(previous)
        self.build_time_ms = {k: v.get("build_time_ms") for k, v in previous.get("planners", {}).items()
                              if v.get("build_time_ms") is not None}
        return existing

    def _check_same_settings(self, previous: dict) -> None:
        """The settings this run resolves to (defaults of this perchbench included) must be those the
        folder's rows were flown with, else its new rows would not be comparable with the old ones."""
        stored = resolved_settings(previous)
        now = json.loads(json.dumps(resolved_settings(self.config_dict(), tuple(stored)), default=json_default))
        diff = settings_difference(stored, now)
        if diff:
            raise UserInputError(f"cannot resume {self.out}: its rows were flown with other settings ({diff}); "
                                 f"finish it with the perchbench that started it, or start a new run")

    def _prepare_out(self) -> None:
        """Create the results folder; an OSError here is bad input (nothing has been computed)."""
        try:
            self.out.mkdir(parents=True, exist_ok=True)
            (self.out / "flights").mkdir(exist_ok=True)
        except OSError as err:
            raise UserInputError(f"cannot create the results folder {self.out}: {err.strerror or err}") from None

    def _clear_old_flights(self) -> None:
        """A new run (not a resume) on a folder it may overwrite removes the flight files there."""
        if self.spec.resume:
            return
        try:
            for old in (self.out / "flights").glob("*.csv"):
                old.unlink()
        except OSError as err:
            raise UserInputError(f"cannot clear the flight files of {self.out}: {err.strerror or err}") from None

    def _open_results(self, existing: list[dict]) -> ResultsWriter:
        """Commit ``results.csv`` with the kept rows and write ``config.json``; a fault here ends the run
        before anything is computed."""
        try:
            writer = ResultsWriter(self.out / "results.csv", rows=existing)
            write_json(self.out / "config.json", self.config_dict())
        except OSError as err:
            raise RunFault(f"cannot write to {self.out}: {err.strerror or err}; nothing was computed"
                           + ("; results.csv is as it was" if self.spec.resume else "")) from None
        return writer

    def _completed_keys(self, existing: list[dict]) -> set[tuple]:
        """The keys of the kept rows whose flight file, where one is expected, exists."""
        flights_dir = self.out / "flights"
        return {_row_key(r) for r in existing if not self._flight_expected(r)
                or (flights_dir / flight_filename(r["planner"], r["tracker"], r["scenario"], int(r["launch"]))).is_file()}

    def _flight_expected(self, row: dict) -> bool:
        return row["reason"] != "plan_failed" and (self.spec.save_flights or int(row["launch"]) < FIGURE_LAUNCHES)

    def _commit(self, task: Task, result: TaskResult, writer: ResultsWriter, done: set[tuple]) -> None:
        """Show a finished task's warnings, append its new rows to ``results.csv``, record the planner's
        build time in ``config.json`` (first time only) and write its flights."""
        _replay_warnings(result.warnings)
        rows = [r for r in result.rows if _row_key(r) not in done]
        writer.append(rows)
        done.update(_row_key(r) for r in rows)
        if result.build_time_ms is not None and task.planner not in self.build_time_ms:
            self.build_time_ms[task.planner] = result.build_time_ms
            write_json(self.out / "config.json", self.config_dict())
        self._write_flights(result.flights)  # after the rows: a flight without its file is flown again on resume

    def _write_flights(self, flights: list[tuple[str, FlightLog]]) -> None:
        flights_dir = self.out / "flights"
        for name, log in flights:
            try:
                write_flight(flights_dir / name, log)
            except OSError as err:
                raise FlightWriteFault(f"cannot write flights/{name}: {err.strerror or err}") from None

    def _finish(self, writer: ResultsWriter) -> None:
        """Rewrite ``results.csv`` in the canonical order and ``config.json`` with the final timing."""
        writer.rewrite_sorted(self.expected_keys())
        self.timing["load_average_1min_end"] = load_average()
        write_json(self.out / "config.json", self.config_dict())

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


def _resolve_scenario(item) -> Scenario:
    if isinstance(item, Scenario):
        return item
    if isinstance(item, dict):
        return scenario_from_dict(item, "stored scenario")
    if not isinstance(item, str):
        raise UserInputError(f"a scenario is a preset name, a TOML file or a table, got {item!r:.40}")
    return load_scenario(item)


def _versions() -> dict:
    """Python, the platform, the versions of perchbench and the packages its results depend on (solvers
    included; metadata only, nothing imported) and the git commit of perchbench's source, if a checkout."""
    out = {"python": platform.python_version(), "platform": platform.platform()}
    for pkg in ("perchbench", "numpy", "scipy", "osqp", "toppra", "matplotlib", "casadi", "daqp", "numba", "torch"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = None
    out["perchbench_commit"] = _source_commit()
    return out


def _source_commit() -> str | None:
    """The git commit of perchbench's source tree (with ``+dirty`` if it has changes), or None when it is
    not a git checkout."""
    import subprocess

    top = Path(__file__).resolve().parent.parent
    try:
        head = subprocess.run(["git", "-C", str(top), "rev-parse", "--short=12", "HEAD"], capture_output=True,
                              text=True, timeout=5)
        if head.returncode != 0:
            return None
        dirty = subprocess.run(["git", "-C", str(top), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5)
        return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return None


def _row_key(row: dict) -> tuple:
    return (row["planner"], row["tracker"], row["scenario"], int(row["launch"]))


def _replay_warnings(messages: list[str]) -> None:
    """Warn, in this process, each ``"Category: text"`` a task recorded (Python shows each once)."""
    for message in messages:
        category, _, text = message.partition(": ")
        warnings.warn(text, _WARNING_CATEGORIES.get(category, UserWarning), stacklevel=1)
