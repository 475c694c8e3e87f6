"""Flight CSVs are lossless: every float64 reads back exactly, and re-integrating each logged row with
``perchbench.model.step`` from its state and logged motor command gives the next row to 1e-12 m,
on an ideal plant and on one with motor lag and delay (where the produced thrust lags the command)."""

from __future__ import annotations

import numpy as np
import pytest

from perchbench.model import State, step
from perchbench.problem.launches import load_launch_set
from perchbench.results import FLIGHT_COLUMNS, read_flight, write_flight
from perchbench.rotations import from_quaternion, to_quaternion
from perchbench.problem.scenario import load_scenario
from perchbench.simulation import SimulationConfig, fly
from perchbench.problem.vehicle import load_vehicle
from perchbench.planners.minsnap import MinSnapPlanner
from perchbench.trackers.pd_geometric import PDGeometricTracker


@pytest.fixture(scope="module", params=["nominal", "mismatch"])
def flown(request, tmp_path_factory):
    vehicle = load_vehicle("default")
    launch_set = load_launch_set("paper")
    launches = launch_set.generate(2, seed=11)
    planner = MinSnapPlanner(vehicle, launch_set.target)
    planner.setup()
    plans = [planner.plan(la) for la in launches]
    scenario = load_scenario(request.param)
    plant = scenario.plant_vehicle(vehicle)
    tracker = PDGeometricTracker(vehicle, launch_set.target)
    results = fly(tracker, plant, scenario, launch_set.target, plans, launches, SimulationConfig(), record=[0, 1])
    path = tmp_path_factory.mktemp("flights") / f"{request.param}.csv"
    write_flight(path, results[0].log)
    return plant, results[0].log, read_flight(path)


def test_flight_csv_reads_back_every_float64_exactly(flown):
    plant, log, cols = flown
    assert list(cols) == list(FLIGHT_COLUMNS)
    np.testing.assert_array_equal(cols["t"], log.t_s)
    for i, name in enumerate(("x", "y", "z", "vx", "vy", "vz")):
        np.testing.assert_array_equal(cols[name], log.state[:, i])
    for i, name in enumerate(("wx", "wy", "wz")):
        np.testing.assert_array_equal(cols[name], log.state[:, 15 + i])
    quat = to_quaternion(log.state[:, 6:15].reshape(-1, 3, 3))
    np.testing.assert_array_equal(np.stack([cols[c] for c in ("qw", "qx", "qy", "qz")], axis=1), quat)
    np.testing.assert_array_equal(np.stack([cols[f"cmd{i}"] for i in range(1, 5)], axis=1), log.thrust_n)


def test_produced_thrust_is_the_motor_state(flown):
    plant, log, cols = flown
    produced = np.stack([cols[f"T{i}"] for i in range(1, 5)], axis=1)
    command = np.stack([cols[f"cmd{i}"] for i in range(1, 5)], axis=1)
    if plant.motor_time_constant_s > 0:
        np.testing.assert_array_equal(produced, log.state[:, 18:22])
        assert np.max(np.abs(produced - command)) > 0.01  # the lag is visible
    else:
        np.testing.assert_array_equal(produced, command)


def test_reintegrating_the_log_gives_the_next_row(flown):
    plant, _, cols = flown
    k = len(cols["t"])
    rotation = from_quaternion(np.stack([cols[c] for c in ("qw", "qx", "qy", "qz")], axis=1))
    motors = np.stack([cols[f"T{i}"] for i in range(1, 5)], axis=1)
    state = State.make(np.stack([cols[c] for c in ("x", "y", "z")], axis=1),
                       np.stack([cols[c] for c in ("vx", "vy", "vz")], axis=1), rotation,
                       np.stack([cols[c] for c in ("wx", "wy", "wz")], axis=1), motors)
    command = np.stack([cols[f"cmd{i}"] for i in range(1, 5)], axis=1)
    dt = np.diff(cols["t"])
    np.testing.assert_allclose(dt, dt[0], rtol=0, atol=1e-12)
    nxt = step(plant, State(state.array[:-1]), command[:-1], float(dt[0]), "rk4")
    position_error = np.abs(nxt.array[:, 0:3] - state.array[1:, 0:3]).max()
    velocity_error = np.abs(nxt.array[:, 3:6] - state.array[1:, 3:6]).max()
    rate_error = np.abs(nxt.array[:, 15:18] - state.array[1:, 15:18]).max()
    assert k > 500
    assert position_error < 1e-12, position_error
    assert velocity_error < 1e-10 and rate_error < 1e-9, (velocity_error, rate_error)
    if plant.motor_time_constant_s > 0:
        assert np.abs(nxt.array[:, 18:22] - motors[1:]).max() < 1e-9
