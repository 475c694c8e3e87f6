"""Tests of perchbench.model against analytic cases: hover, free fall, torque-free rigid body,
single-motor torques, convergence order of RK4 and Euler, conservation laws, SO(3), batching and the
first-order motor model."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from perchbench.model import STATE_SIZE, State, derivative, step, wrench
from perchbench.rotations import axis_angle, expm_so3, hat
from perchbench.problem.vehicle import Vehicle, load_vehicle

G = np.array([0.0, 0.0, -9.81])
RNG = np.random.Generator(np.random.PCG64(7))


@pytest.fixture(scope="module")
def quad() -> Vehicle:
    return load_vehicle("default")


def asymmetric(tau_m: float = 0.0) -> Vehicle:
    """A body with three distinct principal moments, so that torque-free motion is not trivial."""
    return Vehicle("asym", 1.0, np.diag([1e-3, 2e-3, 3e-3]), 0.17, 0.016, 0.0, 6.5, motor_time_constant_s=tau_m)


def simulate(vehicle, state, command, dt, n, integrator="rk4"):
    command = np.asarray(command, float)
    for _ in range(n):
        state = step(vehicle, state, command, dt, integrator)
    return state


def energy(vehicle, s: State) -> np.ndarray:
    """Kinetic + potential + rotational energy (N,)."""
    m, j = vehicle.mass_kg, vehicle.inertia_kgm2
    w = s.body_rate_radps
    return (0.5 * m * np.sum(s.velocity_mps**2, -1) + m * vehicle.gravity_mps2 * s.position_m[:, 2]
            + 0.5 * np.einsum("ni,ij,nj->n", w, j, w))


def world_angular_momentum(vehicle, s: State) -> np.ndarray:
    """R J Omega (N, 3)."""
    return np.einsum("nij,jk,nk->ni", s.rotation, vehicle.inertia_kgm2, s.body_rate_radps)


def orthonormality_error(r: np.ndarray) -> float:
    return float(np.max(np.abs(np.swapaxes(r, -1, -2) @ r - np.eye(3))))


# -------------------------------------------------------------------------------------------- hover
@pytest.mark.parametrize("integrator", ["rk4", "euler"])
@pytest.mark.parametrize("preset", ["default", "crazyflie"])
def test_hover_is_an_equilibrium(preset, integrator):
    v = load_vehicle(preset)
    p0 = np.array([[-1.0, 0.2, 0.5], [0.0, 0.0, 0.0], [3.0, -2.0, 10.0]])
    s = State.hover(v, p0)
    np.testing.assert_allclose(s.motor_thrust_n, v.mass_kg * 9.81 / 4)
    cmd = np.full((3, 4), v.mass_kg * 9.81 / 4)
    # the derivative itself vanishes
    np.testing.assert_allclose(derivative(v, s.array, cmd)[:, 3:], 0.0, atol=1e-13)
    s1 = simulate(v, s, cmd, 1e-3, 1000, integrator)  # 1 s
    np.testing.assert_allclose(s1.position_m, p0, atol=1e-12)
    np.testing.assert_allclose(s1.velocity_mps, 0.0, atol=1e-12)
    np.testing.assert_allclose(s1.rotation, np.broadcast_to(np.eye(3), (3, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(s1.body_rate_radps, 0.0, atol=1e-12)
    np.testing.assert_allclose(s1.motor_thrust_n, cmd, atol=0)


def test_hover_with_yaw_is_an_equilibrium(quad):
    r = axis_angle([0.0, 0.0, 1.0], 1.1)
    s = State.make([[0.0, 0.0, 1.0]], [[0.0, 0.0, 0.0]], r[None], motor_thrust_n=[[9.81 / 4] * 4])
    s1 = simulate(quad, s, np.full((1, 4), 9.81 / 4), 1e-3, 500)
    np.testing.assert_allclose(s1.position_m, [[0.0, 0.0, 1.0]], atol=1e-12)
    np.testing.assert_allclose(s1.rotation[0], r, atol=1e-12)


def test_hover_thrust_off_by_one_percent_accelerates(quad):
    # guards the equilibrium test: a 1 % thrust excess must show up as 0.0981 m/s^2 upwards
    s = State.hover(quad, np.zeros((1, 3)))
    cmd = np.full((1, 4), 1.01 * 9.81 / 4)
    s1 = simulate(quad, s, cmd, 1e-3, 1000)
    np.testing.assert_allclose(s1.velocity_mps[0], [0.0, 0.0, 0.01 * 9.81], rtol=1e-10)
    np.testing.assert_allclose(s1.position_m[0], [0.0, 0.0, 0.5 * 0.01 * 9.81], rtol=1e-10)


# ---------------------------------------------------------------------------------------- free fall
def torque_free_axisymmetric(j_perp, j_axis, r0, w0, t):
    """Closed-form torque-free motion of a body with J = diag(a, a, b):
    R(t) = exp(t hat(L / a)) R0 exp(-lam t hat(e3)), Omega(t) = Rz(lam t) (w1, w2) , w3 constant,
    with L = R0 J w0 and lam = (b - a) / a * w3."""
    lam = (j_axis - j_perp) / j_perp * w0[2]
    ang_mom = r0 @ (np.diag([j_perp, j_perp, j_axis]) @ w0)
    r = expm_so3(t * ang_mom / j_perp) @ r0 @ expm_so3(np.array([0.0, 0.0, -lam * t]))
    c, s = np.cos(lam * t), np.sin(lam * t)
    w = np.array([c * w0[0] - s * w0[1], s * w0[0] + c * w0[1], w0[2]])
    return r, w


def test_free_fall_rk4_matches_analytic(quad):
    x0 = np.array([-1.2, 0.3, 0.4])
    v0 = np.array([0.5, -0.2, 1.5])
    r0 = axis_angle(np.array([0.6, 0.0, 0.8]), 0.7)
    w0 = np.array([1.5, -2.0, 3.0])
    s = State.make(x0[None], v0[None], r0[None], w0[None])
    dt, n = 1e-3, 1000
    zero = np.zeros((1, 4))
    for k in range(1, n + 1):
        s = step(quad, s, zero, dt, "rk4")
        if k % 250 == 0:
            t = k * dt
            np.testing.assert_allclose(s.position_m[0], x0 + v0 * t + 0.5 * G * t**2, atol=1e-9, rtol=0)
            np.testing.assert_allclose(s.velocity_mps[0], v0 + G * t, atol=1e-9, rtol=0)
            r_exact, w_exact = torque_free_axisymmetric(0.0023, 0.004, r0, w0, t)
            np.testing.assert_allclose(s.rotation[0], r_exact, atol=1e-9)
            np.testing.assert_allclose(s.body_rate_radps[0], w_exact, atol=1e-9)
    # the body really precessed (the analytic check is not trivial)
    assert np.linalg.norm(s.body_rate_radps[0, :2] - w0[:2]) > 1.0


def test_torque_free_closed_form_is_a_solution():
    # sanity check of the reference used above: dR/dt = R hat(Omega), J dOmega/dt = -Omega x J Omega
    a, b = 0.0023, 0.004
    r0 = axis_angle(np.array([0.0, 1.0, 0.0]), 0.3)
    w0 = np.array([1.0, 2.0, -3.0])
    h, t = 1e-5, 0.37
    rp, wp = torque_free_axisymmetric(a, b, r0, w0, t + h)
    rm, wm = torque_free_axisymmetric(a, b, r0, w0, t - h)
    r, w = torque_free_axisymmetric(a, b, r0, w0, t)
    np.testing.assert_allclose((rp - rm) / (2 * h), r @ hat(w), atol=1e-8)
    j = np.diag([a, a, b])
    np.testing.assert_allclose(j @ (wp - wm) / (2 * h), -np.cross(w, j @ w), atol=1e-9)


def test_free_fall_euler_matches_its_discrete_solution(quad):
    # explicit Euler: x_n = x0 + v0 t_n + g t_n (t_n - h) / 2 exactly, v_n = v0 + g t_n
    x0 = np.array([-1.0, 0.0, 2.0])
    v0 = np.array([1.0, 0.5, 0.0])
    s = State.make(x0[None], v0[None], np.eye(3)[None])
    dt, n = 2e-3, 500
    s = simulate(quad, s, np.zeros((1, 4)), dt, n, "euler")
    t = n * dt
    np.testing.assert_allclose(s.position_m[0], x0 + v0 * t + 0.5 * G * t * (t - dt), atol=1e-10)
    np.testing.assert_allclose(s.velocity_mps[0], v0 + G * t, atol=1e-10)
    # and its first-order error against the continuous solution is g t h / 2
    err = s.position_m[0] - (x0 + v0 * t + 0.5 * G * t**2)
    np.testing.assert_allclose(err, [0.0, 0.0, -0.5 * G[2] * t * dt], atol=1e-10)


def test_external_force(quad):
    s = State.hover(quad, np.zeros((1, 3)))
    f = np.array([[2.0, -1.0, 0.5]])
    s1 = step(quad, s, np.full((1, 4), 9.81 / 4), 0.1, external_force_n=f)
    np.testing.assert_allclose(s1.velocity_mps, f / quad.mass_kg * 0.1, rtol=1e-13)


# ------------------------------------------------------------------------------------- motor torques
# documented in vehicle.py: motor 1 (-,-) CW, 2 (+,+) CW, 3 (-,+) CCW, 4 (+,-) CCW
TORQUE_SIGNS = {1: (-1, +1, +1), 2: (+1, -1, +1), 3: (+1, +1, -1), 4: (-1, -1, -1)}


@pytest.mark.parametrize("motor", [1, 2, 3, 4])
def test_single_motor_angular_acceleration_sign(quad, motor):
    cmd = np.zeros((1, 4))
    cmd[0, motor - 1] = 3.0
    s = State.make(np.zeros((1, 3)), np.zeros((1, 3)), np.eye(3)[None])
    dx = derivative(quad, s.array, cmd)
    d = quad.arm_length_m / np.sqrt(2.0)
    c = quad.torque_coefficient_m
    sx, sy, sz = TORQUE_SIGNS[motor]
    expected_tau = np.array([sx * d * 3.0, sy * d * 3.0, sz * c * 3.0])
    np.testing.assert_allclose(wrench(quad, cmd)[0][0], expected_tau, rtol=1e-14)
    np.testing.assert_allclose(dx[0, 15:18], expected_tau / np.diag(quad.inertia_kgm2), rtol=1e-13)
    np.testing.assert_allclose(dx[0, 3:6], [0.0, 0.0, 3.0 - 9.81], rtol=1e-14)
    # a short step from rest spins the body up with those signs
    s1 = step(quad, s, cmd, 1e-3)
    assert tuple(np.sign(s1.body_rate_radps[0])) == TORQUE_SIGNS[motor]
    np.testing.assert_allclose(s1.body_rate_radps[0], expected_tau / np.diag(quad.inertia_kgm2) * 1e-3,
                               rtol=1e-4)


def test_roll_torque_tilts_thrust_towards_minus_y(quad):
    # positive tau_x (motors 2 and 3, on the +y side, stronger) rolls right: b_z gains a -y component
    extra = np.array([[0.0, 0.05, 0.05, 0.0]])
    s = State.hover(quad, np.zeros((1, 3)))
    s1 = simulate(quad, s, 9.81 / 4 + extra - extra.mean(), 1e-3, 100)
    assert s1.body_rate_radps[0, 0] > 0 and s1.rotation[0, 1, 2] < 0


# ------------------------------------------------------------------------------------- convergence
def maneuver(vehicle):
    """A nontrivial maneuver: constant non-hover thrusts, tilted start, nonzero body rates."""
    r0 = axis_angle(np.array([1.0, 2.0, 2.0]) / 3.0, 0.5)
    s0 = State.make([[-1.0, 0.2, 0.3]], [[0.4, -0.3, 0.2]], r0[None], [[1.0, -0.5, 2.0]],
                    motor_thrust_n=[[1.5, 2.0, 3.5, 2.2]])
    cmd = np.array([[2.45 + 0.02, 2.45 - 0.03, 2.45 + 0.01, 2.45 + 0.005]]) * vehicle.mass_kg
    return s0, cmd


def reference_solution(vehicle, s0, cmd, t_end):
    sol = solve_ivp(lambda t, y: derivative(vehicle, y[None], cmd)[0], (0.0, t_end), s0.array[0],
                    method="DOP853", rtol=1e-13, atol=1e-14)
    assert sol.success
    y = sol.y[:, -1]
    if vehicle.motor_time_constant_s <= 0:
        y[18:22] = cmd[0]
    return y


def observed_orders(vehicle, integrator, dts, t_end):
    s0, cmd = maneuver(vehicle)
    ref = reference_solution(vehicle, s0, cmd, t_end)
    errors = []
    for dt in dts:
        n = int(round(t_end / dt))
        s = simulate(vehicle, s0, cmd, dt, n, integrator)
        errors.append(np.max(np.abs(s.array[0] - ref)))
    errors = np.array(errors)
    return np.log2(errors[:-1] / errors[1:]), errors


@pytest.mark.parametrize("tau_m", [0.0, 0.05])
def test_rk4_is_fourth_order(tau_m):
    v = asymmetric(tau_m)
    orders, errors = observed_orders(v, "rk4", [0.02, 0.01, 0.005], 1.0)
    assert errors[-1] > 1e-11, errors  # well above the reference's accuracy
    assert np.all((orders > 3.7) & (orders < 4.3)), (orders, errors)


@pytest.mark.parametrize("tau_m", [0.0, 0.05])
def test_euler_is_first_order(tau_m):
    v = asymmetric(tau_m)
    orders, errors = observed_orders(v, "euler", [2e-3, 1e-3, 5e-4], 0.5)
    assert np.all((orders > 0.9) & (orders < 1.1)), (orders, errors)


# ------------------------------------------------------------------------------------ conservation
def rotational_energy(vehicle, s: State) -> np.ndarray:
    w = s.body_rate_radps
    return 0.5 * np.einsum("ni,ij,nj->n", w, vehicle.inertia_kgm2, w)


@pytest.fixture(scope="module")
def free_spin():
    """10 000 RK4 steps (dt 1 ms, 10 s) of an asymmetric body, J = diag(1, 2, 3) g m^2, without thrust,
    spinning at ~8 rad/s about non-principal axes (one near the unstable intermediate axis), plus one
    forced vehicle in the same batch (for the SO(3) check only); and 2 500 steps at dt 2 ms (5 s) to
    show that what drift remains is RK4's truncation error."""
    v = asymmetric()
    r0 = np.stack([axis_angle(np.array([0.0, 0.6, 0.8]), 0.4), np.eye(3), axis_angle([1.0, 0, 0], 1.0)])
    w0 = np.array([[0.5, 8.0, 1.0], [5.0, -3.0, 6.0], [1.0, 1.0, 1.0]])
    s0 = State.make([[0.0, 0.0, 0.0], [-1.0, 0.5, 2.0], [0.0, 0.0, 0.0]],
                    [[1.0, 0.0, 2.0], [0.0, -0.3, 0.0], [0.0, 0.0, 0.0]], r0, w0)
    cmd = np.zeros((3, 4))
    cmd[2] = [2.5, 2.6, 2.4, 2.45]  # forced: not conservative, only for the SO(3) check
    free = slice(0, 2)
    e0, erot0 = energy(v, s0)[free], rotational_energy(v, s0)[free]
    l0 = world_angular_momentum(v, s0)[free]
    out = {"vehicle": v, "s0": s0, "omega": np.linalg.norm(w0[free], axis=-1).max()}
    for dt, n in ((1e-3, 10_000), (2e-3, 2_500)):
        s = s0
        rec = {"energy": 0.0, "energy_scale": 0.0, "rot_energy_rel": 0.0, "momentum_rel": 0.0, "ortho": 0.0,
               "rot_energy_rel_5s": 0.0, "momentum_rel_5s": 0.0}
        for k in range(1, n + 1):
            s = step(v, s, cmd, dt, "rk4")
            if k % 50 == 0:
                e = energy(v, s)[free]
                scale = (0.5 * v.mass_kg * np.sum(s.velocity_mps[free] ** 2, -1)
                         + v.mass_kg * 9.81 * np.abs(s.position_m[free, 2]) + rotational_energy(v, s)[free])
                rec["energy"] = max(rec["energy"], np.max(np.abs(e - e0)))
                rec["energy_scale"] = max(rec["energy_scale"], np.max(scale))
                rot = np.max(np.abs(rotational_energy(v, s)[free] - erot0) / erot0)
                mom = np.max(np.linalg.norm(world_angular_momentum(v, s)[free] - l0, axis=-1)
                             / np.linalg.norm(l0, axis=-1))
                rec["rot_energy_rel"] = max(rec["rot_energy_rel"], rot)
                rec["momentum_rel"] = max(rec["momentum_rel"], mom)
                if k * dt <= 5.0 + 1e-9:
                    rec["rot_energy_rel_5s"] = rec["rot_energy_rel"]
                    rec["momentum_rel_5s"] = rec["momentum_rel"]
                rec["ortho"] = max(rec["ortho"], orthonormality_error(s.rotation))
        rec["state"] = s
        rec["det"] = np.linalg.det(s.rotation)
        out[dt] = rec
    return out


