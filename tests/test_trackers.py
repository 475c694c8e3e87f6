"""The two trackers (pd-geometric, se3) in closed loop with the nominal plant (1 ms RK4).

Each tracker flies one batch of four flights, shared by the tests below:

0. a horizontal circle, radius 0.5 m, 3 rad/s (1.5 m/s, 4.5 m/s^2 centripetal), 2.5 s, yaw 0, centred
   at x = -3 m (it never reaches the wall), launched on the trajectory's initial state;
1. a septic polynomial between two hovers-in-motion, launched on its initial state;
2. the circle again, launched 20 cm off the reference;
3. a perch: a septic polynomial from hover 1 m in front of the wall to the perch point with end velocity
   (1, 0, 0) m/s and end acceleration (-g, 0, -g) (thrust horizontal, away from the wall).

Launches on a trajectory use its flatness attitude and body rates.
"""

import dataclasses
import math

import numpy as np
import pytest

from perchbench.model import State
from perchbench.flatness import flat_state
from perchbench.problem.launches import Launch, Target
from perchbench.rotations import pitch_deg
from perchbench.problem.scenario import Scenario
from perchbench.simulation import SimulationConfig, fly
from perchbench.trajectory import PiecewisePolynomialTrajectory, SampledTrajectory
from perchbench.problem.vehicle import load_vehicle
from perchbench.trackers.pd_geometric import PDGeometricTracker
from perchbench.trackers.se3 import SE3Tracker

VEHICLE = load_vehicle("default")
TARGET = Target.default()
SCENARIO = Scenario("nominal")
G = VEHICLE.gravity_mps2
SIM = SimulationConfig(timeout_after_plan_s=0.05)
TRACKERS = {"pd-geometric": PDGeometricTracker, "se3": SE3Tracker}

# error bounds (m) stated by the tests
ON_TRAJECTORY_MAX_ERROR_M = 0.001   # launched on the reference: whole flight (measured < 0.05 mm)
OFFSET_ERROR_AFTER_0_5_S_M = 0.06   # launched 20 cm off: after 0.5 s (measured 1.7 cm pd-geometric, 4.2 cm se3)
OFFSET_ERROR_AFTER_1_0_S_M = 0.03   # ... and after 1 s (measured 0.3 cm pd-geometric, 2.4 cm se3: the
                                    # lag-tolerant attitude loops of the defaults settle in ~1.5 s)
CONTACT_ERROR_M = 0.01
PITCH_TOLERANCE_DEG = 2.0


def septic(start, end, duration):
    """Degree-7 polynomial per axis meeting (p, v, a, j) = ``start`` at 0 and ``end`` at ``duration``."""
    rows = []
    for t in (0.0, duration):
        for order in range(4):
            rows.append([math.perm(k, order) * t ** (k - order) if k >= order else 0.0 for k in range(8)])
    coeffs = np.linalg.solve(np.array(rows), np.concatenate([start, end]))  # (8, 3)
    return PiecewisePolynomialTrajectory(np.array([0.0, duration]), coeffs.T[None])


def circle(radius=0.5, omega=3.0, duration=2.5, center=(-3.0, 0.0, 0.0), knot_dt=0.02):
    """Horizontal circle as a sampled trajectory with exact p, v, a, j at the knots."""
    t = np.arange(0.0, duration + 1e-9, knot_dt)
    phase = omega * t

    def d(k):  # k-th derivative of the circle
        return radius * omega ** k * np.stack(
            [np.cos(phase + k * np.pi / 2), np.sin(phase + k * np.pi / 2), np.zeros_like(t)], axis=-1)

    return SampledTrajectory(t, np.asarray(center) + d(0), d(1), d(2), d(3))


def polynomial():
    z = np.zeros(3)
    start = np.stack([[-3.0, -0.5, 0.5], z, z, z])
    end = np.stack([[-2.0, 0.5, -0.3], [0.3, 0.2, 0.0], z, z])
    return septic(start, end, 3.0)


def perch(duration=2.0):
    z = np.zeros(3)
    start = np.stack([[-1.0, 0.0, 0.0], z, z, z])
    end = np.stack([TARGET.point_m, [1.0, 0.0, 0.0], [-G, 0.0, -G], z])
    return septic(start, end, duration)


def launch_on(traj, index, offset=(0.0, 0.0, 0.0)):
    s = traj.sample(np.array([0.0]))
    fs = flat_state(VEHICLE, s)
    return Launch(index, s.position_m[0] + np.asarray(offset), s.velocity_mps[0], fs.attitude[0],
                  fs.body_rate_radps[0])


