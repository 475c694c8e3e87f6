"""Tests of perchbench.flatness (and its compiled rows, perchbench.flatness_compiled): analytic hover and perch cases, body rates and thrust rate against
finite differences, and the plant (perchbench.model) driven open loop by the flat inputs."""

from __future__ import annotations

import numpy as np
import pytest

from perchbench.model import State, step
from perchbench.flatness import attitude_and_rates, flat_state
from perchbench.rotations import axis_angle, perch_attitude, pitch_deg, rotation_angle, vee
from perchbench.trajectory import FlatOutput, PiecewisePolynomialTrajectory
from perchbench.problem.vehicle import load_vehicle

G = 9.81


@pytest.fixture(scope="module")
def quad():
    return load_vehicle("default")


def flat_output(a, j=(0.0, 0.0, 0.0), s=(0.0, 0.0, 0.0), yaw=0.0, yaw_rate=0.0, yaw_accel=None):
    a = np.atleast_2d(np.asarray(a, float))
    k = a.shape[0]
    z = np.zeros((k, 3))
    return FlatOutput(t_s=np.zeros(k), position_m=z, velocity_mps=z, acceleration_mps2=a,
                      jerk_mps3=np.broadcast_to(np.asarray(j, float), (k, 3)),
                      snap_mps4=np.broadcast_to(np.asarray(s, float), (k, 3)),
                      yaw_rad=np.full(k, yaw), yaw_rate_radps=np.full(k, yaw_rate),
                      yaw_accel_radps2=None if yaw_accel is None else np.full(k, yaw_accel))


def maneuver() -> PiecewisePolynomialTrajectory:
    """A smooth 1.2 s degree-7 flight towards the wall: starts moving (nonzero jerk at t = 0, so the
    start attitude and rates are not trivial), climbs, swerves sideways, and turns its heading with a
    varying yaw rate. Peak acceleration ~12 m/s^2, tilt up to ~52 deg, body rates up to ~2.2 rad/s,
    motors inside 2.0..4.2 N (limits 0..6.5 N)."""
    c = np.zeros((1, 3, 8))
    c[0, 0, :6] = [-1.2, 0.4, 0.9, 0.6, -1.4, 0.5]
    c[0, 1, :6] = [0.2, -0.3, 0.5, -1.2, 1.3, -0.4]
    c[0, 2, :6] = [0.1, 0.2, -0.6, 1.5, -1.1, 0.3]
    c[0, :, 6:] = [[0.1, -0.05], [0.05, 0.02], [-0.1, 0.05]]
    c[0, :, 2:] *= 2.0
    yaw = np.array([[0.1, 0.6, -0.5, 0.3]])  # psi(t): yaw rate and yaw acceleration both vary
    return PiecewisePolynomialTrajectory([0.0, 1.2], c, yaw)


# --------------------------------------------------------------------------------- analytic cases
def test_hover(quad):
    fs = flat_state(quad, flat_output([0.0, 0.0, 0.0]))
    np.testing.assert_allclose(fs.attitude[0], np.eye(3), atol=1e-15)
    assert fs.thrust_n[0] == pytest.approx(quad.mass_kg * G, rel=1e-15)
    np.testing.assert_allclose(fs.thrust_rate_nps, 0.0, atol=1e-15)
    np.testing.assert_allclose(fs.body_rate_radps, 0.0, atol=1e-15)
    np.testing.assert_allclose(fs.body_accel_radps2, 0.0, atol=1e-12)
    np.testing.assert_allclose(fs.torque_nm, 0.0, atol=1e-14)
    np.testing.assert_allclose(fs.motor_thrust_n[0], np.full(4, quad.mass_kg * G / 4), rtol=1e-14)


