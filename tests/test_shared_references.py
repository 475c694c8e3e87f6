"""The references a work unit shares between its (tracker, scenario) flights: the same numbers as
tabulating per flight, built once, never shared with a flight that replans."""

import numpy as np

from perchbench.problem.launches import load_launch_set
from perchbench.problem.scenario import load_scenario
from perchbench.problem.vehicle import load_vehicle
from perchbench.reference import ReferenceTable, SharedReferences
from perchbench.registry import planner_class, tracker_class
from perchbench.simulation import SimulationConfig, fly


def _plans(n=3):
    v = load_vehicle("default")
    ls = load_launch_set("paper")
    p = planner_class("minsnap")(v, ls.target)
    p.setup()
    launches = ls.generate(n, 2)
    return v, ls.target, [p.plan(la) for la in launches], launches


def test_a_shared_table_is_the_table_built_once():
    v, _, plans, _ = _plans()
    shared = SharedReferences()
    first = shared.table(plans, v, 0.002, 3.0, True)
    fresh = ReferenceTable.build(plans, v, 0.002, 3.0, use_plan_attitude=True)
    for name in ("position_m", "attitude", "body_rate_radps", "body_accel_radps2", "end_attitude", "duration_s"):
        np.testing.assert_array_equal(getattr(first, name), getattr(fresh, name))
    assert shared.table(list(plans), v, 0.002, 3.0, True) is first  # the same plans in a new list
    assert shared.table(plans, v, 0.002, 3.5, True) is not first  # another horizon
    assert shared.table(plans[::-1], v, 0.002, 3.0, True) is not first  # other plans: built afresh
    t = np.arange(10) * 0.01
    np.testing.assert_array_equal(shared.positions(plans, t), np.stack([p.sample(t).position_m for p in plans]))


def test_flights_with_shared_references_are_the_flights_without():
    v, target, plans, launches = _plans()
    shared = SharedReferences()
    for tracker in ("se3", "pd-geometric"):
        for name in ("nominal", "mismatch"):
            sc = load_scenario(name)
            a = fly(tracker_class(tracker)(v, target), sc.plant_vehicle(v), sc, target, plans, launches,
                    SimulationConfig(), shared=shared)
            b = fly(tracker_class(tracker)(v, target), sc.plant_vehicle(v), sc, target, plans, launches,
                    SimulationConfig())
            for x, y in zip(a, b):
                assert x.outcome == y.outcome and x.time_s == y.time_s and x.tracking_rms_m == y.tracking_rms_m
                np.testing.assert_array_equal(x.position_m, y.position_m)
    assert len(shared._tables) == 1  # both trackers, both scenarios: one table


def test_a_flight_that_replans_tabulates_its_own(monkeypatch):
    from perchbench.replanning import Replanner, ReplanSettings
    from perchbench.work_units import replan_function

    v, target, plans, launches = _plans(2)
    planner = planner_class("minsnap")(v, target)
    planner.setup()
    shared = SharedReferences()
    monkeypatch.setattr(shared, "table", lambda *a, **k: (_ for _ in ()).throw(AssertionError("shared")))
    monkeypatch.setattr(shared, "positions", lambda *a, **k: (_ for _ in ()).throw(AssertionError("shared")))
    replanner = Replanner(ReplanSettings(hz=10.0), replan_function(planner, v, None), v, target)
    sc = load_scenario("nominal")
    fly(tracker_class("se3")(v, target), v, sc, target, plans, launches, SimulationConfig(), replanner=replanner,
        shared=shared)