def rk4_budget(omega, dt, t_end):
    """Relative drift allowed for RK4 on the rigid body: the 5th-order Taylor remainder per step,
    (|Omega| dt)^5 / 120, accumulated over t_end / dt steps."""
    return (omega * dt) ** 5 / 120 * (t_end / dt)


def test_energy_conserved_without_input(free_spin):
    fine = free_spin[1e-3]
    # translation (v' = g, x' = v) is polynomial in t, which RK4 integrates exactly: only round-off on
    # terms of up to ~5 kJ (a 10 s fall) remains; rotation is held to RK4's truncation budget
    erot0 = rotational_energy(free_spin["vehicle"], free_spin["s0"])[:2].max()
    budget = 1e-13 * fine["energy_scale"] + rk4_budget(free_spin["omega"], 1e-3, 10.0) * erot0
    assert fine["energy"] < budget, (fine["energy"], budget)
    assert fine["rot_energy_rel"] < rk4_budget(free_spin["omega"], 1e-3, 10.0)


def test_rotational_drift_is_rk4_truncation_error(free_spin):
    # doubling dt multiplies the drift by ~2^4 (a modelling error, e.g. a wrong gyroscopic term, would
    # give an O(1) drift independent of dt)
    fine, coarse = free_spin[1e-3], free_spin[2e-3]
    assert coarse["rot_energy_rel_5s"] < rk4_budget(free_spin["omega"], 2e-3, 5.0)
    ratio = coarse["rot_energy_rel_5s"] / fine["rot_energy_rel_5s"]
    assert 8.0 < ratio < 32.0, ratio
    ratio = coarse["momentum_rel_5s"] / fine["momentum_rel_5s"]
    assert 8.0 < ratio < 32.0, ratio