def flights():
    c = circle()
    trajs = [c, polynomial(), c, perch()]
    launches = [launch_on(trajs[0], 0), launch_on(trajs[1], 1), launch_on(trajs[2], 2, (0.2, 0.0, 0.0)),
                launch_on(trajs[3], 3)]
    return trajs, launches


@pytest.fixture(scope="module", params=sorted(TRACKERS))
def batch(request):
    cls = TRACKERS[request.param]
    trajs, launches = flights()
    tracker = cls(VEHICLE, TARGET)
    results = fly(tracker, VEHICLE, SCENARIO, TARGET, trajs, launches, SIM, record=range(len(launches)))
    return {"cls": cls, "tracker": tracker, "trajs": trajs, "launches": launches, "results": results}


def position_error(result, duration):
    log = result.log
    inside = log.t_s <= duration
    err = np.linalg.norm(log.state[:, 0:3] - log.ref_position_m, axis=1)
    return log.t_s[inside], err[inside]


def test_follows_a_circle(batch):
    res, traj = batch["results"][0], batch["trajs"][0]
    assert res.outcome == "timeout"  # flew the whole circle
    _, err = position_error(res, traj.duration)
    assert err.max() < ON_TRAJECTORY_MAX_ERROR_M


def test_follows_a_polynomial(batch):
    res, traj = batch["results"][1], batch["trajs"][1]
    _, err = position_error(res, traj.duration)
    assert err.max() < ON_TRAJECTORY_MAX_ERROR_M


def test_converges_from_20_cm_off(batch):
    res, traj = batch["results"][2], batch["trajs"][2]
    t, err = position_error(res, traj.duration)
    assert err[0] == pytest.approx(0.2)
    assert err[t >= 0.5].max() < OFFSET_ERROR_AFTER_0_5_S_M
    assert err[t >= 1.0].max() < OFFSET_ERROR_AFTER_1_0_S_M


def test_perches_at_the_target_in_the_perched_attitude(batch):
    res = batch["results"][3]
    assert res.outcome == "contact"
    assert np.hypot(*(res.position_m[1:] - TARGET.point_m[1:])) < CONTACT_ERROR_M
    assert abs(pitch_deg(res.rotation) - 90.0) < PITCH_TOLERANCE_DEG
    assert res.velocity_mps[0] == pytest.approx(1.0, abs=0.05)


def test_stage_switch_happens_at_epsilon(batch):
    res, tracker = batch["results"][3], batch["tracker"]
    log = res.log
    eps = tracker.epsilon_m
    stage = log.stage
    assert set(np.unique(stage)) == {2, 3}
    first3 = int(np.argmax(stage == 3))
    assert np.all(stage[:first3] == 2) and np.all(stage[first3:] == 3)  # once in stage III, stays
    d_x = TARGET.point_m[0] - log.state[:, 0]
    first_close = int(np.argmax(d_x < eps))
    assert first3 >= first_close  # never before d_x < epsilon
    assert d_x[first3] < eps
    assert log.t_s[first3] - log.t_s[first_close] <= 1.0 / tracker.rate_hz + 1e-9  # within one tick
    # flights that never come near the wall stay in stage II
    for i in (0, 1, 2):
        assert np.all(batch["results"][i].log.stage == 2)


def test_batch_equals_one_at_a_time(batch):
    trajs, launches = batch["trajs"], batch["launches"]
    for i in (1, 3):
        single = fly(batch["cls"](VEHICLE, TARGET), VEHICLE, SCENARIO, TARGET, [trajs[i]], [launches[i]], SIM)[0]
        together = batch["results"][i]
        assert single.outcome == together.outcome
        assert single.time_s == pytest.approx(together.time_s, abs=1e-12)
        np.testing.assert_allclose(single.position_m, together.position_m, atol=1e-10)
        np.testing.assert_allclose(single.velocity_mps, together.velocity_mps, atol=1e-10)
        np.testing.assert_allclose(single.rotation, together.rotation, atol=1e-10)


@pytest.mark.parametrize("name", sorted(TRACKERS))
def test_hover_on_the_reference_commands_hover_thrust(name):
    hover = PiecewisePolynomialTrajectory(np.array([0.0, 1.0]), np.array([[[-1.0, 0], [0.0, 0], [0.5, 0]]]))
    tracker = TRACKERS[name](VEHICLE, TARGET)
    tracker.reset([hover, hover], [launch_on(hover, 0), launch_on(hover, 1)], 1.0)
    state = State.hover(VEHICLE, np.array([[-1.0, 0.0, 0.5], [-1.0, 0.0, 0.5]]))
    u = tracker.command(0.0, state)
    np.testing.assert_allclose(u, VEHICLE.hover_thrust_n / 4, atol=1e-12)
    np.testing.assert_array_equal(tracker.stage(), [2, 2])


