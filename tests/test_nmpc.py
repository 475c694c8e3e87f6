"""The ``nmpc`` tracker: it tracks a minsnap plan on the nominal plant, reaches the perch attitude, keeps
counts a slow solve as an overrun, applies a command after the latency it
is set to, and gives the same rows across workers and batches."""

from __future__ import annotations

import time

import numpy as np
import pandas as pd
import pytest

import perchbench
from perchbench.cli import main
from perchbench.problem.launches import Launch, Target
from perchbench.problem.scenario import Scenario
from perchbench.problem.vehicle import load_vehicle
from perchbench.simulation import fly
from perchbench.trackers.nmpc import NMPCTracker
from perchbench.trajectory import PiecewisePolynomialTrajectory

VEHICLE = load_vehicle("default")


def test_nmpc_tracks_a_minsnap_plan_within_a_centimetre_and_perches():
    rows = perchbench.run(planners=["minsnap"], trackers=["nmpc"], n=3, seed=4)
    assert rows.success.all()
    assert (rows.tracking_rms_cm < 1.0).all() and (rows.attitude_error_deg < 2.0).all()
    assert (rows.mpc_ms_median > 0).all() and rows.mpc_overruns.notna().all()
    other = perchbench.run(planners=["minsnap"], trackers=["se3"], n=1, seed=4)
    assert other.mpc_ms_median.isna().all()  # the other trackers measure no solve


def _hover(duration_s: float = 0.3):
    target = Target(np.array([0.0, 0.0, 0.0]), floor_z_m=-50.0)
    c = np.zeros((1, 3, 2))
    c[0, :, 0] = [-3.0, 0.0, 0.0]
    plan = PiecewisePolynomialTrajectory(np.array([0.0, duration_s]), c)
    launch = Launch(0, np.array([-3.0, 0.0, 0.0]), np.zeros(3), np.eye(3), np.zeros(3))
    return target, plan, launch


def test_a_slow_solve_is_an_overrun_and_the_command_waits_for_its_latency(monkeypatch):
    target, plan, launch = _hover()
    slow = NMPCTracker(VEHICLE, target, {"latency": "period"})
    original = NMPCTracker._solve

    def sleepy(self, *args):
        time.sleep(1.5 / self.rate_hz)  # one and a half control periods
        return original(self, *args)

    monkeypatch.setattr(NMPCTracker, "_solve", sleepy)
    result = fly(slow, VEHICLE, Scenario("nominal"), target, [plan], [launch])[0]
    columns = slow.flight_columns(0)
    assert columns["mpc_overruns"] == len(slow._times_ms[0]) > 10
    assert columns["mpc_ms_median"] >= 1.5e3 / slow.rate_hz
    assert result.tracker_columns == columns


def test_the_command_in_effect_is_the_one_solved_a_latency_earlier():
    target, plan, launch = _hover()
    for latency, ticks in (("0", 0), ("period", 1), ("0.025", 3)):
        tracker = NMPCTracker(VEHICLE, target, {"latency": latency})
        tracker.reset([plan], [launch], 0.5)
        from perchbench.model import State

        x = np.zeros((1, 22))
        x[0, 0:3], x[0, 6:15] = [-3.0, 0.0, -0.01], np.eye(3).ravel()  # 1 cm low: the solve asks for more thrust
        first = tracker.command(0.0, State(x))
        solved = tracker._pending[0][-1][1] if tracker._pending[0] else first[0]
        if ticks == 0:
            assert np.allclose(first[0], solved) and first[0].sum() > VEHICLE.hover_thrust_n
        else:
            assert tracker._pending[0][-1][0] == ticks  # ready that many ticks on
            assert np.isclose(first[0].sum(), VEHICLE.hover_thrust_n, rtol=1e-6)  # until then: the plan's


def test_nmpc_rows_are_identical_across_workers_and_batches(tmp_path):
    common = ["compare", "--planners", "minsnap", "--trackers", "nmpc", "--n", "4", "--seed", "2"]
    assert main(common + ["--workers", "1", "--out", str(tmp_path / "a")]) == 0
    assert main(common + ["--workers", "2", "--batch-size", "1", "--out", str(tmp_path / "b")]) == 0
    timing = ["plan_time_ms", "plan_cpu_ms", "mpc_ms_median", "mpc_ms_max", "mpc_overruns"]
    a, b = (pd.read_csv(tmp_path / f / "results.csv").drop(columns=timing).sort_values("launch").reset_index(drop=True)
            for f in ("a", "b"))
    pd.testing.assert_frame_equal(a, b)