def test_angular_momentum_conserved_without_input(free_spin):
    v, s0 = free_spin["vehicle"], free_spin["s0"]
    assert free_spin[1e-3]["momentum_rel"] < rk4_budget(free_spin["omega"], 1e-3, 10.0)
    # the motion is nontrivial: the body rates changed a lot while R J Omega stayed put
    s = free_spin[1e-3]["state"]
    assert np.min(np.linalg.norm(s.body_rate_radps[:2] - s0.body_rate_radps[:2], axis=-1)) > 1.0


def test_rotation_stays_orthonormal(free_spin):
    for dt in (1e-3, 2e-3):
        assert free_spin[dt]["ortho"] < 1e-12
        np.testing.assert_allclose(free_spin[dt]["det"], 1.0, atol=1e-12)


def test_rotation_stays_orthonormal_euler():
    # explicit Euler alone would leave SO(3) at O(dt^2) per step; the projection keeps it on
    v = asymmetric()
    s = State.make(np.zeros((2, 3)), np.zeros((2, 3)), np.broadcast_to(np.eye(3), (2, 3, 3)),
                   [[0.3, 4.0, 0.5], [5.0, -3.0, 2.0]])
    worst = 0.0
    for k in range(10_000):
        s = step(v, s, np.zeros((2, 4)), 1e-3, "euler")
        if k % 100 == 99:
            worst = max(worst, orthonormality_error(s.rotation))
    assert worst < 1e-12
    np.testing.assert_allclose(np.linalg.det(s.rotation), 1.0, atol=1e-12)