def test_hover_with_heading_and_yaw_rate(quad):
    # hovering while turning at a constant rate: attitude Rz(psi), body rate (0, 0, psi_dot), no torque
    fs = flat_output([0.0, 0.0, 0.0], yaw=0.7, yaw_rate=1.5, yaw_accel=0.0)
    st = flat_state(quad, fs)
    np.testing.assert_allclose(st.attitude[0], axis_angle([0.0, 0.0, 1.0], 0.7), atol=1e-15)
    np.testing.assert_allclose(st.body_rate_radps[0], [0.0, 0.0, 1.5], atol=1e-14)
    np.testing.assert_allclose(st.torque_nm[0], 0.0, atol=1e-12)
    # a yaw acceleration needs exactly the yaw torque J_zz psi_ddot, split over the motors
    st = flat_state(quad, flat_output([0.0, 0.0, 0.0], yaw=0.7, yaw_rate=1.5, yaw_accel=2.0))
    np.testing.assert_allclose(st.body_accel_radps2[0], [0.0, 0.0, 2.0], atol=1e-8)
    np.testing.assert_allclose(st.torque_nm[0], [0.0, 0.0, quad.inertia_kgm2[2, 2] * 2.0], atol=1e-10)
    dz = quad.inertia_kgm2[2, 2] * 2.0 / (4 * quad.torque_coefficient_m)
    np.testing.assert_allclose(st.motor_thrust_n[0], G / 4 + np.array([dz, dz, -dz, -dz]), rtol=1e-8)


def test_vertical_acceleration(quad):
    # climbing at 3 m/s^2 needs m (g + 3) thrust, level
    st = flat_state(quad, flat_output([0.0, 0.0, 3.0]))
    np.testing.assert_allclose(st.attitude[0], np.eye(3), atol=1e-15)
    np.testing.assert_allclose(st.motor_thrust_n[0], quad.mass_kg * (G + 3.0) / 4, rtol=1e-14)


