"""Tests of the flatness-based feasibility check: gentle plans pass, fast ones fail with the violation
named, and the margin shrinks every limit."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from perchbench.feasibility import check_feasibility
from perchbench.trajectory import PiecewisePolynomialTrajectory
from perchbench.problem.vehicle import load_vehicle

G = 9.81


@pytest.fixture(scope="module")
def quad():
    return load_vehicle("default")  # 1 kg, motors 0..6.5 N, body rates <= 20 rad/s


def rest_to_rest(duration_s: float, start=(-1.5, 0.2, 0.0), delta=(1.0, -0.4, 0.3)):
    """Minimum-jerk quintic from rest to rest: p = p0 + D (10 s^3 - 15 s^4 + 6 s^5), s = t / T;
    peak acceleration 10 / sqrt(3) |D| / T^2."""
    T = duration_s
    c = np.zeros((1, 3, 6))
    c[0, :, 0] = start
    d = np.asarray(delta, float)
    c[0, :, 3] = 10 * d / T**3
    c[0, :, 4] = -15 * d / T**4
    c[0, :, 5] = 6 * d / T**5
    return PiecewisePolynomialTrajectory([0.0, T], c)


def constant_acceleration(a, duration_s=1.0, yaw_rate=0.0):
    c = np.zeros((1, 3, 3))
    c[0, :, 2] = 0.5 * np.asarray(a, float)
    yaw = np.array([[0.0, yaw_rate]])
    return PiecewisePolynomialTrajectory([0.0, duration_s], c, yaw)


def test_gentle_trajectory_is_feasible(quad):
    rep = check_feasibility(rest_to_rest(2.5), quad, margin=0.1)
    assert rep.feasible, rep.detail
    assert rep.violations == () and rep.detail == "feasible"
    # near hover: motors within a few tenths of a newton of mg/4
    assert G / 4 - 0.5 < rep.min_motor_thrust_n < G / 4 < rep.max_motor_thrust_n < G / 4 + 0.5
    assert rep.max_collective_thrust_n > G
    assert 0.0 < rep.max_body_rate_radps < 2.0
    assert rep.margin == 0.1


def test_same_path_much_faster_is_infeasible(quad):
    slow = check_feasibility(rest_to_rest(2.5), quad)
    fast = check_feasibility(rest_to_rest(0.25), quad)  # 10x faster: 100x the acceleration
    assert slow.feasible and not fast.feasible
    assert any("motor thrust" in v for v in fast.violations), fast.violations
    assert fast.detail.startswith("infeasible: ") and "motor thrust" in fast.detail
    assert fast.max_motor_thrust_n > quad.thrust_max_n * 0.9
    assert fast.max_body_rate_radps > slow.max_body_rate_radps


def test_reported_extremes_are_the_analytic_inputs(quad):
    # climbing at a = 4 x 5.5 / m - g = 12.19 m/s^2: m (g + a) / 4 = 5.5 N per motor exactly, level
    a = 4 * 5.5 / quad.mass_kg - G
    rep = check_feasibility(constant_acceleration([0.0, 0.0, a]), quad, margin=0.0)
    assert rep.max_motor_thrust_n == pytest.approx(5.5, rel=1e-9)
    assert rep.min_motor_thrust_n == pytest.approx(5.5, rel=1e-9)
    assert rep.max_collective_thrust_n == pytest.approx(22.0, rel=1e-9)
    assert rep.max_body_rate_radps == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("margin, feasible", [(0.0, True), (0.1, True), (0.14, True), (0.16, False), (0.2, False)])
def test_margin_shrinks_the_upper_thrust_limit(quad, margin, feasible):
    # 5.5 N per motor against 6.5 N: allowed while 6.5 - 6.5 m >= 5.5, i.e. m <= 0.1538
    a = 4 * 5.5 / quad.mass_kg - G
    rep = check_feasibility(constant_acceleration([0.0, 0.0, a]), quad, margin=margin)
    assert rep.feasible == feasible, rep.detail
    if not feasible:
        hi = 6.5 - margin * 6.5
        assert f"motor thrust 5.5 N > {hi:.3g} N" in rep.violations
        assert any("collective thrust" in v for v in rep.violations)


@pytest.mark.parametrize("margin, feasible", [(0.0, True), (0.03, True), (0.05, False)])
def test_margin_raises_the_lower_thrust_limit(quad, margin, feasible):
    # sinking at 0.9 g: m g 0.1 / 4 = 0.245 N per motor; allowed while 6.5 m <= 0.245, m <= 0.0377
    rep = check_feasibility(constant_acceleration([0.0, 0.0, -0.9 * G]), quad, margin=margin)
    assert rep.min_motor_thrust_n == pytest.approx(0.1 * G / 4, rel=1e-9)
    assert rep.feasible == feasible, rep.detail
    if not feasible:
        assert any(v.startswith("motor thrust 0.245 N <") for v in rep.violations), rep.violations


@pytest.mark.parametrize("margin, feasible", [(0.0, True), (0.04, True), (0.06, False)])
def test_margin_shrinks_the_body_rate_limit(quad, margin, feasible):
    # hovering while spinning at 19 rad/s about z: body rate 19 against (1 - m) 20
    rep = check_feasibility(constant_acceleration([0.0, 0.0, 0.0], yaw_rate=19.0), quad, margin=margin)
    assert rep.max_body_rate_radps == pytest.approx(19.0, rel=1e-9)
    assert rep.max_motor_thrust_n == pytest.approx(G / 4, rel=1e-9)  # constant spin needs no torque
    assert rep.feasible == feasible, rep.detail
    if not feasible:
        assert rep.violations == (f"body rate 19 rad/s > {(1 - margin) * 20:.3g} rad/s",)


def test_free_fall_plan_is_reported_not_crashing(quad):
    # a plan that asks for a = g (zero thrust, undefined attitude) gives non-finite inputs
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with np.errstate(all="ignore"):
            rep = check_feasibility(constant_acceleration([0.0, 0.0, -G]), quad)
    assert not rep.feasible
    assert "non-finite inputs" in rep.violations


def test_sampling_covers_the_whole_plan(quad):
    # a short spike near the end must be seen: 0.3 s hover, then a hard climb in the last 30 ms
    c = np.zeros((2, 3, 3))
    c[1, 2, 2] = 0.5 * 30.0  # 30 m/s^2 up on the second segment
    traj = PiecewisePolynomialTrajectory([0.0, 0.3, 0.33], c)
    rep = check_feasibility(traj, quad, margin=0.0, dt_s=0.01)
    assert not rep.feasible
    assert rep.max_motor_thrust_n == pytest.approx((G + 30.0) / 4, rel=1e-9)


def test_a_plan_with_its_own_inputs_is_checked_on_them():
    """An rl rollout carries its thrust and body rates: the check uses them (motor thrusts back from
    A^-1 [J dOmega + Omega x J Omega; T]), which stay within the motor limits the policy was squashed
    into, instead of flatness of the Hermite interpolant (hundreds of newtons)."""
    from perchbench.problem.launches import Target, load_launch_set
    from perchbench.planners.rl import RLPlanner

    vehicle = load_vehicle("default")
    planner = RLPlanner(vehicle, Target.default(), None)
    for launch in load_launch_set("paper").generate(3, 2026):
        report = check_feasibility(planner.plan(launch), vehicle, margin=0.0)
        span = vehicle.thrust_max_n - vehicle.thrust_min_n
        assert vehicle.thrust_min_n - 0.05 * span <= report.min_motor_thrust_n
        assert report.max_motor_thrust_n <= vehicle.thrust_max_n + 0.05 * span
        assert report.max_collective_thrust_n <= 4 * vehicle.thrust_max_n + 1e-9