# -------------------------------------------------------------------------------------------- batch
@pytest.mark.parametrize("integrator", ["rk4", "euler"])
@pytest.mark.parametrize("tau_m", [0.0, 0.03])
def test_batch_equals_singles(integrator, tau_m):
    v = asymmetric(tau_m)
    n = 5
    rot = expm_so3(RNG.normal(size=(n, 3)))
    s = State.make(RNG.normal(size=(n, 3)), RNG.normal(size=(n, 3)), rot, RNG.normal(size=(n, 3)),
                   RNG.uniform(1.0, 4.0, size=(n, 4)))
    cmd = RNG.uniform(1.0, 4.0, size=(n, 4))
    force = RNG.normal(size=(n, 3))
    batch = s
    singles = [State(s.array[i:i + 1].copy()) for i in range(n)]
    for _ in range(30):
        batch = step(v, batch, cmd, 2e-3, integrator, external_force_n=force)
        singles = [step(v, si, cmd[i:i + 1], 2e-3, integrator, external_force_n=force[i:i + 1])
                   for i, si in enumerate(singles)]
    assert batch.array.shape == (n, STATE_SIZE)
    np.testing.assert_allclose(batch.array, np.concatenate([si.array for si in singles]), rtol=1e-13,
                               atol=1e-14)
    # and the vehicles in the batch really differ
    assert np.min(np.abs(np.diff(batch.position_m[:, 0]))) > 1e-3


