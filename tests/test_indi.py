"""The ``indi`` tracker and the readings it flies on: the simulator's accelerometer and rotor readings
against analytic cases, the filter against its closed form, hover on a heavier plant, and the rows of a
run independent of workers and batches."""

from __future__ import annotations

import csv
from typing import ClassVar

import numpy as np
import pytest

from perchbench.cli import main
from perchbench.problem.launches import Launch, Target
from perchbench.problem.scenario import Scenario
from perchbench.problem.vehicle import load_vehicle
from perchbench.simulation import SimulationConfig, fly
from perchbench.tracking import SensorReadings
from perchbench.trackers.indi import INDITracker, LowPass2
from perchbench.trackers.se3 import SE3Tracker
from perchbench.trackers.template import OpenLoopTracker
from perchbench.trajectory import PiecewisePolynomialTrajectory

VEHICLE = load_vehicle("default")
TARGET = Target(np.array([0.0, 0.0, 0.0]), floor_z_m=-50.0)
START = np.array([-3.0, 0.0, 0.0])


def hover_plan(position, duration_s):
    c = np.zeros((1, 3, 2))
    c[0, :, 0] = position
    return PiecewisePolynomialTrajectory(np.array([0.0, duration_s]), c)


def hover_launch(index=0):
    return Launch(index, START.copy(), np.zeros(3), np.eye(3), np.zeros(3))


class RecordingOpenLoop(OpenLoopTracker):
    """The template's open-loop hover thrust, keeping every reading it is handed."""

    uses_sensors: ClassVar[bool] = True

    def reset(self, trajectories, launches, horizon_s):
        super().reset(trajectories, launches, horizon_s)
        self.readings: list[SensorReadings] = []

    def observe(self, readings):
        self.readings.append(readings)


@pytest.mark.parametrize("scenario", [
    Scenario("heavy", mass_scale=1.3),
    Scenario("strong", thrust_scale=1.1, actuation_delay_s=0.004),
    Scenario("lagging", mass_scale=1.2, motor_time_constant_s=0.03),
])
def test_the_accelerometer_reads_thrust_over_mass(scenario):
    """Hover thrusts on a plant that differs from the model, upright and without wind: the specific force
    is the produced thrust over the plant's mass along body z at every tick, the rotor readings the thrusts
    produced."""
    plant = scenario.plant_vehicle(VEHICLE)
    tracker = RecordingOpenLoop(VEHICLE, TARGET)
    fly(tracker, plant, scenario, TARGET, [hover_plan(START, 0.3)], [hover_launch()],
        SimulationConfig(timeout_after_plan_s=0.0))
    for r in tracker.readings:
        produced = r.motor_thrust_n.sum(axis=1)
        np.testing.assert_allclose(r.specific_force_mps2[:, :2], 0.0, atol=1e-9)
        np.testing.assert_allclose(r.specific_force_mps2[:, 2], produced / plant.mass_kg, rtol=1e-9)
    # the motors start at the plant's hover thrust and end at the command, the model's hover thrust
    first, last = (r.motor_thrust_n.sum() for r in (tracker.readings[0], tracker.readings[-1]))
    assert first == pytest.approx(plant.hover_thrust_n * scenario.thrust_scale, rel=1e-9)
    assert last == pytest.approx(VEHICLE.hover_thrust_n * scenario.thrust_scale, rel=1e-3)