@pytest.mark.parametrize("name", sorted(TRACKERS))
def test_stage_three_is_sticky_and_per_flight(name):
    hover = PiecewisePolynomialTrajectory(np.array([0.0, 1.0]), np.array([[[-1.0, 0], [0.0, 0], [0.0, 0]]]))
    tracker = TRACKERS[name](VEHICLE, TARGET)
    eps = tracker.epsilon_m
    tracker.reset([hover, hover], [launch_on(hover, 0), launch_on(hover, 1)], 1.0)
    near = State.hover(VEHICLE, np.array([[-0.5 * eps, 0.0, 0.0], [-1.0, 0.0, 0.0]]))
    tracker.command(0.9, near)
    np.testing.assert_array_equal(tracker.stage(), [3, 2])
    far = State.hover(VEHICLE, np.array([[-1.0, 0.0, 0.0], [-2.0 * eps, 0.0, 0.0]]))
    tracker.command(0.902, far)
    np.testing.assert_array_equal(tracker.stage(), [3, 2])


@pytest.mark.parametrize("name", sorted(TRACKERS))
def test_stage_three_waits_for_the_end_of_the_plan(name):
    """Close to the wall early in a plan (a pass that turns back) keeps stage II; within switch_window_s of
    the plan's end the same position switches, and with switch_window_s = 0 it switches at once."""
    hover = PiecewisePolynomialTrajectory(np.array([0.0, 2.0]), np.array([[[-1.0, 0], [0.0, 0], [0.0, 0]]]))
    windowed = TRACKERS[name](VEHICLE, TARGET, {"switch_window_s": 0.5})
    at_once = TRACKERS[name](VEHICLE, TARGET, {"switch_window_s": 0.0})
    for tracker in (windowed, at_once):
        tracker.reset([hover], [launch_on(hover, 0)], 2.0)
    near = State.hover(VEHICLE, np.array([[-0.5 * windowed.epsilon_m, 0.0, 0.0]]))
    windowed.command(1.49, near)
    at_once.command(1.49, near)
    np.testing.assert_array_equal(windowed.stage(), [2])
    np.testing.assert_array_equal(at_once.stage(), [3])
    windowed.command(1.5, near)
    np.testing.assert_array_equal(windowed.stage(), [3])


def turning_perch(rate_radps, duration=2.0):
    """The perch of flight 3 still pitching up at ``rate_radps`` at contact: end jerk (0, 0, -rate g),
    so the specific thrust (-g, 0, 0) turns at that rate about y."""
    z = np.zeros(3)
    start = np.stack([[-1.0, 0.0, 0.0], z, z, z])
    end = np.stack([TARGET.point_m, [1.0, 0.0, 0.0], [-G, 0.0, -G], [0.0, 0.0, -rate_radps * G]])
    return septic(start, end, duration)


@pytest.mark.parametrize("name", sorted(TRACKERS))
def test_stage_three_with_the_plans_rate_reaches_the_perch_attitude_of_a_turning_plan(name):
    """A plan that reaches the wall at pitch 90 deg while still turning at 3 rad/s: with the paper's
    stage III (``Omega_ref = 0`` for the last ~20 ms) the rate loop brakes the rotation and the vehicle
    arrives short of 90 deg; keeping the plan's rate feed-forward (``perch_rate_feedforward``) it arrives
    at 90 deg, turning at the plan's rate."""
    plan = turning_perch(3.0)
    pitch_error, rate = {}, {}
    for keep in (False, True):
        tracker = TRACKERS[name](VEHICLE, TARGET, {"perch_rate_feedforward": keep})
        res = fly(tracker, VEHICLE, SCENARIO, TARGET, [plan], [launch_on(plan, 0)], SIM, record=[0])[0]
        assert res.outcome == "contact"
        assert res.log.stage[-1] == 3
        pitch_error[keep] = abs(pitch_deg(res.rotation) - 90.0)
        rate[keep] = -res.body_rate_radps[1]
    assert pitch_error[False] > 0.5
    assert pitch_error[True] < 0.2
    assert rate[True] == pytest.approx(3.0, rel=0.1)
    assert rate[False] < 2.0


