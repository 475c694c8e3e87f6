"""The Python API: a benchmark run as a DataFrame, and one flight with its plan, log and metrics.

    import perchbench
    df = perchbench.run(planners=["minsnap", "collocation"], scenarios=["nominal", "mismatch"], n=20)
    flight = perchbench.fly("minsnap", "pd-geometric", scenario="mismatch")
    flight.log.plot(x="t", y=["x", "ref_x"])

Both go through the same code as the CLI (:class:`perchbench.harness.Harness`, :func:`perchbench.simulation.fly`),
so their numbers are the CLI's. Settings are keyword arguments named after their scope, as
``--set SCOPE.KEY=VALUE`` on the command line: ``minsnap={"body_rate_max_radps": 8}``,
``pd_geometric={"epsilon_m": 0.03}`` (an underscore stands for the hyphen), ``criteria={...}``,
``simulation={...}``. Docs and runnable examples: ``docs/api.md``.
"""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Sequence

from perchbench.errors import UserInputError
from perchbench.problem.launches import Launch


def _settings(settings: dict[str, Any]) -> dict[str, dict]:
    from perchbench.registry import planner_names, tracker_names
    known = set(planner_names()) | set(tracker_names())
    out = {}
    for scope, table in settings.items():
        name = scope.replace("_", "-") if scope.replace("_", "-") in known and scope not in known else scope
        if not isinstance(table, dict):
            raise UserInputError(f"setting '{scope}' must be a dict of KEY: VALUE, got {type(table).__name__}")
        out[name] = dict(table)
    return out


def run(planners: str | Sequence[str], trackers: str | Sequence[str] = ("pd-geometric",),
        scenarios: str | Sequence[str] = ("nominal",), n: int = 50, seed: int = 0, *,
        launches: str = "paper", vehicle: str = "default", surface: str = "wall", retime: str = "none",
        out: str | Path | None = None,
        force: bool = False, save_flights: bool = False, workers: int = 1, progress: bool = False,
        **settings) -> "pandas.DataFrame":  # noqa: F821
    """Fly every planner x tracker x scenario on the same ``n`` launches of ``seed``; returns the rows of
    ``results.csv`` as a typed DataFrame (:func:`perchbench.load`). ``out``: also keep the results
    folder there (summary, figures, flights); None: a temporary folder, removed afterwards. Trackers
    tied to another planner are skipped, as in ``compare``. ``surface``: a preset (``wall``, ``floor``,
    ``incline-60``, ...) or a surface TOML file (:mod:`perchbench.problem.surface`)."""
    from perchbench.harness import Harness, RunSpec
    from perchbench.results_schema import load

    as_list = lambda v: [v] if isinstance(v, str) else list(v)  # noqa: E731
    scratch = None
    if out is None:
        scratch = Path(tempfile.mkdtemp(prefix="perchbench-"))
        out = scratch / "run"
    try:
        spec = RunSpec(planners=as_list(planners), trackers=as_list(trackers), scenarios=as_list(scenarios), n=n,
                       seed=seed, launches=launches, vehicle=vehicle, surface=surface, out=Path(out), force=force,
                       save_flights=save_flights, overrides=_settings(settings), progress=progress, workers=workers,
                       retime=retime, skip_incompatible=True, command="perchbench.run(...)")
        folder = Harness(spec).run()
        if scratch is None:
            from perchbench.reports.markdown import build_report
            build_report(folder)
        return load(folder)
    finally:
        if scratch is not None:
            shutil.rmtree(scratch, ignore_errors=True)


@dataclass
class Flight:
    """One flown launch.

    Attributes:
        launch: the initial state; plan: the planner's Trajectory (None if planning failed);
        metrics: the result row (the columns of ``results.csv``); log: a DataFrame with one row per plant
        step (the flight-CSV columns, ``docs/results.md``; None if planning failed); result: the raw
        :class:`perchbench.simulation.FlightResult`.
    """

    launch: Launch
    plan: Any
    metrics: dict
    log: Any
    result: Any