def test_step_does_not_modify_its_input(quad):
    s = State.hover(quad, np.zeros((2, 3)))
    before = s.array.copy()
    step(quad, s, np.full((2, 4), 3.0), 1e-2)
    np.testing.assert_array_equal(s.array, before)


# ---------------------------------------------------------------------------------------- motor lag
def test_ideal_motor_follows_the_command(quad):
    s = State.hover(quad, np.zeros((1, 3)))
    cmd = np.array([[1.0, 2.0, 3.0, 4.0]])
    s1 = step(quad, s, cmd, 1e-3)
    np.testing.assert_array_equal(s1.motor_thrust_n, cmd)


def test_motor_time_constant_step_response_rk4():
    tau = 0.03
    v = load_vehicle("default").scaled(motor_time_constant_s=tau)
    s = State.make(np.zeros((1, 3)), np.zeros((1, 3)), np.eye(3)[None], motor_thrust_n=np.zeros((1, 4)))
    u = np.array([[1.0, 2.0, 3.0, 4.0]])
    # at the first instant the motors still produce nothing: pure free fall
    np.testing.assert_allclose(derivative(v, s.array, u)[0, 3:6], G, atol=1e-15)
    np.testing.assert_allclose(derivative(v, s.array, u)[0, 18:22], u[0] / tau, rtol=1e-14)
    dt = 1e-3
    z = -dt / tau
    rk4_factor = 1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24  # RK4's amplification on x' = -x / tau
    for k in range(1, 151):
        s = step(v, s, u, dt, "rk4")
        t = k * dt
        # RK4's own discrete solution exactly, and the exponential to its O((dt/tau)^4) error
        np.testing.assert_allclose(s.motor_thrust_n[0], u[0] * (1 - rk4_factor**k), rtol=1e-12)
        np.testing.assert_allclose(s.motor_thrust_n[0], u[0] * (1 - np.exp(-t / tau)), rtol=0,
                                   atol=1e-7 * u[0].max())
    # after 5 tau the thrust is within 1 % of the command, but not equal to it
    assert np.all(s.motor_thrust_n[0] < u[0]) and np.all(s.motor_thrust_n[0] > 0.99 * u[0])


