"""The compiled closed loop (perchbench/compiled_flight.py) against the numpy loop it replaces: the same
flights, flight by flight, for both trackers, every scenario, surfaces, settings and outcomes."""

import dataclasses
import functools
from pathlib import Path

import numpy as np
import pytest

from perchbench import compiled_flight
from perchbench.problem.launches import load_launch_set
from perchbench.problem.scenario import load_scenario
from perchbench.problem.surface import load_surface
from perchbench.problem.vehicle import load_vehicle
from perchbench.registry import planner_class, tracker_class
from perchbench.simulation import SimulationConfig, fly

TOL = 1e-9
RECORD = (0, 2)


@functools.lru_cache(maxsize=None)
def _plans(planner: str, surface: str = "wall", vehicle: str = "default", n: int = 5, seed: int = 4):
    v = load_vehicle(vehicle)
    ls = load_launch_set("paper").on_surface(load_surface(surface))
    p = planner_class(planner)(v, ls.target)
    p.setup()
    launches = ls.generate(n, seed)
    return v, ls.target, [p.plan(la) for la in launches], launches


def _both(tracker: str, scenario: str, plans, config=SimulationConfig(), overrides=None, seed: int = 9,
          vehicle=None, record=RECORD):
    v, target, trajectories, launches = plans
    v = vehicle or v
    sc = load_scenario(scenario)
    out = []
    for compiled in (False, True):
        tr = tracker_class(tracker)(v, target, overrides)
        cfg = dataclasses.replace(config, compiled_loop=compiled)
        out.append(fly(tr, sc.plant_vehicle(v), sc, target, trajectories, launches, cfg, record=record, seed=seed))
    return out


def _assert_same(reference, compiled):
    assert len(reference) == len(compiled)
    for a, b in zip(reference, compiled):
        assert a.outcome == b.outcome
        assert abs(a.time_s - b.time_s) < TOL
        for name in ("position_m", "velocity_mps", "rotation", "body_rate_radps"):
            np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=0, atol=TOL)
        assert abs(a.tracking_rms_m - b.tracking_rms_m) < TOL
        assert (a.log is None) == (b.log is None)
        if a.log is not None:
            np.testing.assert_array_equal(b.log.t_s, a.log.t_s)
            np.testing.assert_array_equal(b.log.stage, a.log.stage)
            np.testing.assert_array_equal(b.log.plan, a.log.plan)
            np.testing.assert_array_equal(b.log.ref_position_m, a.log.ref_position_m)
            for name in ("state", "thrust_n", "produced_thrust_n"):
                np.testing.assert_allclose(getattr(b.log, name), getattr(a.log, name), rtol=0, atol=TOL)


@pytest.mark.parametrize("tracker", ["se3", "pd-geometric"])
@pytest.mark.parametrize("scenario", ["nominal", "mismatch", "severe", "wind", "latency", "noise"])
def test_every_scenario_flies_the_numpy_flights(tracker, scenario):
    _assert_same(*_both(tracker, scenario, _plans("minsnap")))


@pytest.mark.parametrize("tracker", ["se3", "pd-geometric"])
@pytest.mark.parametrize("planner", ["rl", "collocation"])
def test_plans_with_their_own_attitude_fly_the_numpy_flights(tracker, planner):
    _assert_same(*_both(tracker, "mismatch", _plans(planner, n=3)))


@pytest.mark.parametrize("tracker", ["se3", "pd-geometric"])
@pytest.mark.parametrize("planner,surface", [("minsnap", "floor"), ("minsnap", "overhang-120"),
                                             ("collocation", "incline-60"), ("collocation", "ceiling")])
def test_surfaces_fly_the_numpy_flights(tracker, planner, surface):
    reference, compiled = _both(tracker, "nominal", _plans(planner, surface, n=3))
    assert any(r.outcome == "contact" for r in reference)
    _assert_same(reference, compiled)


@pytest.mark.parametrize("tracker,overrides", [
    ("se3", {"perch_turn": "step"}), ("se3", {"saturation_priority": "thrust"}),
    ("se3", {"rate_feedforward": False, "reexpress_reference_rate": False}),
    ("se3", {"perch_rate_feedforward": False, "switch_window_s": 0.0}),
    ("pd-geometric", {"perch_turn": "step", "desired_attitude": "heading"}),
    ("pd-geometric", {"perch_thrust": "norm", "angular_acceleration_feedforward": False}),
    ("pd-geometric", {"reexpress_reference_rate": False, "saturation_priority": "thrust"}),
    ("pd-geometric", {"gains": "manual", "derivative_filter_hz": 0.0}),
    ("pd-geometric", {"perch_rate_feedforward": False, "use_plan_attitude": False}),
])
def test_tracker_settings_fly_the_numpy_flights(tracker, overrides):
    _assert_same(*_both(tracker, "mismatch", _plans("rl", n=3), overrides=overrides))