@pytest.mark.parametrize("setting, needle", [("latency=soon", "latency"), ("qp_solver=ipopt", "qp_solver"),
                                             ("horizon_steps=0", "horizon_steps")])
def test_a_bad_nmpc_setting_is_one_line_exit_2(setting, needle, tmp_path, capsys):
    assert main(["run", "--planner", "minsnap", "--tracker", "nmpc", "--n", "1", "--set", f"nmpc.{setting}",
                 "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1 and not (tmp_path / "o").exists()


def _hover_height_error_m(config: dict, mass_scale: float, monkeypatch) -> tuple[float, np.ndarray]:
    """The height error and the disturbance estimate 1.8 s into a 3 s hover plan (the horizon short of its
    end) on a plant ``mass_scale`` times the model's mass."""
    target, plan, launch = _hover(3.0)
    tracker = NMPCTracker(VEHICLE, target, config)
    estimates = []
    original = NMPCTracker._observe_disturbance

    def recorded(self, i, x_hat, tick_s):
        original(self, i, x_hat, tick_s)
        estimates.append(self._disturbance[i].copy())

    monkeypatch.setattr(NMPCTracker, "_observe_disturbance", recorded)
    scenario = Scenario("heavy", mass_scale=mass_scale)
    result = fly(tracker, scenario.plant_vehicle(VEHICLE), scenario, target, [plan], [launch], record=(0,))[0]
    k = int(np.searchsorted(result.log.t_s, 1.8))
    return float(result.log.state[k, 2]), estimates[int(round(1.8 * tracker.rate_hz))]


def test_the_disturbance_estimate_holds_a_heavier_hover_offset_free(monkeypatch):
    # 30 % more mass than the model: the missing acceleration is d = g (1 - 1.3) along z at hover
    error, estimate = _hover_height_error_m({"disturbance_time_constant_s": 0.05}, 1.3, monkeypatch)
    assert abs(error) < 1e-5
    assert np.allclose(estimate, [0.0, 0.0, -0.3 * VEHICLE.gravity_mps2], atol=1e-3)
    sagging, none = _hover_height_error_m({"disturbance_time_constant_s": 0.0}, 1.3, monkeypatch)
    assert sagging < -0.01 and not none.any()  # without it the cost's balance leaves the vehicle low


def test_an_assumed_motor_lag_adds_motor_states_estimated_from_the_commands():
    target, plan, launch = _hover()
    tracker = NMPCTracker(VEHICLE, target, {"model_motor_time_constant_s": 0.03})
    assert tracker.model_vehicle.motor_time_constant_s == 0.03 and tracker.estimates_motors
    tracker.reset([plan], [launch], 0.5)
    assert tracker._problem["nx"] == 17
    lagging = VEHICLE.scaled(motor_time_constant_s=0.05)
    own = NMPCTracker(lagging, target, {"model_motor_time_constant_s": 0.03})
    assert own.model_vehicle.motor_time_constant_s == 0.05 and not own.estimates_motors  # the vehicle's, measured
    assert np.isclose(tracker._motor_gain(0.03), 1 - np.exp(-1.0))


def test_the_assumed_motor_lag_is_what_flies_a_plant_with_lag_and_delay(tmp_path):
    # an unknown 30 ms motor lag with a 10 ms delay: a model of ideal motors leaves the vehicle on the floor
    scenario = tmp_path / "lag_delay.toml"
    scenario.write_text('[scenario]\nname = "lag-delay"\nmotor_time_constant_s = 0.03\nactuation_delay_s = 0.01\n')
    runs = {}
    for tau in (0.0, 0.015):
        runs[tau] = perchbench.run(planners=["minsnap"], trackers=["nmpc"], scenarios=[str(scenario)], n=3, seed=1,
                                   nmpc={"model_motor_time_constant_s": tau})
    assert not runs[0.0].success.any() and runs[0.015].success.all()