@pytest.mark.parametrize("name", sorted(TRACKERS))
def test_stage_three_follows_a_plan_that_ends_short_of_upright_moved_to_end_at_the_perch_attitude(name):
    """A plan that reaches the wall at pitch 86 deg, turning at 3 rad/s (an rl rollout, say): with
    ``perch_rate_feedforward`` stage III's target is ``Q R_ref(t)``, Q the smallest rotation taking the
    plan's last thrust axis onto R_P's (here, the plan and R_P sharing their heading, ``R_P R_ref(T)^T``):
    it ends at R_P, and between two times it turns as the plan does; without the setting it is R_P
    throughout."""
    from perchbench.rotations import perch_attitude

    th = math.radians(86.0)
    z = np.zeros(3)
    end = np.stack([TARGET.point_m, [1.0, 0.0, 0.0], [-G * math.sin(th), 0.0, G * math.cos(th) - G], [0.0, 0.0, -3.0 * G]])
    plan = septic(np.stack([[-1.0, 0.0, 0.0], z, z, z]), end, 2.0)
    r_p = perch_attitude(0.0)[None]
    paper = TRACKERS[name](VEHICLE, TARGET, {"perch_rate_feedforward": False})
    paper.reset([plan], [launch_on(plan, 0)], plan.duration)
    target, keep, _, _ = paper.perch_reference(1.99, r_p, np.zeros((1, 3)))
    assert not keep[0]
    np.testing.assert_array_equal(target, r_p)
    tracker = TRACKERS[name](VEHICLE, TARGET, {"perch_turn": "step"})  # the blend: the test below
    assert tracker.config["perch_rate_feedforward"]
    tracker.reset([plan], [launch_on(plan, 0)], plan.duration)
    (a, keep_a, *_), (b, keep_b, *_) = (tracker.perch_reference(t, r_p, np.zeros((1, 3))) for t in (1.98, 1.998))
    assert keep_a[0] and keep_b[0]
    r_plan = flat_state(VEHICLE, plan.sample(np.array([1.98, 1.998, 2.0]))).attitude
    assert pitch_deg(r_plan[2]) == pytest.approx(86.0, abs=1e-6)
    np.testing.assert_allclose(a[0].T @ b[0], r_plan[0].T @ r_plan[1], atol=1e-9)  # the plan's own rotation
    np.testing.assert_allclose(b[0], r_p[0] @ r_plan[2].T @ r_plan[1], atol=1e-9)
    assert pitch_deg(b[0]) == pytest.approx(90.0 - 3.0 * 0.002 * 180 / math.pi, abs=0.05)  # 2 ms before R_P
    target, keep, _, _ = tracker.perch_reference(2.002, r_p, np.zeros((1, 3)))  # past the plan's end: R_P
    assert not keep[0]
    np.testing.assert_array_equal(target, r_p)


def perch_at_86_deg(left=np.eye(3), right=np.eye(3)):
    """A septic polynomial from hover 1 m out to the perch point, reaching it at pitch 86 deg, sampled at
    5 ms with the attitude ``left @ R_flat(t) @ right`` (a world rotation on the left, a body one on the
    right)."""
    th = math.radians(86.0)
    z = np.zeros(3)
    end = np.stack([TARGET.point_m, [1.0, 0.0, 0.0], [-G * math.sin(th), 0.0, G * math.cos(th) - G], [0.0, 0.0, -3.0 * G]])
    flat = septic(np.stack([[-1.0, 0.0, 0.0], z, z, z]), end, 2.0)
    t = np.linspace(0.0, 2.0, 401)
    s = flat.sample(t)
    return SampledTrajectory(t, s.position_m, s.velocity_mps, s.acceleration_mps2, s.jerk_mps3,
                             attitude=left @ flat_state(VEHICLE, s).attitude @ right)


@pytest.mark.parametrize("name", sorted(TRACKERS))
def test_stage_three_moves_the_plan_by_the_smallest_tilt_whatever_its_turn_about_the_thrust_axis(name):
    """A plan whose attitude is turned about its own thrust axis by 40 deg from R_P's heading (an rl
    rollout turns its heading while it flips): stage III's target keeps the plan's thrust axis in the
    plan's own vertical plane at every time and ends on R_P's; ``R_P R_ref(T)^T R_ref(t)`` would tilt it
    sideways, by about 40 deg x sin of the pitch still to come."""
    from perchbench.rotations import axis_angle, perch_attitude

    twist = axis_angle(np.array([0.0, 0.0, 1.0]), np.array(math.radians(40.0)))
    plan = perch_at_86_deg(right=twist)
    r_p = perch_attitude(0.0)[None]
    tracker = TRACKERS[name](VEHICLE, TARGET, {"perch_turn": "step"})
    tracker.reset([plan], [launch_on(plan, 0)], plan.duration)
    end_axis = tracker.table.end_attitude[0][:, 2]
    for when in (1.8, 1.95, 1.998):
        target, keep, _, _ = tracker.perch_reference(when, r_p, np.zeros((1, 3)))
        assert keep[0]
        assert abs(target[0, 1, 2]) < 1e-9  # b_z has no y component
        r_ref = tracker.table.attitude[0, tracker.table.index(when)]
        np.testing.assert_allclose(target[0] @ r_ref.T @ end_axis, [-1.0, 0.0, 0.0], atol=1e-12)
        old = r_p[0] @ tracker.table.end_attitude[0].T @ r_ref
        assert abs(old[1, 2]) > 1e-3  # what R_P R_ref(T)^T R_ref(t) would command


