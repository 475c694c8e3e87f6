"""Closed-loop replanning (perchbench.replanning): replans from the exact reference reproduce the plan's
remainder for every planner, the latency model delays each switch by exactly L, overruns are counted, the
tracker's command does not jump at a switch, and the results do not depend on workers, batching or a
SIGKILL + resume."""

from __future__ import annotations

import csv
import json
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from perchbench.cli import main
from perchbench.problem.launches import load_launch_set
from perchbench.model import State
from perchbench.planning import PlanFailed, Planner
from perchbench.registry import planner_class, tracker_class
from perchbench.replanning import (ReplanSettings, Replanner, parse_latency, predicted_state,
                                   reference_kinematics, reference_state)
from perchbench.results import TIMING_COLUMNS, read_flight, read_results
from perchbench.problem.scenario import load_scenario
from perchbench.simulation import SimulationConfig, fly
from perchbench.trajectory import ShiftedTrajectory
from perchbench.problem.vehicle import load_vehicle
from perchbench.errors import UserInputError
from run_helpers import kill_after_lines

VEHICLE = load_vehicle("default")
LAUNCHES = load_launch_set("paper")
TARGET = LAUNCHES.target


def _rows(path: Path) -> list[dict]:
    with path.open(newline="") as fh:
        return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in csv.DictReader(fh)]


# ------------------------------------------------------------------------------------ settings
def test_settings_defaults_and_checks():
    s = ReplanSettings.from_overrides(None)
    assert (s.hz, s.latency, s.start, s.enabled, s.deterministic) == (0.0, "period", "measured", False, True)
    assert ReplanSettings.from_overrides({"hz": "20"}).period_s == pytest.approx(0.05)
    assert ReplanSettings.from_overrides({"hz": 20, "latency": "0.015"}).latency_s(0.3) == pytest.approx(0.015)
    assert ReplanSettings.from_overrides({"hz": 20, "latency": "measured"}).latency_s(0.3) == 0.3
    assert not ReplanSettings.from_overrides({"hz": 20, "latency": "measured"}).deterministic
    assert parse_latency("0.020") == "0.02" and parse_latency("period") == "period"
    for bad in ({"hz": -1}, {"hz": 1e4}, {"latency": "soon"}, {"latency": "-0.1"}, {"start": "guess"},
                {"stop_distance_m": -1}, {"stop_time_s": -0.1}, {"stop_time_s": "soon"}, {"rate": 3}):
        with pytest.raises(UserInputError):
            ReplanSettings.from_overrides(bad)


@pytest.mark.parametrize("argv, words", [
    (["--replan", "-5"], "--replan"),
    (["--replan", "fast"], "--replan"),
    (["--replan-latency", "soon"], "--replan-latency"),
    (["--replan", "10", "--set", "replan.start=guess"], "start"),
    (["--replan", "600"], "control rate"),
])
def test_bad_replan_input_is_one_line(argv, words, tmp_path, capsys):
    try:
        code = main(["run", "--planner", "minsnap", "--n", "1", "--quiet", "--out", str(tmp_path / "r"), *argv])
    except SystemExit as stop:  # a flag argparse refuses
        code = stop.code
    err = capsys.readouterr().err
    assert code == 2 and words in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "r").exists()


def test_a_tracker_that_cannot_switch_plans_is_refused(monkeypatch, tmp_path, capsys):
    from perchbench import harness
    from perchbench.tracking import Tracker

    class Frozen(Tracker):
        name = "frozen"

        def reset(self, trajectories, launches, horizon_s):
            pass

        def command(self, t_s, state):
            return np.full((state.n, 4), VEHICLE.hover_thrust_n / 4)

    assert not Frozen.can_switch_plans() and tracker_class("pd-geometric").can_switch_plans()
    real = harness.tracker_class
    monkeypatch.setattr(harness, "tracker_class", lambda name: Frozen if name == "frozen" else real(name))
    code = main(["run", "--planner", "minsnap", "--tracker", "frozen", "--n", "1", "--replan", "10", "--quiet",
                 "--out", str(tmp_path / "r")])
    assert code == 2 and "cannot switch plans" in capsys.readouterr().err


