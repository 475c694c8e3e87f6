"""The benchmark harness: every planner x tracker x scenario on the same seeded launches.

    launches = launch_set.generate(n, seed)
    for planner:   setup() once (build time), plan(launch) per launch (planning time), feasibility check
    for tracker x scenario:   fly the plans in batches on the scenario's plant -> metrics -> rows

Everything the run needs is resolved and validated before anything is computed (a bad name or file
fails at once). A planner that raises on a launch gives a ``plan_failed`` row with the reason in
``detail``; rows are appended to ``results.csv`` as each batch finishes.
"""

from __future__ import annotations

import platform
import sys
import time
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np
from tqdm import tqdm

from perchbench.config import merge_config
from perchbench.errors import PlanFailed, UserInputError
from perchbench.feasibility import check_feasibility
from perchbench.launches import Launch, load_launch_set
from perchbench.metrics import SuccessCriteria, flight_metrics
from perchbench.registry import planner_class, tracker_class
from perchbench.results import ResultsWriter, flight_filename, write_flight, write_json
from perchbench.scenario import load_scenario
from perchbench.simulation import SimulationConfig, fly
from perchbench.trajectory import Trajectory
from perchbench.vehicle import load_vehicle

FIGURE_LAUNCHES = 4
"""The first launches of every combination are always flown with a trace (for the report figures)."""


@dataclass
class RunSpec:
    """Everything that defines a run (the CLI builds one from its flags)."""

    planners: list[str]
    trackers: list[str] = field(default_factory=lambda: ["pd-geometric"])
    scenarios: list[str] = field(default_factory=lambda: ["nominal"])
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


@dataclass
class PlanRecord:
    launch: Launch
    trajectory: Trajectory | None
    plan_time_ms: float
    detail: str
    feasible: bool | None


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