def test_the_filter_is_the_second_order_step_response():
    """``w^2 / (s^2 + 2 zeta w s + w^2)`` from rest, a unit step held: y and dy/dt at every period equal
    the closed form ``1 - e^(-zeta w t) (cos w_d t + zeta / sqrt(1 - zeta^2) sin w_d t)``."""
    f = LowPass2(cutoff_hz=20.0, damping=0.6)
    period = 0.002
    f.update(np.zeros((1, 1)), period)
    w, z = f.w, f.zeta
    wd = w * np.sqrt(1 - z * z)
    for k in range(1, 200):
        f.update(np.ones((1, 1)), period)
        t = k * period
        y = 1 - np.exp(-z * w * t) * (np.cos(wd * t) + z / np.sqrt(1 - z * z) * np.sin(wd * t))
        dy = np.exp(-z * w * t) * (w / np.sqrt(1 - z * z)) * np.sin(wd * t)
        assert f.y[0, 0] == pytest.approx(y, abs=1e-12) and f.dy[0, 0] == pytest.approx(dy, abs=1e-9)


def test_indi_holds_hover_on_a_heavier_plant():
    """Mass +30 %, exact effectiveness otherwise: INDI's measured force takes the difference and holds the
    hover point within 1 mm; se3, whose model says 1 kg, sags by the weight it misses over k_x (~5 cm)."""
    scenario = Scenario("heavy", mass_scale=1.3)
    plant = scenario.plant_vehicle(VEHICLE)
    errors = {}
    for cls in (INDITracker, SE3Tracker):
        r = fly(cls(VEHICLE, TARGET), plant, scenario, TARGET, [hover_plan(START, 3.0)], [hover_launch()],
                SimulationConfig(timeout_after_plan_s=0.0), record=[0])[0]
        errors[cls.name] = np.abs(r.log.state[-500:, 0:3] - START).max()  # the last 0.5 s
    assert errors["indi"] < 1e-3
    assert errors["se3"] > 0.02


def test_indi_flies_the_numpy_loop():
    """INDI reads sensors the compiled loop does not produce: it always flies the numpy loop."""
    from perchbench import compiled_flight

    assert not compiled_flight.supports(INDITracker(VEHICLE, TARGET), None)


def _rows(path):
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return sorted(({k: v for k, v in r.items() if not k.endswith("_ms") and "time" not in k} for r in rows),
                  key=lambda r: (r["planner"], r["scenario"], int(r["launch"])))


def test_indi_rows_do_not_depend_on_workers_or_batches(tmp_path):
    """minsnap + indi on mismatch and on sensor noise with a noisy accelerometer: the same rows with one
    worker and whole batches as with two workers and batches of one."""
    noisy = tmp_path / "noisy.toml"
    noisy.write_text('[scenario]\nname = "noisy"\nbody_rate_noise_radps = 0.05\naccelerometer_noise_mps2 = 0.1\n')
    args = ["compare", "--planners", "minsnap", "--trackers", "indi", "--scenarios", f"mismatch,{noisy}",
            "--n", "4", "--seed", "3", "--quiet"]
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(args + ["--out", str(a), "--workers", "1"]) == 0
    assert main(args + ["--out", str(b), "--workers", "2", "--batch-size", "1"]) == 0
    rows = _rows(a / "results.csv")
    assert rows == _rows(b / "results.csv")
    assert sum(r["success"] == "True" for r in rows) >= 6


def test_indi_flies_replans_and_other_surfaces(tmp_path):
    """With --replan the flight switches plans under INDI (its filters kept); on an incline INDI's stage III
    is se3's: both perch."""
    replan, incline = tmp_path / "replan", tmp_path / "incline"
    assert main(["run", "--planner", "minsnap", "--tracker", "indi", "--replan", "10", "--scenario", "mismatch",
                 "--n", "2", "--seed", "3", "--quiet", "--workers", "1", "--out", str(replan)]) == 0
    assert main(["run", "--planner", "minsnap", "--tracker", "indi", "--surface", "incline-60", "--n", "2", "--seed", "3",
                 "--quiet", "--workers", "1", "--out", str(incline)]) == 0
    for folder in (replan, incline):
        with open(folder / "results.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
        assert all(r["success"] == "True" for r in rows), [r["reason"] for r in rows]
    with open(replan / "results.csv", newline="") as fh:
        assert all(int(r["replans"]) > 0 for r in csv.DictReader(fh))