@pytest.mark.parametrize("name", sorted(TRACKERS))
def test_stage_three_blend_turns_onto_the_perch_axis_from_the_switch_to_the_plans_end(name):
    """A plan that reaches the wall with its thrust axis 8 deg to the side of the wall normal (the
    randomised policy's rollouts do): ``perch_turn = "step"`` moves the target by all of Q at the switch;
    ``"blend"`` starts on the plan's own attitude (no jump), is turned by half of Q's angle half-way to the
    plan's end and by all of it at the end, and its feed-forward rate adds to the plan's the rate of the
    target's turn away from the plan (finite differences over one control tick, to 1e-3 rad/s)."""
    from perchbench.rotations import axis_angle, perch_attitude, rotation_angle, vee
    from scipy.linalg import logm

    th = math.radians(86.0)
    plan = perch_at_86_deg(left=axis_angle(np.array([0.0, 0.0, 1.0]), np.array(math.radians(8.0))))
    r_p = perch_attitude(0.0)[None]
    near = np.array([[TARGET.point_m[0] - 0.05, 0.0, 0.0]])
    targets = {}
    for turn in ("step", "blend"):
        tracker = TRACKERS[name](VEHICLE, TARGET, {"perch_turn": turn})
        tracker.reset([plan], [launch_on(plan, 0)], plan.duration)
        tab = tracker.table
        assert tracker._update_stage(near, 1.9)[0]
        full = np.degrees(np.arccos(-tab.end_attitude[0][0, 2]))
        assert full == pytest.approx(math.degrees(math.acos(math.cos(math.radians(8.0)) * math.sin(th))), abs=1e-6)
        for when in (1.9, 1.95, 1.998):
            k = tab.index(when)
            target, keep, rate, _ = tracker.perch_reference(when, r_p, tab.body_rate_radps[:, k])
            assert keep[0]
            turned = float(np.degrees(rotation_angle(target[0], tab.attitude[0, k])))
            targets[turn, when] = turned, target[0], rate[0], k
        h = tab.dt_s
        if turn == "step":
            assert all(targets["step", w][0] == pytest.approx(full, abs=1e-9) for w in (1.9, 1.95, 1.998))
            continue
        assert targets["blend", 1.9][0] < 1e-9  # no jump at the switch
        assert targets["blend", 1.95][0] == pytest.approx(full * 0.5, abs=full * 0.5 * h / 0.1 + 1e-9)
        assert targets["blend", 1.998][0] == pytest.approx(full, abs=full * 2 * h / 0.1)
        k = targets["blend", 1.95][3]
        when = tab.dt_s * k  # on a tick
        a = tracker.perch_reference(when, r_p, tab.body_rate_radps[:, k])
        b = tracker.perch_reference(when + h, r_p, tab.body_rate_radps[:, k + 1])
        rates = [vee(np.real(logm(r0.T @ r1))) / h
                 for r0, r1 in ((a[0][0], b[0][0]), (tab.attitude[0, k], tab.attitude[0, k + 1]))]
        added = 0.5 * (a[2][0] + b[2][0]) - 0.5 * (tab.body_rate_radps[0, k] + tab.body_rate_radps[0, k + 1])
        assert np.linalg.norm(added) > 1.0  # Q's 8 deg over 0.1 s
        np.testing.assert_allclose(rates[0] - rates[1], added, atol=1e-3)