@pytest.mark.parametrize("tracker", ["se3", "pd-geometric"])
def test_other_vehicles_and_the_euler_step_fly_the_numpy_flights(tracker):
    _assert_same(*_both(tracker, "mismatch", _plans("minsnap", vehicle="crazyflie", n=3)))
    _assert_same(*_both(tracker, "nominal", _plans("minsnap", n=3), config=SimulationConfig(integrator="euler")))
    v = load_vehicle("default")  # a full inertia tensor: the body torque's general branch
    inertia = v.inertia_kgm2 + np.array([[0.0, 1e-4, -5e-5], [1e-4, 0.0, 2e-5], [-5e-5, 2e-5, 0.0]])
    _assert_same(*_both(tracker, "nominal", _plans("minsnap", n=3), vehicle=dataclasses.replace(v, inertia_kgm2=inertia)))


@pytest.mark.filterwarnings("ignore:policy .* was trained for vehicle 'default'")
@pytest.mark.parametrize("tracker", ["se3", "pd-geometric"])
@pytest.mark.parametrize("planner", ["minsnap", "rl"])
def test_a_vehicle_whose_motors_lag_flies_the_numpy_flights(tracker, planner):
    # the feed-forward's motor-lag lead (perchbench/staged_tracking.py) on the flown vehicle's own lag
    plans = _plans(planner, vehicle=str(Path(__file__).parents[1] / "benchmarks/vehicles/light_lag.toml"), n=3)
    assert plans[0].motor_time_constant_s > 0
    _assert_same(*_both(tracker, "nominal", plans))
    _assert_same(*_both(tracker, "mismatch", plans, overrides={"motor_lag_feedforward": False}))


@pytest.mark.parametrize("outcome,config", [
    ("timeout", SimulationConfig(max_time_s=0.3)), ("diverged", SimulationConfig(diverge_distance_m=0.3)),
    ("spin", SimulationConfig(diverge_body_rate_radps=0.2))])
def test_every_end_of_a_flight_is_the_numpy_one(outcome, config):
    reference, compiled = _both("se3", "severe", _plans("minsnap", n=3), config=config, record=(0, 1, 2))
    assert {r.outcome for r in reference} == {outcome}
    _assert_same(reference, compiled)


def test_the_floor_is_the_numpy_one():
    v, target, trajectories, launches = _plans("minsnap", n=3)
    high = dataclasses.replace(target, floor_z_m=max(la.position_m[2] for la in launches) - 0.05)
    reference, compiled = _both("pd-geometric", "nominal", (v, high, trajectories, launches), record=(0, 1, 2))
    assert "floor" in {r.outcome for r in reference}
    _assert_same(reference, compiled)


def test_a_flight_does_not_depend_on_its_batch():
    v, target, trajectories, launches = _plans("minsnap")
    _, batch = _both("se3", "noise", (v, target, trajectories, launches), record=())
    for i in (1, 3):
        _, alone = _both("se3", "noise", (v, target, trajectories[i:i + 1], launches[i:i + 1]), record=())
        np.testing.assert_array_equal(alone[0].position_m, batch[i].position_m)


def test_subclasses_and_replanning_keep_the_numpy_loop(monkeypatch):
    from perchbench.trackers.se3 import SE3Tracker

    class Custom(SE3Tracker):
        pass

    v, target, trajectories, launches = _plans("minsnap", n=2)
    assert compiled_flight.supports(tracker_class("se3")(v, target), None)
    assert compiled_flight.supports(tracker_class("pd-geometric")(v, target), None)
    assert not compiled_flight.supports(Custom(v, target), None)
    assert not compiled_flight.supports(tracker_class("se3")(v, target), object())
    assert not compiled_flight.supports(tracker_class("policy")(v, target), None)
    assert not compiled_flight.supports(tracker_class("se3")(v, target), None, 64, 10 ** 6)  # traces too large
    assert compiled_flight.flies(tracker_class("se3")) and compiled_flight.flies(tracker_class("pd-geometric"))
    assert not compiled_flight.flies(Custom) and not compiled_flight.flies(tracker_class("policy"))
    monkeypatch.setattr(compiled_flight, "fly_batch", lambda *a, **k: pytest.fail("compiled loop used"))
    sc = load_scenario("nominal")
    fly(Custom(v, target), v, sc, target, trajectories, launches, SimulationConfig())
    fly(tracker_class("se3")(v, target), v, sc, target, trajectories, launches, SimulationConfig(compiled_loop=False))


def test_compiled_loop_setting_is_checked():
    from perchbench.errors import UserInputError

    with pytest.raises(UserInputError, match="compiled_loop"):
        SimulationConfig(compiled_loop="yes")