# ------------------------------------------------------------------------------------ planners
def _setup(name: str, config: dict | None = None):
    if name == "template":  # the plug-in template, as a third party would register it
        from perchbench.planners.template import QuinticPlanner as cls
    else:
        cls = planner_class(name)
    planner = cls(VEHICLE, TARGET, config)
    planner.setup()
    return planner


@pytest.mark.parametrize("name, config, tol_m", [
    ("minsnap", None, 1e-9),
    ("rl", {"aim_corrections": 0}, 5e-6),
    ("rl", None, 2e-3),
    ("collocation", {"replan_intervals": 0, "ipopt_tol": 1e-10, "replan_ipopt_max_iter": 50}, 1.5e-2),
    ("collocation", {"replan_intervals": 0}, 3.5e-2),
    ("collocation", None, 6e-2),
])
def test_a_replan_from_the_reference_reproduces_the_remainder(name, config, tol_m):
    """From the plan's own state at a replan time (a knot of the rl rollout), each planner's replan is the
    rest of its plan. minsnap exactly (same arrival, same boundary values); rl, when the rollout is not
    re-aimed, on its knots exactly and to 1e-6 m inside its first 10 ms (a rollout's first knot takes
    its command as the thrust, not the mean over both sides; re-aiming from the new start may improve
    the aim a little); collocation on the launch grid (``replan_intervals = 0``), solved to a tight
    tolerance, to the error of its transcription on a grid of the same number of intervals over the
    shorter horizon, and at its defaults (tolerance 1e-3, where the flat final-time direction alone moves
    the plan by cm; at most 3 iterations) to 3.5 cm; on the replans' coarser grid (the default, 20
    intervals) to the difference between the two transcriptions, largest early in the flight (5.6 cm at
    a fifth of the plan, 0.6 cm at three fifths)."""
    planner = _setup(name, config)
    for launch in LAUNCHES.generate(3, 11):
        plan = ShiftedTrajectory(planner.plan(launch), 0.0)
        for t0 in np.round(plan.duration * np.array([0.2, 0.6]), 2):  # on the rl rollout's 10 ms knots
            new = ShiftedTrajectory(planner.replan(reference_state(VEHICLE, plan, t0), t0, plan), t0)
            t = np.linspace(t0, min(plan.duration, new.duration), 200)
            assert new.duration == pytest.approx(plan.duration, abs=1e-6 if tol_m < 1e-5 else 5e-3)
            np.testing.assert_allclose(new.sample(t).position_m, plan.sample(t).position_m, rtol=0, atol=tol_m)


def test_the_default_replan_plans_from_the_state_as_from_a_launch():
    """A planner that does not override ``replan`` (the template) replans without extra code."""
    from perchbench.problem.launches import Launch

    planner = _setup("template")
    plan = ShiftedTrajectory(planner.plan(LAUNCHES.generate(1, 11)[0]), 0.0)
    x = reference_state(VEHICLE, plan, 0.3)
    new = planner.replan(x, 0.3, plan)
    direct = planner.plan(Launch.from_state(-1, x))
    t = np.linspace(0, new.duration, 50)
    np.testing.assert_array_equal(new.sample(t).position_m, direct.sample(t).position_m)
    np.testing.assert_allclose(new.sample(0.0).position_m, x[0:3], atol=1e-12)