@pytest.mark.parametrize("name", sorted(TRACKERS))
def test_stage_three_drops_the_plans_rate_after_the_plans_end(name):
    """Past the plan's end the reference holds its last sample; stage III then commands the paper's zero
    rate whatever ``perch_rate_feedforward`` says; before it the setting changes the command."""
    from perchbench.rotations import perch_attitude

    plan = turning_perch(3.0)
    commands = {}
    for t in (plan.duration - 0.01, plan.duration + 0.01):
        s = plan.sample(np.array([min(t, plan.duration)]))
        state = State.make(s.position_m, s.velocity_mps, perch_attitude(0.0)[None])
        for keep in (False, True):
            tracker = TRACKERS[name](VEHICLE, TARGET, {"perch_rate_feedforward": keep})
            tracker.reset([plan], [launch_on(plan, 0)], plan.duration)
            commands[t, keep] = tracker.command(t, state)
            np.testing.assert_array_equal(tracker.stage(), [3])
    assert not np.allclose(commands[plan.duration - 0.01, True], commands[plan.duration - 0.01, False])
    np.testing.assert_allclose(commands[plan.duration + 0.01, True], commands[plan.duration + 0.01, False],
                               atol=1e-12)


@pytest.mark.parametrize("mode", ["norm", "projected"])
def test_pd_geometric_perch_thrust_when_short_of_the_wall(mode):
    """Stage III, perched attitude (b_z = -x), stopped 1 cm short of the wall while the reference moves on
    at 1 m/s: the position loop asks for a push towards the wall, which b_z = -x cannot make. ``norm``
    (the paper's T_c = m |a_c - g|) commands that force's magnitude, pointing away from the wall;
    ``projected`` commands its component along the body axis, here none (every motor at its minimum)."""
    from perchbench.rotations import perch_attitude

    ramp = PiecewisePolynomialTrajectory(np.array([0.0, 1.0]),
                                         np.array([[[-1.01, 1.0], [0.0, 0.0], [0.0, 0.0]]]))
    tracker = PDGeometricTracker(VEHICLE, TARGET, {"perch_thrust": mode, "perch_turn": "step"})  # R_P at once
    tracker.reset([ramp], [launch_on(ramp, 0)], 1.0)
    state = State.make(np.array([[-0.01, 0.0, 0.0]]), np.zeros((1, 3)), perch_attitude(0.0)[None])
    t = 0.99  # reference at x = -0.02, 1 m/s towards the wall, inside the switch window
    u = tracker.command(t, state)
    np.testing.assert_array_equal(tracker.stage(), [3])
    k_x, k_v = tracker.position_gains()
    a_c = k_x * (np.array([-1.01 + t, 0.0, 0.0]) - state.position_m[0]) + k_v * np.array([1.0, 0.0, 0.0])
    f = VEHICLE.mass_kg * (a_c - VEHICLE.gravity_vector)
    assert f[0] > 0  # a pull towards the wall
    if mode == "norm":
        assert u.sum() == pytest.approx(np.linalg.norm(f), rel=1e-9)
    else:
        np.testing.assert_allclose(u, VEHICLE.thrust_min_n, atol=1e-12)


@pytest.mark.parametrize("name", sorted(TRACKERS))
def test_gains_come_from_the_config_file_and_can_be_overridden(name):
    cls = TRACKERS[name]
    default = cls(VEHICLE, TARGET)
    assert default.rate_hz == 500.0
    assert default.epsilon_m == pytest.approx(0.1)
    manual = {"gains": "manual"} if name == "pd-geometric" else {}  # pd-geometric derives k_x unless manual
    custom = cls(VEHICLE, TARGET, {"epsilon_m": 0.02, "k_x": [1.0, 2.0, 3.0], **manual})
    assert custom.epsilon_m == 0.02
    np.testing.assert_array_equal(custom.k_x, [1.0, 2.0, 3.0])


@pytest.mark.parametrize("name", sorted(TRACKERS))
def test_saturated_motors_keep_the_priority_the_config_names(name):
    """A roll/pitch torque beyond what is left at nearly full collective thrust: "torque" keeps it whole by
    lowering the thrust, "thrust" keeps the thrust and scales the torque (perchbench.allocation)."""
    from perchbench.allocation import motor_thrusts
    from perchbench.model import wrench

    torque, thrust = np.array([[0.25, -0.1, 0.0]]), np.array([3.9 * VEHICLE.thrust_max_n])
    kept = {}
    for priority in ("thrust", "torque"):
        tracker = TRACKERS[name](VEHICLE, TARGET, {"saturation_priority": priority, "thrust_boost_max": 0.05})
        u = tracker.motor_thrusts(torque, thrust)
        np.testing.assert_array_equal(u, motor_thrusts(VEHICLE, torque, thrust, priority, 0.05))
        kept[priority] = wrench(VEHICLE, u)
    np.testing.assert_allclose(kept["torque"][0][0, :2], torque[0, :2], atol=1e-12)
    assert kept["torque"][1][0] < thrust[0]
    np.testing.assert_allclose(kept["thrust"][1][0], thrust[0], atol=1e-12)
    assert np.linalg.norm(kept["thrust"][0][0, :2]) < 0.9 * np.linalg.norm(torque[0, :2])
    assert TRACKERS[name](VEHICLE, TARGET).config["saturation_priority"] == "torque"  # the default