class Harness:
    """Resolves a :class:`RunSpec` (raising :class:`UserInputError` on bad input) and runs it."""

    def __init__(self, spec: RunSpec):
        self.spec = spec
        if spec.n < 1:
            raise UserInputError(f"--n must be >= 1, got {spec.n}")
        if not spec.planners:
            raise UserInputError("no planner given")
        self.vehicle = load_vehicle(spec.vehicle)
        self.launch_set = load_launch_set(spec.launches)
        self.target = self.launch_set.target
        self.scenarios = [load_scenario(s) for s in spec.scenarios]
        self.planner_classes = {p: planner_class(p) for p in spec.planners}
        self.tracker_classes = {t: tracker_class(t) for t in spec.trackers}
        known = set(spec.planners) | set(spec.trackers) | {"criteria", "simulation"}
        for scope in spec.overrides:
            if scope not in known:
                raise UserInputError(
                    f"--set scope '{scope}' is not in this run; allowed: {', '.join(sorted(known))}"
                )
        self.criteria = SuccessCriteria.from_overrides(spec.overrides.get("criteria"))
        sim_defaults = asdict(SimulationConfig())
        self.sim_config = SimulationConfig(**merge_config(sim_defaults, spec.overrides.get("simulation"),
                                                          "simulation"))
        # construct every component now so bad parameters fail before any work
        self.planners = {name: cls(self.vehicle, self.target, spec.overrides.get(name))
                         for name, cls in self.planner_classes.items()}
        for t_name, cls in self.tracker_classes.items():
            cls(self.vehicle, self.target, spec.overrides.get(t_name))
            needed = getattr(cls, "requires_planner", None)
            if needed is not None and not spec.skip_incompatible:
                bad = [p for p in spec.planners if p != needed]
                if bad:
                    raise UserInputError(f"tracker '{t_name}' only works with --planner {needed}, not {', '.join(bad)}")
        self.out = Path(spec.out) if spec.out else default_out_dir(spec)
        if self.out.exists() and any(self.out.iterdir()) and not spec.force:
            raise UserInputError(f"output folder {self.out} exists; pass --force to overwrite it or choose another --out")
        self.launches = self.launch_set.generate(spec.n, spec.seed)
        self.build_time_ms: dict[str, float] = {}

    # ------------------------------------------------------------------ config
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
            "planners": {name: {"config": p.config, "build_time_ms": self.build_time_ms.get(name)}
                         for name, p in self.planners.items()},
            "trackers": {name: {"config": cls(self.vehicle, self.target, spec.overrides.get(name)).config}
                         for name, cls in self.tracker_classes.items()},
            "scenarios": scenarios,
            "simulation": asdict(self.sim_config),
            "criteria": self.criteria.to_dict(),
            "feasibility_margin": spec.feasibility_margin,
            "save_flights": spec.save_flights,
        }

    # ------------------------------------------------------------------ run
    def plan_all(self, name: str) -> list[PlanRecord]:
        planner = self.planners[name]
        t0 = time.perf_counter()
        planner.setup()
        self.build_time_ms[name] = 1e3 * (time.perf_counter() - t0)
        records = []
        for launch in tqdm(self.launches, desc=f"plan {name}", disable=not self.spec.progress, leave=False):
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
            report = check_feasibility(traj, self.vehicle, self.spec.feasibility_margin)
            detail = "" if report.feasible else report.detail
            records.append(PlanRecord(launch, traj, elapsed, detail, report.feasible))
        return records

    def _row(self, planner: str, tracker: str, scenario: str, rec: PlanRecord) -> dict:
        la = rec.launch
        return {
            "planner": planner, "tracker": tracker, "scenario": scenario, "seed": self.spec.seed,
            "launch": la.index, "detail": rec.detail, "plan_time_ms": rec.plan_time_ms,
            "feasible": rec.feasible,
            "x0": la.position_m[0], "y0": la.position_m[1], "z0": la.position_m[2],
            "vx0": la.velocity_mps[0], "vy0": la.velocity_mps[1], "vz0": la.velocity_mps[2],
            "plan_duration_s": None if rec.trajectory is None else rec.trajectory.duration,
        }

    def run(self) -> Path:
        """Run everything; returns the results folder."""
        spec = self.spec
        self.out.mkdir(parents=True, exist_ok=True)
        flights_dir = self.out / "flights"
        flights_dir.mkdir(exist_ok=True)
        for old in flights_dir.glob("*.csv"):
            old.unlink()
        writer = ResultsWriter(self.out / "results.csv")
        write_json(self.out / "config.json", self.config_dict())
        for p_name in spec.planners:
            plans = self.plan_all(p_name)
            write_json(self.out / "config.json", self.config_dict())  # now with build times
            ok = [r for r in plans if r.trajectory is not None]
            for t_name, t_cls in self.tracker_classes.items():
                if getattr(t_cls, "requires_planner", None) not in (None, p_name):
                    continue  # compare: a tracker tied to another planner (e.g. policy -> rl)
                for scenario in self.scenarios:
                    failed = [{**self._row(p_name, t_name, scenario.name, r), "success": False,
                               "reason": "plan_failed"} for r in plans if r.trajectory is None]
                    writer.append(failed)
                    plant = scenario.plant_vehicle(self.vehicle)
                    bar = tqdm(total=len(ok), desc=f"fly {p_name}/{t_name}/{scenario.name}",
                               disable=not spec.progress, leave=False)
                    for start in range(0, len(ok), spec.batch_size):
                        batch = ok[start:start + spec.batch_size]
                        tracker = t_cls(self.vehicle, self.target, spec.overrides.get(t_name))
                        record = [i for i, r in enumerate(batch)
                                  if spec.save_flights or r.launch.index < FIGURE_LAUNCHES]
                        results = fly(tracker, plant, scenario, self.target, [r.trajectory for r in batch],
                                      [r.launch for r in batch], self.sim_config, record=record,
                                      seed=spec.seed)
                        rows = []
                        for rec, res in zip(batch, results):
                            rows.append({**self._row(p_name, t_name, scenario.name, rec),
                                         **flight_metrics(res, self.target, self.criteria)})
                            if res.log is not None:
                                write_flight(flights_dir / flight_filename(p_name, t_name, scenario.name,
                                                                           rec.launch.index), res.log)
                        writer.append(rows)
                        bar.update(len(batch))
                    bar.close()
        return self.out


def python_command() -> str:
    return " ".join(["perchbench"] + sys.argv[1:])