def suite(name: str, planners: str | Sequence[str] | None = None, trackers: str | Sequence[str] | None = None, *,
          out: str | Path | None = None, n: int | None = None, workers: int = 1, progress: bool = False,
          **settings):
    """Fly the benchmark suite ``name`` (a preset of ``perchbench suite list`` or a suite TOML file) with
    ``planners`` and ``trackers`` (default: all, and every tracker that needs no specific planner) into
    ``out`` (default: a temporary folder; an existing suite folder is resumed) and return its leaderboard
    (``reports.leaderboard.COLUMNS``, one row per planner x tracker). ``n`` other than the suite's marks the
    run unofficial; ``settings`` as in :func:`run` (planner and tracker scopes only)."""

    from perchbench.registry import default_tracker_names, planner_names
    from perchbench.reports.leaderboard import build_leaderboard
    from perchbench.suites import SuiteRun, load_suite, run_suite

    overrides = _settings(settings)
    bad = sorted(set(overrides) & {"criteria", "simulation", "replan", "retime"})
    if bad:
        raise UserInputError(f"suite: {bad[0]} settings would change the suite's protocol; only planner and tracker "
                             "settings may be given")
    names = lambda v: [v] if isinstance(v, str) else list(v)  # noqa: E731
    folder = Path(out) if out is not None else Path(tempfile.mkdtemp(prefix="perchbench-suite-"))
    run = SuiteRun(suite=load_suite(name), out=folder, n=n, overrides=overrides, workers=workers, progress=progress,
                   planners=names(planners) if planners else planner_names(),
                   trackers=names(trackers) if trackers else default_tracker_names())
    return build_leaderboard([run_suite(run)])[0]


def fly(planner: str, tracker: str = "pd-geometric", launch: Launch | int | None = None, scenario: str = "nominal",
        vehicle: str = "default", seed: int = 0, *, launches: str = "paper", surface: str = "wall",
        n: int | None = None, **settings) -> Flight:
    """Plan and fly one launch. ``launch``: a :class:`Launch`, an index into the ``launches`` set of ``n``
    launches drawn with ``seed``, or None for its first launch. A launch depends on the size of the set
    it is drawn in (:meth:`perchbench.problem.launches.LaunchSet.generate`): pass a run's ``--n`` as ``n`` to fly
    the launch of its row ``launch``; None draws a set of ``launch + 1``. ``surface`` as in :func:`run`
    (the launches drawn in front of it). Settings as in :func:`run`
    (``replan={"hz": 25}`` replans during the flight, ``docs/replanning.md``)."""
    import numpy as np
    import pandas as pd

    from perchbench.config import merge_config
    from perchbench.harness import FEASIBILITY_MARGIN, base_row, plan_launches
    from perchbench.problem.launches import load_launch_set
    from perchbench.problem.surface import load_surface
    from perchbench.metrics import SuccessCriteria, flight_metrics
    from perchbench.registry import planner_class, tracker_class
    from perchbench.replanning import Replanner, ReplanSettings
    from perchbench.results import FLIGHT_COLUMNS, flight_table
    from perchbench.problem.scenario import load_scenario
    from perchbench.simulation import SimulationConfig
    from perchbench.simulation import fly as fly_batch
    from perchbench.problem.vehicle import load_vehicle
    from perchbench.work_units import replan_function

    overrides = _settings(settings)
    veh = load_vehicle(vehicle)
    launch_set = load_launch_set(launches).on_surface(load_surface(surface))
    target = launch_set.target
    if launch is None or isinstance(launch, (int, np.integer)):
        index = 0 if launch is None else int(launch)
        if index < 0:
            raise UserInputError(f"launch index must be >= 0, got {index}")
        size = index + 1 if n is None else int(n)
        if index >= size:
            raise UserInputError(f"launch index {index} is not in a set of n = {size} launches; allowed: 0 to {size - 1}")
        launch = launch_set.generate(size, seed)[index]
    sc = load_scenario(scenario)
    plan_obj = planner_class(planner)(veh, target, overrides.get(planner))
    track = tracker_class(tracker)(veh, target, overrides.get(tracker))
    criteria = SuccessCriteria.from_overrides(overrides.get("criteria"))
    sim = SimulationConfig(**merge_config(asdict(SimulationConfig()), overrides.get("simulation"), "simulation"))
    plan_obj.setup()
    record = plan_launches(plan_obj, [launch], veh, FEASIBILITY_MARGIN, target=target, seed=seed)[0]  # as in a run
    base = base_row(planner, tracker, sc.name, seed, record, target)
    if record.trajectory is None:
        return Flight(launch, None, {**base, "success": False, "reason": "plan_failed"}, None, None)
    replanning = ReplanSettings.from_overrides(overrides.get("replan"))
    replanner = (Replanner(replanning, replan_function(plan_obj, veh, None), veh, target,
                           planner_stop_time_s=plan_obj.replan_stop_time_s) if replanning.enabled else None)
    result = fly_batch(track, sc.plant_vehicle(veh), sc, target, [record.trajectory], [launch], sim, record=[0],
                       seed=seed, replanner=replanner)[0]
    metrics = {**base, **flight_metrics(result, target, criteria)}
    log = pd.DataFrame(flight_table(result.log), columns=list(FLIGHT_COLUMNS))
    return Flight(launch, record.trajectory, metrics, log, result)