def test_perch_acceleration_gives_perch_attitude(quad):
    st = flat_state(quad, flat_output([-G, 0.0, -G]))
    np.testing.assert_allclose(st.attitude[0, :, 2], [-1.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(st.attitude[0], perch_attitude(0.0), atol=1e-15)
    assert pitch_deg(st.attitude[0]) == pytest.approx(90.0, abs=1e-12)
    assert st.thrust_n[0] == pytest.approx(quad.mass_kg * G, rel=1e-15)  # |(-g, 0, 0)| m
    np.testing.assert_allclose(st.body_rate_radps, 0.0, atol=1e-15)
    # regular there: a nearby acceleration gives a nearby attitude
    near = flat_state(quad, flat_output([-G, 1e-6, -G + 1e-6]))
    assert rotation_angle(near.attitude[0], st.attitude[0]) < 1e-6


def test_tilt_matches_the_acceleration_direction(quad):
    # forward acceleration a_x tilts b_z towards +x by atan(a_x / g), i.e. pitch = -atan(a_x / g)
    st = flat_state(quad, flat_output([4.0, 0.0, 0.0]))
    b_z = st.attitude[0, :, 2]
    np.testing.assert_allclose(b_z, np.array([4.0, 0.0, G]) / np.hypot(4.0, G), atol=1e-15)
    assert pitch_deg(st.attitude[0]) == pytest.approx(-np.degrees(np.arctan2(4.0, G)), abs=1e-12)


def test_batched_matches_single(quad):
    traj = maneuver()
    t = np.linspace(0.0, 1.2, 7)
    batch = flat_state(quad, traj.sample(t))
    for i, ti in enumerate(t):
        one = flat_state(quad, traj.sample(np.array([ti])))
        np.testing.assert_allclose(one.motor_thrust_n[0], batch.motor_thrust_n[i], rtol=1e-12)
        np.testing.assert_allclose(one.attitude[0], batch.attitude[i], rtol=1e-12)
    # a scalar sample works too
    np.testing.assert_allclose(flat_state(quad, traj.sample(0.6)).motor_thrust_n[0],
                               batch.motor_thrust_n[3], rtol=1e-12)


# ------------------------------------------------------------------------- against finite differences
def rotations_along(quad, traj, t):
    return flat_state(quad, traj.sample(t)).attitude


def test_body_rates_match_attitude_finite_differences(quad):
    traj = maneuver()
    t = np.linspace(0.05, 1.15, 23)
    h = 1e-5
    st = flat_state(quad, traj.sample(t))
    assert np.min(np.abs(traj.sample(t).yaw_rate_radps)) > 0.05  # the heading really turns
    r = st.attitude
    r_dot = (rotations_along(quad, traj, t + h) - rotations_along(quad, traj, t - h)) / (2 * h)
    omega_fd = vee(np.swapaxes(r, -1, -2) @ r_dot)
    scale = np.max(np.abs(omega_fd))
    assert scale > 1.0  # a nontrivial rotation
    np.testing.assert_allclose(st.body_rate_radps, omega_fd, atol=1e-6 * scale)
    # R^T dR/dt is skew: the attitude really is differentiated on SO(3)
    m = np.swapaxes(r, -1, -2) @ r_dot
    np.testing.assert_allclose(m + np.swapaxes(m, -1, -2), 0.0, atol=1e-6 * scale)


def test_body_acceleration_matches_rate_finite_differences(quad):
    traj = maneuver()
    t = np.linspace(0.05, 1.15, 23)
    h = 1e-5
    st = flat_state(quad, traj.sample(t))
    fd = (flat_state(quad, traj.sample(t + h)).body_rate_radps
          - flat_state(quad, traj.sample(t - h)).body_rate_radps) / (2 * h)
    scale = np.max(np.abs(fd))
    np.testing.assert_allclose(st.body_accel_radps2, fd, atol=1e-6 * scale)


def test_thrust_rate_matches_finite_differences(quad):
    traj = maneuver()
    t = np.linspace(0.05, 1.15, 23)
    h = 1e-5
    st = flat_state(quad, traj.sample(t))
    fd = (flat_state(quad, traj.sample(t + h)).thrust_n - flat_state(quad, traj.sample(t - h)).thrust_n) / (2 * h)
    scale = np.max(np.abs(fd))
    assert scale > 1.0
    np.testing.assert_allclose(st.thrust_rate_nps, fd, atol=1e-6 * scale)


def test_wrench_is_consistent(quad):
    st = flat_state(quad, maneuver().sample(np.linspace(0.0, 1.2, 31)))
    j = quad.inertia_kgm2
    w = st.body_rate_radps
    np.testing.assert_allclose(st.torque_nm, st.body_accel_radps2 @ j.T + np.cross(w, w @ j.T), rtol=1e-12,
                               atol=1e-15)
    wrench = st.motor_thrust_n @ quad.allocation_matrix.T
    np.testing.assert_allclose(wrench[:, :3], st.torque_nm, atol=1e-12)
    np.testing.assert_allclose(wrench[:, 3], st.thrust_n, rtol=1e-12)
    # thrust direction times thrust gives m (a - g)
    a = maneuver().sample(np.linspace(0.0, 1.2, 31)).acceleration_mps2
    np.testing.assert_allclose(st.attitude[:, :, 2] * st.thrust_n[:, None], quad.mass_kg * (a - [0, 0, -G]),
                               atol=1e-12)


def test_attitude_and_rates_shapes(quad):
    r, thrust, thrust_rate, omega = attitude_and_rates(quad, np.zeros((5, 3)), np.zeros((5, 3)), np.zeros(5),
                                                       np.zeros(5))
    assert r.shape == (5, 3, 3) and thrust.shape == thrust_rate.shape == (5,) and omega.shape == (5, 3)


# ------------------------------------------------------------------------------------ open loop
def test_open_loop_plant_follows_the_flat_inputs(quad):
    """The strongest test: the flat map inverts the plant. Drive perchbench.model (RK4, dt 0.1 ms)
    with the motor thrusts flatness gives (at the step midpoints, held over each step), starting from
    the flat state's attitude and rates, without any feedback: the plant follows the plan."""
    traj = maneuver()
    dt = 1e-4
    n = int(round(traj.duration / dt))
    t_mid = (np.arange(n) + 0.5) * dt
    motors = flat_state(quad, traj.sample(t_mid)).motor_thrust_n
    assert motors.min() > quad.thrust_min_n and motors.max() < quad.thrust_max_n  # a flyable plan
    assert motors.max() - motors.min() > 1.0  # with a lot going on

    ref0 = traj.sample(0.0)
    fs0 = flat_state(quad, traj.sample(np.array([0.0])))
    s = State.make(ref0.position_m[None], ref0.velocity_mps[None], fs0.attitude, fs0.body_rate_radps,
                   motors[:1])
    checks = np.linspace(0, n, 7).astype(int)[1:]
    pos_err, att_err, rate_err = [], [], []
    for k in range(n):
        s = step(quad, s, motors[k:k + 1], dt, "rk4")
        if k + 1 in checks:
            t = (k + 1) * dt
            ref = traj.sample(t)
            fs = flat_state(quad, traj.sample(np.array([t])))
            pos_err.append(np.linalg.norm(s.position_m[0] - ref.position_m))
            att_err.append(np.degrees(rotation_angle(s.rotation[0], fs.attitude[0])))
            rate_err.append(np.linalg.norm(s.body_rate_radps[0] - fs.body_rate_radps[0]))
    travelled = np.linalg.norm(traj.sample(traj.duration).position_m - ref0.position_m)
    assert travelled > 0.5
    assert max(pos_err) < 1e-3, pos_err  # < 1 mm after 1.2 s open loop
    assert max(att_err) < 0.05, att_err  # degrees
    assert max(rate_err) < 1e-2, rate_err  # rad/s
    np.testing.assert_allclose(s.velocity_mps[0], traj.sample(traj.duration).velocity_mps, atol=5e-3)


def test_open_loop_without_feedforward_torque_drifts(quad):
    # guards the test above: the same plant with only the collective thrust (no torques) leaves the
    # plan by far more than 1 mm, so following it is not automatic
    traj = maneuver()
    dt = 1e-3
    n = int(round(traj.duration / dt))
    st = flat_state(quad, traj.sample((np.arange(n) + 0.5) * dt))
    motors = np.repeat(st.thrust_n[:, None] / 4, 4, axis=1)
    ref0 = traj.sample(0.0)
    fs0 = flat_state(quad, traj.sample(np.array([0.0])))
    s = State.make(ref0.position_m[None], ref0.velocity_mps[None], fs0.attitude, fs0.body_rate_radps, motors[:1])
    for k in range(n):
        s = step(quad, s, motors[k:k + 1], dt)
    assert np.linalg.norm(s.position_m[0] - traj.sample(traj.duration).position_m) > 0.01


def test_the_compiled_map_is_the_numpy_one():
    """perchbench.flatness_compiled (the trackers' reference tables) against flat_state: minsnap plans,
    rl and collocation-like random samples with yaw, yaw rate and acceleration, snap absent and given."""
    from perchbench.flatness_compiled import reference_flatness
    from perchbench.problem.launches import load_launch_set
    from perchbench.registry import planner_class
    from perchbench.trajectory import FlatOutput

    v = load_vehicle("default")
    ls = load_launch_set("paper")
    p = planner_class("minsnap")(v, ls.target)
    p.setup()
    samples = [p.plan(la).sample(np.linspace(0.0, 2.0, 300)) for la in ls.generate(4, 3)]
    rng = np.random.default_rng(5)
    k = 500
    samples.append(FlatOutput(
        t_s=np.arange(k) * 0.01, position_m=rng.normal(size=(k, 3)), velocity_mps=rng.normal(size=(k, 3)),
        acceleration_mps2=rng.normal(scale=4.0, size=(k, 3)), jerk_mps3=rng.normal(scale=20.0, size=(k, 3)),
        snap_mps4=rng.normal(scale=100.0, size=(k, 3)), yaw_rad=rng.uniform(-np.pi, np.pi, k),
        yaw_rate_radps=rng.normal(size=k), yaw_accel_radps2=rng.normal(size=k)))
    for s in samples:
        ref = flat_state(v, s)
        attitude, thrust, rate, accel = reference_flatness(v, s)
        np.testing.assert_allclose(attitude, ref.attitude, rtol=0, atol=1e-12)
        np.testing.assert_allclose(thrust, ref.thrust_n, rtol=1e-12)
        np.testing.assert_allclose(rate, ref.body_rate_radps, rtol=0, atol=1e-12 * max(1.0, np.abs(ref.body_rate_radps).max()))
        np.testing.assert_allclose(accel, ref.body_accel_radps2, rtol=0,
                                   atol=1e-9 * max(1.0, np.abs(ref.body_accel_radps2).max()))