def test_angular_acceleration_feedforward_tightens_attitude_tracking():
    """On a fast circle (3 rad/s) the reference's angular acceleration is non-zero; feeding it forward
    (``angular_acceleration_feedforward``) must reduce the attitude error of pd-geometric."""
    trajs, launches = flights()
    errs = {}
    for ff in (False, True):
        tracker = PDGeometricTracker(VEHICLE, TARGET, {"angular_acceleration_feedforward": ff})
        res = fly(tracker, VEHICLE, SCENARIO, TARGET, trajs[:1], launches[:1], SIM, record=[0])[0]
        log = res.log
        ref = flat_state(VEHICLE, trajs[0].sample(np.clip(log.t_s, 0, trajs[0].duration))).attitude
        rot = log.state[:, 6:15].reshape(-1, 3, 3)
        cos = (np.einsum("kij,kij->k", ref, rot) - 1) / 2
        errs[ff] = np.degrees(np.arccos(np.clip(cos, -1, 1)))[log.t_s > 0.5].mean()
    assert errs[True] < 0.7 * errs[False], errs


def test_desired_attitude_plan_equals_heading_on_flatness_references():
    """With flatness references R_ref = rotation_from_thrust_axis(b_z_ref, psi), tilting R_ref onto b_zc
    (``desired_attitude = "plan"``) differs from the heading construction only at second order in the
    tracking error: flights on their reference agree to 0.1 mm, the one launched 20 cm off to 3 mm."""
    trajs, launches = flights()
    out = {}
    for mode in ("heading", "plan"):
        tracker = PDGeometricTracker(VEHICLE, TARGET, {"desired_attitude": mode})
        res = fly(tracker, VEHICLE, SCENARIO, TARGET, trajs, launches, SIM, record=range(len(launches)))
        out[mode] = [r.log.state[:, 0:3] for r in res]
    for i, (a, b) in enumerate(zip(out["heading"], out["plan"])):
        n = min(len(a), len(b))
        assert np.max(np.abs(a[:n] - b[:n])) < (3e-3 if i == 2 else 1e-4)


def test_desired_attitude_must_be_known():
    from perchbench.errors import UserInputError

    with pytest.raises(UserInputError, match="'heading' or 'plan'"):
        PDGeometricTracker(VEHICLE, TARGET, {"desired_attitude": "lee"})


def test_se3_gains_follow_the_vehicle():
    """se3's gains (m omega^2, J omega^2 of the reference vehicle) scale with the flown vehicle's mass and
    inertia: the crazyflie gets the default vehicle's loop frequencies, and follows the same circle."""
    cf = load_vehicle("crazyflie")
    scaled, raw = SE3Tracker(cf, TARGET), SE3Tracker(cf, TARGET, {"scale_gains_to_vehicle": False})
    np.testing.assert_allclose(scaled.k_x, raw.k_x * cf.mass_kg / 1.0)
    np.testing.assert_allclose(scaled.k_R, raw.k_R * np.diag(cf.inertia_kgm2) / np.array([0.0023, 0.0023, 0.004]))
    ref = SE3Tracker(VEHICLE, TARGET)
    np.testing.assert_allclose(ref.k_x, SE3Tracker(VEHICLE, TARGET, {"scale_gains_to_vehicle": False}).k_x)
    # natural frequency of the position loop sqrt(k_x / m): the same on both vehicles
    np.testing.assert_allclose(np.sqrt(scaled.k_x / cf.mass_kg), np.sqrt(ref.k_x / VEHICLE.mass_kg))
    trajs, launches = flights()
    res = fly(scaled, cf, SCENARIO, TARGET, trajs[:1], launches[:1], SIM, record=[0])[0]
    _, err = position_error(res, trajs[0].duration)
    assert err.max() < ON_TRAJECTORY_MAX_ERROR_M