def test_collocation_replans_warm_start_fast_and_keep_their_first_command():
    """The warm start (the previous solution shifted in time, its multipliers) needs a few iterations; the
    first command of a replan is the previous plan's command there, so its acceleration carries on."""
    planner = _setup("collocation", {"replan_fix_first_command": True, "replan_intervals": 0})
    launch = LAUNCHES.generate(2, 11)[1]
    plan = ShiftedTrajectory(planner.plan(launch), 0.0)
    cold_iterations = planner.last_solution.iterations
    t0 = 0.3
    new = ShiftedTrajectory(planner.replan(reference_state(VEHICLE, plan, t0), t0, plan), t0)
    assert planner.last_solution.guess == "warm"
    assert planner.last_solution.iterations <= max(3, cold_iterations // 3)
    old_u = plan.plan.warm_start["solution"].control(np.array([t0]))[0]
    np.testing.assert_allclose(new.plan.warm_start["solution"].controls[0], old_u, atol=1e-9)
    np.testing.assert_allclose(new.sample(t0).acceleration_mps2, plan.sample(t0).acceleration_mps2, atol=5e-3)


def test_a_planner_stops_its_replans_at_its_own_stop_time():
    """collocation declares how long before contact its replans stop (its pitch-up), the replanner takes
    the larger of that and ``replan.stop_time_s``; a planner without the setting declares 0."""
    from perchbench import api

    assert planner_class("minsnap")(VEHICLE, TARGET).replan_stop_time_s == 0.0
    assert planner_class("collocation")(VEHICLE, TARGET).replan_stop_time_s == 1.2
    with pytest.raises(UserInputError, match="replan_stop_time_s"):
        planner_class("collocation")(VEHICLE, TARGET, {"replan_stop_time_s": -1.0})
    replans = {}
    for stop in (1.2, 10.0):  # no flight has 10 s left after its first replan tick
        flight = api.fly("collocation", "pd-geometric", 0, "mismatch", seed=11, n=1,
                         replan={"hz": 10, "stop_distance_m": 0.0}, collocation={"replan_stop_time_s": stop})
        replans[stop] = flight.metrics["replans"]
    assert replans[1.2] > 0 and replans[10.0] == 0, replans


def test_collocation_replans_on_their_own_coarser_grid():
    """With ``replan_intervals`` (default 20) the replans solve a second NLP beside the launch NLP (40
    intervals). A flight's first replan starts from the launch plan, whose multipliers belong to the
    other grid: IPOPT's normal mode from the shifted plan, within ``replan_first_ipopt_max_iter``; the
    next replan continues on the replans' grid in warm-start mode, in at most
    ``replan_ipopt_max_iter`` iterations; both start where the state is and keep the arrival time."""
    planner = _setup("collocation")
    assert (planner.grid.n, planner.replan_grid.n) == (40, 20)
    assert planner.replan_grid.n_variables < 0.55 * planner.grid.n_variables
    plan = ShiftedTrajectory(planner.plan(LAUNCHES.generate(2, 11)[1]), 0.0)
    assert plan.plan.warm_start["grid"] == 40 and planner.last_solution.intervals == 40
    x = reference_state(VEHICLE, plan, 0.3)
    x[0:3] += [0.0, 0.01, -0.01]
    first = ShiftedTrajectory(planner.replan(x, 0.3, plan), 0.3)
    assert planner.last_solution.guess == "warm (from the launch grid)"
    assert planner.last_solution.intervals == 20 and first.plan.warm_start["grid"] == 20
    assert 3 < planner.last_solution.iterations <= 10
    np.testing.assert_allclose(first.sample(0.3).position_m, x[0:3], atol=1e-6)
    assert first.duration == pytest.approx(plan.duration, abs=1e-9)
    y = reference_state(VEHICLE, first, 0.4)
    y[3:6] += [0.02, 0.0, 0.0]
    second = ShiftedTrajectory(planner.replan(y, 0.4, first), 0.4)
    assert planner.last_solution.guess == "warm" and planner.last_solution.intervals == 20
    assert planner.last_solution.iterations <= 3
    np.testing.assert_allclose(second.sample(0.4).velocity_mps, y[3:6], atol=1e-6)
    assert second.duration == pytest.approx(plan.duration, abs=1e-9)
    with pytest.raises(UserInputError, match="replan_intervals"):
        planner_class("collocation")(VEHICLE, TARGET, {"replan_intervals": 1})


def test_collocation_replan_at_its_iteration_cap_is_used_when_feasible():
    """A warm replan from a state off the plan, stopped after one IPOPT iteration: with
    ``replan_accept_feasible`` its iterate is the plan when it meets every constraint to
    ``replan_solution_tolerance`` (re-evaluated: the Solution's violation) and, with
    ``replan_dual_tolerance > 0``, IPOPT's dual infeasibility there is within that; the plan starts at
    the state. Without it, or with a tolerance the iterate misses, the replan fails."""
    config = {"replan_ipopt_max_iter": 1, "replan_solution_tolerance": 1e-2, "replan_intervals": 0,
              "replan_dual_tolerance": 0.0}
    planner = _setup("collocation", config)
    plan = ShiftedTrajectory(planner.plan(LAUNCHES.generate(2, 11)[1]), 0.0)
    x = reference_state(VEHICLE, plan, 0.3)
    x[0:3] += [0.0, 0.01, -0.01]
    x[3:6] += [0.02, 0.0, 0.0]
    new = planner.replan(x, 0.3, plan)
    solution = planner.last_solution
    assert solution.status == "Maximum_Iterations_Exceeded (feasible iterate)" and solution.iterations == 1
    assert 0.0 < solution.max_violation <= 1e-2
    np.testing.assert_allclose(new.sample(0.0).position_m, x[0:3], atol=1e-2)
    dual = planner._last_dual_infeasibility()
    assert 0.0 < dual < np.inf
    for strict, words in (({**config, "replan_accept_feasible": False}, "Maximum_Iterations_Exceeded"),
                          ({**config, "replan_solution_tolerance": 1e-9}, "constraint violation"),
                          ({**config, "replan_dual_tolerance": 0.5 * dual}, "dual infeasibility")):
        planner = _setup("collocation", strict)
        plan = ShiftedTrajectory(planner.plan(LAUNCHES.generate(2, 11)[1]), 0.0)
        with pytest.raises(PlanFailed, match=words):
            planner.replan(x, 0.3, plan)
    planner = _setup("collocation", {**config, "replan_dual_tolerance": 2.0 * dual})  # within the limit: used
    plan = ShiftedTrajectory(planner.plan(LAUNCHES.generate(2, 11)[1]), 0.0)
    assert planner.replan(x, 0.3, plan) is not None and planner.last_solution.iterations == 1


def test_minsnap_replan_keeps_the_arrival_or_fails():
    planner = _setup("minsnap")
    plan = ShiftedTrajectory(planner.plan(LAUNCHES.generate(1, 11)[0]), 0.0)
    with pytest.raises(PlanFailed, match="to go"):
        planner.replan(reference_state(VEHICLE, plan, plan.duration - 0.05), plan.duration - 0.05, plan)
    x = reference_state(VEHICLE, plan, 0.5)
    x[0:3] += [0.0, 0.03, -0.02]  # off the plan: the replan corrects it by the same arrival
    new = planner.replan(x, 0.5, plan)
    assert 0.5 + new.duration == pytest.approx(plan.duration)
    np.testing.assert_allclose(new.sample(0.0).position_m, x[0:3], atol=1e-9)


@pytest.mark.parametrize("name", ["minsnap", "rl"])  # attitude from flatness; the plan's own attitude
def test_predicted_state_carries_the_measurement_along_the_plan(name):
    planner = _setup(name)
    plan = ShiftedTrajectory(planner.plan(LAUNCHES.generate(1, 11)[0]), 0.0)
    x = reference_state(VEHICLE, plan, 0.4)
    p, v, r, w = reference_kinematics(VEHICLE, plan, np.array([0.4, 0.5]))
    for k, t in enumerate((0.4, 0.5)):
        y = reference_state(VEHICLE, plan, t)
        np.testing.assert_allclose(np.concatenate([p[k], v[k], r[k].ravel(), w[k]]), y[0:18], atol=1e-12)
    assert np.array_equal(predicted_state(VEHICLE, plan, x, 0.4, 0.4), x)
    np.testing.assert_allclose(predicted_state(VEHICLE, plan, x, 0.4, 0.5)[0:18],
                               reference_state(VEHICLE, plan, 0.5)[0:18], atol=1e-9)  # motors: kept
    off = x.copy()
    off[0:3] += 0.01
    np.testing.assert_allclose(predicted_state(VEHICLE, plan, off, 0.4, 0.5)[0:3],
                               reference_state(VEHICLE, plan, 0.5)[0:3] + 0.01, atol=1e-9)


# ------------------------------------------------------------------------------------ latency, overruns
class _ShiftedCopy(Planner):
    """Replans by returning the rest of the previous plan (the reference it would have flown anyway)."""

    name = "copy"

    def plan(self, launch):
        raise AssertionError("not used")

    def replan(self, state, t_s, previous):
        return _Rest(previous, t_s)


class _Rest(ShiftedTrajectory):
    def __init__(self, previous, t_s):
        super().__init__(previous, -t_s)  # its own t = 0 at flight time t_s


def _fly_with(plan_function, settings: ReplanSettings | None, n: int = 2, scenario: str = "nominal",
              tracker="pd-geometric", clock=time.perf_counter, record=(), planner_stop_time_s=0.0):
    minsnap = _setup("minsnap")
    launches = LAUNCHES.generate(n, 11)
    plans = [minsnap.plan(la) for la in launches]
    sc = load_scenario(scenario)
    replanner = (None if settings is None else
                 Replanner(settings, plan_function, VEHICLE, TARGET, clock=clock,
                           planner_stop_time_s=planner_stop_time_s))
    tr = tracker_class(tracker)(VEHICLE, TARGET)
    res = fly(tr, sc.plant_vehicle(VEHICLE), sc, TARGET, plans, launches, SimulationConfig(), record=record,
              replanner=replanner)
    return res, plans


@pytest.mark.parametrize("latency, expected_s", [("period", 0.1), ("0.036", 0.036), ("0.0", 0.0)])
def test_the_switch_is_delayed_by_exactly_the_latency(latency, expected_s):
    """A plan started at t takes over at the first control tick at or after t + L (ticks every 2 ms)."""
    started = []

    def plan_function(state, t0, previous):
        started.append(t0)
        return _ShiftedCopy(VEHICLE, TARGET).replan(state, t0, previous)

    settings = ReplanSettings(hz=10.0, latency=latency, stop_distance_m=1.0, stop_time_s=0.0)  # replans from the first period on
    res, _ = _fly_with(plan_function, settings, n=1, record=[0])
    record = res[0].replans
    assert record.failures == 0 and len(record.times_ms) >= 10
    starts = 0.1 * np.arange(1, len(record.times_ms) + 1)
    tick = 0.002
    expected = np.ceil((starts + expected_s) / tick - 1e-9) * tick
    switches = np.array(record.switch_times_s)
    np.testing.assert_allclose(switches, expected[:len(switches)], atol=1e-12)
    assert len(switches) >= len(starts) - 1
    # the flight log marks every switch: its plan column steps by one there
    log = res[0].log
    steps = log.t_s[1:][np.diff(log.plan) == 1]
    np.testing.assert_allclose(steps, switches[switches < log.t_s[-1]], atol=1e-12)
    # the remainder of the same plan changes nothing: the flight is the one-shot flight
    one_shot = _fly_with(plan_function, None, n=1)[0][0]
    assert res[0].outcome == one_shot.outcome


def test_an_overrun_is_counted_when_the_planner_is_slow():
    def slow(state, t0, previous):
        time.sleep(0.012)  # the period is 10 ms
        return _ShiftedCopy(VEHICLE, TARGET).replan(state, t0, previous)

    res, _ = _fly_with(slow, ReplanSettings(hz=100.0, stop_distance_m=1.2, stop_time_s=0.0), n=1)
    record = res[0].replans
    assert record.overruns == len(record.times_ms) > 0
    assert min(record.times_ms) >= 12.0

    ticks = iter(np.arange(0.0, 1e3, 0.004))  # a clock that moves 4 ms per reading: each replan takes 4 ms

    def fast(state, t0, previous):
        return _ShiftedCopy(VEHICLE, TARGET).replan(state, t0, previous)

    res, _ = _fly_with(fast, ReplanSettings(hz=100.0, latency="measured", stop_distance_m=1.0, stop_time_s=0.0), n=1, clock=lambda: next(ticks))
    record = res[0].replans
    assert record.overruns == 0 and np.allclose(record.times_ms, 4.0)
    np.testing.assert_allclose(np.diff(record.switch_times_s), 0.01, atol=1e-12)  # 4 ms rounded up to 2 ticks


def test_a_failed_replan_keeps_the_plan_and_is_counted():
    calls = []

    def failing(state, t0, previous):
        calls.append(t0)
        raise PlanFailed("no plan from here")

    res, _ = _fly_with(failing, ReplanSettings(hz=10.0, stop_distance_m=1.0, stop_time_s=0.0), n=1)
    one_shot = _fly_with(failing, None, n=1)[0][0]
    record = res[0].replans
    assert record.failures == len(calls) > 0 and record.switch_times_s == []
    assert "no plan from here" in record.details
    assert res[0].outcome == one_shot.outcome and res[0].time_s == one_shot.time_s


def test_replans_stop_near_the_wall():
    res, _ = _fly_with(lambda s, t, p: _ShiftedCopy(VEHICLE, TARGET).replan(s, t, p),
                       ReplanSettings(hz=50.0, stop_distance_m=0.4, stop_time_s=0.0), n=2, record=[0, 1])
    for r in res:
        log = r.log
        for switch in r.replans.switch_times_s:  # each replan started one period before its switch
            k = int(np.searchsorted(log.t_s, switch - 0.02 - 1e-9))
            assert TARGET.point_m[0] - log.state[k, 0] >= 0.4
        assert TARGET.point_m[0] - log.state[-1, 0] < 0.4


@pytest.mark.parametrize("stop_time_s, planner_stop_time_s", [(0.3, 0.0), (0.8, 0.0), (0.3, 0.8), (0.8, 0.3)])
def test_replans_stop_before_the_plan_reaches_the_wall(stop_time_s, planner_stop_time_s):
    """No replan starts once the plan in effect ends (reaches the wall) in less than the larger of
    ``stop_time_s`` and the planner's own stop time; until then every replan tick starts one (the copy
    planner keeps the arrival time)."""
    started = []

    def plan_function(state, t0, previous):
        started.append((t0 - 0.02, previous.duration))  # the tick it started at, the arrival of the plan in effect
        return _ShiftedCopy(VEHICLE, TARGET).replan(state, t0, previous)

    res, plans = _fly_with(plan_function, ReplanSettings(hz=50.0, stop_distance_m=0.0, stop_time_s=stop_time_s), n=1,
                           planner_stop_time_s=planner_stop_time_s)
    arrival = plans[0].duration
    stop_time_s = max(stop_time_s, planner_stop_time_s)
    ticks = 0.02 * np.arange(1, 1000)
    due = ticks[arrival - ticks >= stop_time_s - 1e-9]
    t_started = np.array([t for t, _ in started])
    np.testing.assert_allclose(t_started, due, atol=1e-9)
    assert all(end - t >= stop_time_s - 1e-9 for t, end in started)


# ------------------------------------------------------------------------------------ the tracker's command
def _translated(plan: ShiftedTrajectory, offset_m) -> ShiftedTrajectory:
    """``plan`` moved by ``offset_m`` (3,): the same velocities and accelerations, another position."""

    class Translated(ShiftedTrajectory):
        def sample(self, t):
            from dataclasses import replace

            out = super().sample(t)
            return replace(out, position_m=out.position_m + np.asarray(offset_m, dtype=float))

    return Translated(plan.plan, 0.0)


@pytest.mark.parametrize("model", ["additive", "thrust_scaled"])
@pytest.mark.parametrize("tracker", ["pd-geometric", "se3"])
def test_no_jump_in_the_command_at_a_switch(tracker, model):
    """A new plan 4 cm away from the old one (the old plan translated) takes over at a tick: with the
    switch offset (either model) the command there is the command without the switch; without it, it
    jumps."""
    minsnap = _setup("minsnap")
    launch = LAUNCHES.generate(1, 11)[0]
    plan = ShiftedTrajectory(minsnap.plan(launch), 0.0)

    moved = _translated(plan, [0.0, 0.03, -0.0265])

    def commands(switch: bool, decay: float) -> np.ndarray:
        tr = tracker_class(tracker)(VEHICLE, TARGET, {"switch_offset_decay_s": decay,
                                                      "switch_offset_model": model})
        tr.reset([plan], [launch], 3.0)
        x = State(launch.state(VEHICLE)[None].copy())
        out = []
        for k in range(0, 50):
            t = k * 0.002
            if switch and k == 25:
                tr.switch_plan(0, moved, t, plan.duration + 1.0)
            out.append(tr.command(t, x))
        return np.array(out)

    base = commands(False, 1.0)
    smooth = commands(True, 1.0)
    np.testing.assert_allclose(smooth[25], base[25], atol=1e-9)
    np.testing.assert_allclose(smooth[:25], base[:25], atol=0)
    jumpy = commands(True, 0.0)
    assert np.max(np.abs(jumpy[25] - base[25])) > 0.05


@pytest.mark.parametrize("tracker", ["pd-geometric", "se3"])
def test_a_thrust_scaled_offset_turns_with_the_reference_thrust(tracker):
    """After a switch at t0 the thrust-scaled offset is (kappa f(t) + o_perp) exp(-(t - t0)/tau), with
    o(t0) = kappa f(t0) + o_perp split along the new reference's specific thrust f(t0) = a(t0) - g; the
    additive one is o(t0) exp(-(t - t0)/tau) whatever the reference does."""
    minsnap = _setup("minsnap")
    launch = LAUNCHES.generate(1, 11)[0]
    plan = ShiftedTrajectory(minsnap.plan(launch), 0.0)

    tau, t0 = 0.5, 0.05
    offsets = {}
    for model in ("additive", "thrust_scaled"):
        tr = tracker_class(tracker)(VEHICLE, TARGET, {"switch_offset_decay_s": tau, "switch_offset_model": model})
        tr.reset([plan], [launch], 3.0)
        tr.switch_plan(0, _translated(plan, [0.02, 0.03, -0.0265]), t0, plan.duration + 1.0)
        a0 = tr.table.acceleration_mps2[:, tr.table.index(t0)]
        at_switch = tr.acceleration_offset(t0, a0)[0]
        a_later = np.array([[-9.81, 0.0, -9.81]])  # the perch: specific thrust -g x
        offsets[model] = at_switch, tr.acceleration_offset(t0 + 0.3, a_later)[0], a0[0], a_later[0]
    o0, later, a0, a1 = offsets["additive"]
    np.testing.assert_allclose(offsets["thrust_scaled"][0], o0, atol=1e-12)  # the same at the switch
    assert np.linalg.norm(o0) > 1.0
    decay = np.exp(-0.3 / tau)
    np.testing.assert_allclose(later, o0 * decay, atol=1e-12)
    g = VEHICLE.gravity_vector
    f0, f1 = a0 - g, a1 - g
    kappa = o0 @ f0 / (f0 @ f0)
    expected = (kappa * f1 + o0 - kappa * f0) * decay
    np.testing.assert_allclose(offsets["thrust_scaled"][1], expected, atol=1e-12)
    assert abs(kappa) > 0.01 and np.linalg.norm(expected - later) > 0.05


# ------------------------------------------------------------------------------------ the harness
ARGS = ["compare", "--planners", "minsnap,rl", "--trackers", "pd-geometric", "--scenarios", "mismatch,severe",
        "--n", "4", "--seed", "3", "--replan", "25", "--quiet"]


@pytest.fixture(scope="module")
def replanned(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("replan") / "run"
    assert main(ARGS + ["--out", str(out), "--workers", "1", "--save-flights"]) == 0
    return out


def test_run_rows_columns_and_config(replanned):
    rows = read_results(replanned / "results.csv")
    assert len(rows) == 16
    flown = [r for r in rows if r["reason"] != "plan_failed"]
    assert sum(int(r["replans"]) > 0 for r in flown) >= len(flown) // 2  # launches near the wall need none
    for r in flown:
        if int(r["replans"]) > 0:
            assert float(r["replan_ms_median"]) > 0 and float(r["replan_ms_max"]) >= float(r["replan_ms_median"])
            assert int(r["replan_overruns"]) >= 0 and int(r["replan_failures"]) <= int(r["replans"])
        else:
            assert r["replan_ms_median"] == "" and int(r["replan_overruns"]) == 0
    config = json.loads((replanned / "config.json").read_text())
    assert config["replanning"]["hz"] == 25.0 and config["replanning"]["latency"] == "period"
    assert config["replanning"]["deterministic"] is True
    assert config["spec"]["overrides"]["replan"] == {"hz": 25.0}
    switched = [r for r in flown if int(r["replans"]) > int(r["replan_failures"])]
    r = switched[0]
    flight = read_flight(replanned / "flights" / f"{r['planner']}-pd-geometric-{r['scenario']}-{r['launch']}.csv")
    assert flight["plan"][0] == 0 and flight["plan"][-1] >= 1 and np.all(np.diff(flight["plan"]) >= 0)


def test_results_do_not_depend_on_workers_or_batches(replanned, tmp_path):
    out = tmp_path / "w2"
    assert main(ARGS + ["--out", str(out), "--workers", "2", "--batch-size", "1", "--save-flights"]) == 0
    assert _rows(out / "results.csv") == _rows(replanned / "results.csv")
    for name in sorted(p.name for p in (out / "flights").glob("*.csv")):
        a, b = read_flight(out / "flights" / name), read_flight(replanned / "flights" / name)
        assert a.keys() == b.keys() and np.array_equal(a["plan"], b["plan"])
        for column in a:  # batched linear algebra rounds differently for other batch sizes
            np.testing.assert_allclose(a[column], b[column], rtol=0, atol=1e-7, err_msg=column)


def test_sigkill_then_resume_gives_the_same_results(replanned, tmp_path, capsys):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "perchbench.cli", *ARGS, "--out", str(out), "--workers", "1", "--batch-size", "1",
           "--save-flights"]
    results = out / "results.csv"
    kill_after_lines(cmd, results, 3, timeout_s=300)
    assert 0 < len(_rows(results)) < 16, "the run must have been killed half way"
    assert main(["compare", "--resume", str(out), "--replan", "10", "--quiet"]) == 2
    assert "overrides" in capsys.readouterr().err
    assert main(["compare", "--resume", str(out), "--quiet", "--workers", "1", "--batch-size", "2"]) == 0
    assert _rows(results) == _rows(replanned / "results.csv")


def test_measured_latency_is_recorded_as_not_deterministic(tmp_path):
    out = tmp_path / "m"
    assert main(["run", "--planner", "minsnap", "--n", "1", "--replan", "10", "--replan-latency", "measured",
                 "--quiet", "--out", str(out)]) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["replanning"]["latency"] == "measured" and config["replanning"]["deterministic"] is False


def test_sweep_over_the_replan_rate(tmp_path):
    out = tmp_path / "s"
    assert main(["sweep", "--planners", "minsnap", "--scenario", "mismatch", "--param", "replan_hz=0:20:2", "--n", "2",
                 "--seed", "3", "--quiet", "--workers", "1", "--out", str(out)]) == 0
    rows = read_results(out / "results.csv")
    by_point = {}
    for r in rows:
        by_point.setdefault(r["scenario"], []).append(int(r["replans"]))
    assert set(by_point) == {"replan_hz=0", "replan_hz=20"}
    assert set(by_point["replan_hz=0"]) == {0} and min(by_point["replan_hz=20"]) > 0
    config = json.loads((out / "config.json").read_text())
    assert config["replanning"]["per_scenario"]["replan_hz=20"]["hz"] == 20.0
    assert main(["sweep", "--planners", "minsnap", "--param", "replan_hz=-1:20:2", "--quiet",
                 "--out", str(tmp_path / "bad")]) == 2


# ------------------------------------------------------------------------------------ presets, gusts
def test_severe_preset():
    sc = load_scenario("severe")
    assert (sc.mass_scale, sc.inertia_scale, sc.motor_time_constant_s, sc.actuation_delay_s) == (1.3, 1.4, 0.04, 0.015)
    assert tuple(sc.wind_mps) == (0.0, 1.5, 0.0) and sc.gust_sd_mps > 0 and sc.drag_coefficient_nspm > 0


def test_gusts_do_not_depend_on_the_batch(tmp_path):
    """A flight's gusts come from a stream of their own, so a flight in a batch with a longer horizon (more
    noise samples drawn) gets the same gusts as alone."""
    rows = {}
    for batch in ("1", "6"):
        out = tmp_path / batch
        assert main(["run", "--planner", "minsnap", "--scenario", "severe", "--n", "6", "--seed", "3", "--quiet",
                     "--workers", "1", "--batch-size", batch, "--out", str(out)]) == 0
        rows[batch] = _rows(out / "results.csv")
    assert rows["1"] == rows["6"]


def test_the_python_api_replans_like_the_cli(replanned):
    import perchbench

    # launch 3 of the run's 4 (fly draws index + 1 launches, and the draws depend on how many)
    flight = perchbench.fly("minsnap", "pd-geometric", launch=3, scenario="mismatch", seed=3, replan={"hz": 25})
    row = [r for r in read_results(replanned / "results.csv")
           if (r["planner"], r["scenario"], r["launch"]) == ("minsnap", "mismatch", "3")][0]
    assert flight.metrics["reason"] == row["reason"] and flight.metrics["replans"] == int(row["replans"])
    assert flight.metrics["contact_z_cm"] == pytest.approx(float(row["contact_z_cm"]), abs=1e-6)
    assert flight.log["plan"].max() >= 1