def test_motor_time_constant_step_response_euler():
    tau, dt = 0.03, 1e-3
    v = load_vehicle("default").scaled(motor_time_constant_s=tau)
    s = State.make(np.zeros((1, 3)), np.zeros((1, 3)), np.eye(3)[None], motor_thrust_n=np.zeros((1, 4)))
    u = np.array([[2.0, 2.0, 2.0, 2.0]])
    s = simulate(v, s, u, dt, 60, "euler")
    # Euler's discrete solution u (1 - (1 - dt/tau)^n), and within O(dt/tau) of the exponential
    np.testing.assert_allclose(s.motor_thrust_n[0], u[0] * (1 - (1 - dt / tau) ** 60), rtol=1e-12)
    np.testing.assert_allclose(s.motor_thrust_n[0], u[0] * (1 - np.exp(-60 * dt / tau)), rtol=0.02)


def test_motor_lag_delays_the_climb():
    # the lagged motors deliver less impulse than ideal ones over the first 0.1 s: v_z deficit = u tau (1 - e^{-t/tau}) / m
    tau = 0.03
    ideal = load_vehicle("default")
    lagged = ideal.scaled(motor_time_constant_s=tau)
    u = np.full((1, 4), 3.0)
    s_ideal = simulate(ideal, State.make(np.zeros((1, 3)), np.zeros((1, 3)), np.eye(3)[None]), u, 1e-3, 100)
    s_lag = simulate(lagged, State.make(np.zeros((1, 3)), np.zeros((1, 3)), np.eye(3)[None]), u, 1e-3, 100)
    deficit = 12.0 * tau * (1 - np.exp(-0.1 / tau)) / 1.0
    np.testing.assert_allclose(s_ideal.velocity_mps[0, 2] - s_lag.velocity_mps[0, 2], deficit, rtol=1e-7)