@pytest.mark.slow
def test_torque_first_saturation_keeps_se3_on_the_rl_plans_pitch_up():
    """The nominal policy's rl plans saturate the motors during their pitch-up: keeping the torque there (the
    default) holds se3's contact pitch to the plans' (SD <= 0.5 deg, the nominal target); keeping the thrust
    leaves a tail of flights that reach the wall more than 1 deg off (measured on these launches: 9 of 150
    against 1)."""
    from pathlib import Path

    import perchbench
    from perchbench.config import load_settings_file

    nominal = load_settings_file(Path(__file__).resolve().parents[1] / "benchmarks" / "settings" / "rl_nominal.toml")
    spread, far = {}, {}
    for priority in ("thrust", "torque"):
        df = perchbench.run(planners=["rl"], trackers=["se3"], n=150, seed=3, se3={"saturation_priority": priority},
                            **nominal)
        assert df.success.all()
        spread[priority] = df.pitch_deg.std()
        far[priority] = int(((df.pitch_deg - 90).abs() > 1.0).sum())
    assert spread["torque"] <= 0.5 and spread["torque"] < spread["thrust"], spread
    assert 3 * far["torque"] <= far["thrust"], far


def _attitude_error_deg(traj, result, after_s=0.5):
    log = result.log
    ref = flat_state(result_vehicle(result), traj.sample(np.clip(log.t_s, 0, traj.duration))).attitude
    rot = log.state[:, 6:15].reshape(-1, 3, 3)
    cos = (np.einsum("kij,kij->k", ref, rot) - 1) / 2
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))[log.t_s > after_s].mean()


LAGGED = dataclasses.replace(VEHICLE, motor_time_constant_s=0.04)


def result_vehicle(_result):
    return VEHICLE  # the flatness attitude of a trajectory does not depend on the motors


@pytest.mark.parametrize("name", sorted(TRACKERS))
def test_motor_lag_lead_is_tau_times_the_thrusts_rate_of_change(name):
    """The lead of the collective thrust is tau dT_ref/dt, T_ref = m |a - g| of the plan, whose rate is
    m (a - g) . j / |a - g| in closed form; it is one-sided at the plan's last tick and zero after it."""
    traj = polynomial()
    tracker = TRACKERS[name](LAGGED, TARGET)
    tracker.reset([traj], [launch_on(traj, 0)], traj.duration + 0.5)
    tab = tracker.table
    for t in (0.3, 1.1, 2.6):
        k = tab.index(t)
        s = traj.sample(np.array([tab.t_s[k]]))
        spec = s.acceleration_mps2[0] - VEHICLE.gravity_vector
        rate = VEHICLE.mass_kg * spec @ s.jerk_mps3[0] / np.linalg.norm(spec)
        accel, thrust = tracker.motor_lag_lead(k, 0.04)
        assert thrust[0] == pytest.approx(0.04 * rate, rel=1e-4, abs=1e-9)
        next_, prev = tab.body_accel_radps2[0, k + 1], tab.body_accel_radps2[0, k - 1]
        np.testing.assert_allclose(accel[0], 0.04 * (next_ - prev) / (2 * tab.dt_s), rtol=1e-12)
    last = tab.index(traj.duration)
    _, at_end = tracker.motor_lag_lead(last, 0.04)
    assert at_end[0] == pytest.approx(0.04 * (tab.thrust_n[0, last] - tab.thrust_n[0, last - 1]) / tab.dt_s)
    accel, after = tracker.motor_lag_lead(last + 1, 0.04)
    assert after[0] == 0.0 and np.all(accel == 0.0)


@pytest.mark.parametrize("name", sorted(TRACKERS))
def test_motor_lag_feedforward_tightens_tracking_on_a_vehicle_whose_motors_lag(name):
    """On a vehicle whose motors lag by 40 ms, leading the feed-forward through the lag must cut the
    attitude error on the fast circle (3 rad/s), and not add to the position error; with ideal motors it
    is a no-op."""
    trajs, launches = flights()
    errs, rms = {}, {}
    for on in (False, True):
        tracker = TRACKERS[name](LAGGED, TARGET, {"motor_lag_feedforward": on})
        res = fly(tracker, LAGGED, SCENARIO, TARGET, trajs[:1], launches[:1], SIM, record=[0])[0]
        errs[on], rms[on] = _attitude_error_deg(trajs[0], res), res.tracking_rms_m
    assert errs[True] < 0.5 * errs[False], errs
    assert rms[True] <= rms[False], rms
    ideal = [fly(TRACKERS[name](VEHICLE, TARGET, {"motor_lag_feedforward": on}), VEHICLE, SCENARIO, TARGET,
                 trajs, launches, SIM)[-1] for on in (False, True)]
    np.testing.assert_array_equal(ideal[0].position_m, ideal[1].position_m)
