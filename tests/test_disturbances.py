"""Scenario disturbances in the simulator: thrust error, wind with drag, sensor noise; all against
analytic cases, and noise independent of how flights are batched."""

from __future__ import annotations

import numpy as np
import pytest

from perchbench.problem.launches import Launch, Target, load_launch_set
from perchbench.problem.scenario import Scenario, load_scenario
from perchbench.simulation import fly
from perchbench.trajectory import PiecewisePolynomialTrajectory
from perchbench.problem.vehicle import load_vehicle
from perchbench.trackers.pd_geometric import PDGeometricTracker
from perchbench.trackers.template import OpenLoopTracker

VEHICLE = load_vehicle("default")
TARGET = Target.default()
G = VEHICLE.gravity_mps2


def hover_plan(position, duration=1.0):
    c = np.zeros((1, 3, 2))
    c[0, :, 0] = position
    return PiecewisePolynomialTrajectory(np.array([0.0, duration]), c)


def hover_launch(position, index=0):
    return Launch(index, np.asarray(position, float), np.zeros(3), np.eye(3), np.zeros(3))


def test_thrust_scale_gives_the_analytic_climb():
    """Open-loop hover thrust, plant motors 10 % strong: z(t) = z0 + 0.1 g t^2 / 2."""
    p0 = np.array([-2.0, 0.0, 0.0])
    sc = Scenario("strong", thrust_scale=1.1)
    res = fly(OpenLoopTracker(VEHICLE, TARGET), VEHICLE, sc, TARGET, [hover_plan(p0)], [hover_launch(p0)],
              record=[0])[0]
    t, z = res.log.t_s, res.log.state[:, 2]
    np.testing.assert_allclose(z, p0[2] + 0.5 * 0.1 * G * t ** 2, atol=1e-9)
    np.testing.assert_allclose(res.log.thrust_n, 1.1 * VEHICLE.hover_thrust_n / 4, rtol=1e-12)


def test_wind_drag_gives_the_analytic_drift():
    """Constant wind w along y with linear drag c: v_y(t) = w (1 - exp(-c t / m))."""
    p0 = np.array([-2.0, 0.0, 0.0])
    w, c = 2.0, 0.4
    sc = Scenario("wind", wind_mps=(0.0, w, 0.0), drag_coefficient_nspm=c)
    res = fly(OpenLoopTracker(VEHICLE, TARGET), VEHICLE, sc, TARGET, [hover_plan(p0)], [hover_launch(p0)],
              record=[0])[0]
    t, vy = res.log.t_s, res.log.state[:, 4]
    # the force is held over each 1 ms step (an exact-in-the-limit scheme of first order in dt)
    np.testing.assert_allclose(vy, w * (1 - np.exp(-c * t / VEHICLE.mass_kg)), atol=2e-4 * w)
    assert vy[-1] > 0.3


def _noisy_flights(scenario, batched: bool):
    ls = load_launch_set("paper")
    launches = [Launch(i, np.array([-1.0 - 0.1 * i, 0.05 * i, 0.0]), np.zeros(3), np.eye(3), np.zeros(3))
                for i in range(4)]
    plans = [hover_plan(la.position_m, 0.3) for la in launches]
    tracker = lambda: PDGeometricTracker(VEHICLE, ls.target)  # noqa: E731
    if batched:
        return fly(tracker(), VEHICLE, scenario, ls.target, plans, launches, record=range(4), seed=7)
    return [fly(tracker(), VEHICLE, scenario, ls.target, [p], [la], record=[0], seed=7)[0]
            for p, la in zip(plans, launches)]


@pytest.mark.parametrize("name", ["noise", "wind"])
def test_disturbances_do_not_depend_on_batching(name):
    sc = load_scenario(name)
    a = _noisy_flights(sc, batched=True)
    b = _noisy_flights(sc, batched=False)
    for ra, rb in zip(a, b):
        np.testing.assert_allclose(ra.log.state, rb.log.state, rtol=0, atol=1e-12)


def test_noise_is_seeded_and_reaches_the_tracker():
    sc = load_scenario("noise")
    a = _noisy_flights(sc, batched=True)
    clean = _noisy_flights(Scenario("clean"), batched=True)
    # hovering on the plan: without noise the vehicle stays put; with noise it jitters
    assert max(np.abs(r.log.state[:, 0:3] - r.log.state[0, 0:3]).max() for r in clean) < 1e-9
    jitter = max(np.abs(r.log.state[:, 0:3] - r.log.state[0, 0:3]).max() for r in a)
    assert 1e-5 < jitter < 0.05
    other = fly(PDGeometricTracker(VEHICLE, TARGET), VEHICLE, sc, TARGET, [hover_plan([-1.0, 0, 0], 0.3)],
                [Launch(0, np.array([-1.0, 0, 0]), np.zeros(3), np.eye(3), np.zeros(3))], record=[0], seed=8)[0]
    assert not np.allclose(other.log.state, a[0].log.state)


def test_scenario_files_load_the_new_fields(tmp_path):
    wind = load_scenario("wind")
    assert wind.wind_mps == (0.0, 1.0, 0.0) and wind.drag_coefficient_nspm > 0 and wind.gust_sd_mps > 0
    noise = load_scenario("noise")
    assert noise.has_sensor_noise and not noise.has_aerodynamics
    assert load_scenario("latency").actuation_delay_s == 0.02
    from perchbench.errors import UserInputError
    bad = tmp_path / "bad.toml"
    bad.write_text("[scenario]\nthrust_scale = 0\n")
    with pytest.raises(UserInputError, match="thrust_scale"):
        load_scenario(str(bad))
    bad.write_text("[scenario]\nwind = [1, 2, 3]\n")
    with pytest.raises(UserInputError, match="unknown field"):
        load_scenario(str(bad))
    bad.write_text("[scenario]\nwind_mps = [1, 2]\n")
    with pytest.raises(UserInputError, match="wind_mps"):
        load_scenario(str(bad))
    assert wind.with_values(gust_sd_mps=0.0).gust_sd_mps == 0.0
    with pytest.raises(UserInputError):
        wind.with_values(nonsense=1.0)
