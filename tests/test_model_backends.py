"""Every backend of the one model against the others and against the equations evaluated in plain Python.

The equations (:mod:`perchbench.model.equations`) run on floats (the reference: one vehicle at a time,
no library), on numpy arrays, compiled by numba and on CasADi symbols. Tolerances: the backends evaluate
the same arithmetic in a different order, so they agree to rounding, stated relative to the size of each
quantity (1e-12 for derivatives and torques, 1e-10 m for a step, 1e-9 for the CasADi functions, whose
symbolic simplification reorders more).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from perchbench.problem import task
from perchbench.model import equations, numba_backend, numpy_backend
from perchbench.model import casadi_backend
from perchbench.model.compile import compiled, is_cached, source_digest
from perchbench.rotations import project_to_so3, to_quaternion
from perchbench.problem.vehicle import Vehicle, load_vehicle

N = 40


def _vehicles():
    v = load_vehicle("default")
    coupled = Vehicle(name="coupled", mass_kg=0.8, inertia_kgm2=np.array([[0.003, 1e-4, -2e-4], [1e-4, 0.0025, 5e-5],
                                                                          [-2e-4, 5e-5, 0.005]]),
                      arm_length_m=0.15, torque_coefficient_m=0.012, thrust_min_n=0.1, thrust_max_n=5.0,
                      motor_time_constant_s=0.03)
    return {"default": v, "lag": v.scaled(motor_time_constant_s=0.03, mass_scale=1.2, inertia_scale=1.3),
            "crazyflie": load_vehicle("crazyflie"), "coupled": coupled}


VEHICLES = _vehicles()


def _states(n, seed, vehicle):
    rng = np.random.default_rng(seed)
    rot = project_to_so3(rng.normal(size=(n, 3, 3)))
    x = np.concatenate([rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), rot.reshape(n, 9),
                        4 * rng.normal(size=(n, 3)), rng.uniform(vehicle.thrust_min_n, vehicle.thrust_max_n, (n, 4))],
                       axis=1)
    u = rng.uniform(vehicle.thrust_min_n, vehicle.thrust_max_n, (n, 4))
    f = 0.3 * rng.normal(size=(n, 3))
    return x, u, f


def _reference_derivative(p, x, u, f):
    """The equations on Python floats, one vehicle at a time."""
    return np.array([equations.state_derivative(tuple(map(float, xi)), tuple(map(float, ui)), p, tuple(map(float, fi)))
                     for xi, ui, fi in zip(x, u, f)])


def _numpy(p, x, u, f):
    return numpy_backend.derivative(p, x, u, f)


def _numba(p, x, u, f):
    out = np.empty_like(x)
    numba_backend.derivative_batch(x, u, p, f, out)
    return out


def _casadi(vehicle):
    xs, us, fs = ca.SX.sym("x", 22), ca.SX.sym("u", 4), ca.SX.sym("f", 3)
    d = equations.state_derivative(tuple(xs[i] for i in range(22)), tuple(us[i] for i in range(4)),
                                   vehicle.model_parameters, tuple(fs[i] for i in range(3)))
    fn = ca.Function("f", [xs, us, fs], [ca.vertcat(*d)])
    return lambda p, x, u, f: np.array([np.asarray(fn(xi, ui, fi)).ravel() for xi, ui, fi in zip(x, u, f)])


@pytest.mark.parametrize("name", sorted(VEHICLES))
@pytest.mark.parametrize("backend", ["numpy", "numba", "casadi"])
def test_forward_derivative(backend, name):
    vehicle = VEHICLES[name]
    p = vehicle.model_parameters
    x, u, f = _states(N, 1, vehicle)
    ref = _reference_derivative(p, x, u, f)
    fn = {"numpy": _numpy, "numba": _numba, "casadi": _casadi(vehicle)}[backend]
    got = fn(p, x, u, f)
    scale = np.maximum(1.0, np.abs(ref))
    tol = 1e-9 if backend == "casadi" else 1e-12
    assert np.max(np.abs(got - ref) / scale) < tol
    if vehicle.motor_time_constant_s == 0:
        assert np.all(got[:, 18:22] == 0.0)


@pytest.mark.parametrize("name", sorted(VEHICLES))
@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_step_compiled_against_numpy(integrator, name):
    """One step by the compiled batch (Newton-Schulz projection) against the numpy step (SVD projection),
    and R stays a rotation to 1e-14."""
    vehicle = VEHICLES[name]
    p = vehicle.model_parameters
    x, u, f = _states(N, 2, vehicle)
    x[:, 15:18] *= 0.5
    for dt in (1e-3, 1e-2):
        ref = numpy_backend.step(p, x, u, dt, integrator, f)
        out = np.empty_like(x)
        numba_backend.step_batch(x, u, dt, integrator == "rk4", p, f, out)
        assert np.max(np.abs(out - ref)) < 1e-10
        r = out[:, 6:15].reshape(-1, 3, 3)
        assert np.max(np.abs(r @ r.transpose(0, 2, 1) - np.eye(3))) < 1e-14
        assert np.allclose(np.linalg.det(r), 1.0)


def test_step_analytic_free_fall_and_hover():
    """The compiled step: motors off, free fall ``z = -g t^2 / 2``; hover thrust, the state is still."""
    from perchbench.model import State, step
    vehicle = VEHICLES["default"]
    s = State.hover(vehicle, np.zeros((1, 3)))
    still = step(vehicle, s, np.full((1, 4), vehicle.hover_thrust_n / 4), 0.01)
    assert np.allclose(still.array, s.array, atol=1e-15)
    x = s
    for _ in range(100):
        x = step(vehicle, x, np.zeros((1, 4)), 0.001)
    assert abs(x.position_m[0, 2] + 0.5 * vehicle.gravity_mps2 * 0.1 ** 2) < 1e-12


@pytest.mark.parametrize("name", sorted(VEHICLES))
@pytest.mark.parametrize("backend", ["numpy", "numba", "casadi"])
def test_inverse_dynamics_inverts_the_forward(backend, name):
    """tau = J dOmega + Omega x J Omega in each backend; feeding it to the forward equation gives dOmega back."""
    vehicle = VEHICLES[name]
    p = vehicle.model_parameters
    rng = np.random.default_rng(3)
    omega, omega_dot = 5 * rng.normal(size=(N, 3)), 50 * rng.normal(size=(N, 3))
    if backend == "numpy":
        tau = numpy_backend.body_torque(p.inertia_kgm2, omega, omega_dot)
    elif backend == "numba":
        tau = np.empty((N, 3))
        _torque_batch(p.inertia_kgm2, omega, omega_dot, tau)
    else:
        w, wd = ca.SX.sym("w", 3), ca.SX.sym("wd", 3)
        fn = ca.Function("tau", [w, wd], [ca.vertcat(*equations.body_torque(p.inertia_kgm2, tuple(w[i] for i in range(3)),
                                                                          tuple(wd[i] for i in range(3))))])
        tau = np.array([np.asarray(fn(a, b)).ravel() for a, b in zip(omega, omega_dot)])
    ref = omega_dot @ p.inertia_kgm2.T + np.cross(omega, omega @ p.inertia_kgm2.T)  # the closed form, independently
    assert np.max(np.abs(tau - ref)) < 1e-12 * max(1.0, np.abs(ref).max())
    back = numpy_backend.angular_acceleration(p.inertia_kgm2, p.inertia_inverse, omega, tau)
    assert np.max(np.abs(back - omega_dot)) < 1e-9


@compiled
def _torque_batch(inertia, omega, omega_dot, out):
    for i in range(omega.shape[0]):
        t = equations.body_torque(inertia, (omega[i, 0], omega[i, 1], omega[i, 2]),
                                  (omega_dot[i, 0], omega_dot[i, 1], omega_dot[i, 2]))
        out[i, 0], out[i, 1], out[i, 2] = t[0], t[1], t[2]


def test_a_non_diagonal_inertia_takes_the_general_form():
    j = np.array([[0.03, 0.002, -0.001], [0.002, 0.025, 0.0005], [-0.001, 0.0005, 0.05]])
    rng = np.random.default_rng(8)
    omega, omega_dot = rng.normal(size=(10, 3)), rng.normal(size=(10, 3))
    ref = omega_dot @ j.T + np.cross(omega, omega @ j.T)
    assert np.max(np.abs(numpy_backend.body_torque(j, omega, omega_dot) - ref)) < 1e-15


@pytest.mark.parametrize("name", sorted(VEHICLES))
def test_quaternion_model_matches_the_flat_model(name):
    """The CasADi quaternion state's derivative, mapped through R(q), is the flat state's (the collocation
    planner's model against the plant's)."""
    vehicle = VEHICLES[name]
    x, u, _ = _states(20, 4, vehicle)
    ref = numpy_backend.derivative(vehicle.model_parameters, x, u)
    fq = casadi_backend.quaternion_rhs(vehicle)
    nx = casadi_backend.state_size(vehicle)
    qs = ca.SX.sym("q", 4)
    r_flat = ca.reshape(casadi_backend.rotation_from_quaternion(qs).T, 9, 1)  # row-major, as STATE_LAYOUT
    jac = ca.Function("rotation_jacobian", [qs], [ca.jacobian(r_flat, qs)])
    for i in range(20):
        q = to_quaternion(x[i, 6:15].reshape(3, 3))
        xq = np.concatenate([x[i, 0:6], q, x[i, 15:18], x[i, 18:22]])[:nx]
        d = np.asarray(fq(xq, u[i])).ravel()
        np.testing.assert_allclose(d[0:6], ref[i, 0:6], atol=1e-9)
        np.testing.assert_allclose(d[10:13], ref[i, 15:18], atol=1e-9 * max(1, np.abs(ref[i, 15:18]).max()))
        if nx == 17:
            np.testing.assert_allclose(d[13:17], ref[i, 18:22], atol=1e-9)
        # d R(q)/dt through the Jacobian of R(q) is R hat(Omega)
        r_dot = np.asarray(jac(q)).reshape(9, 4) @ d[6:10]
        np.testing.assert_allclose(r_dot, ref[i, 6:15], atol=1e-9 * max(1, np.abs(ref[i, 6:15]).max()))


# ------------------------------------------------------------------------------ the task rules
@compiled
def _classify_batch(x, perch, bounds, crossed, out):
    for i in range(x.shape[0]):
        out[i] = task.classify_step(x[i], perch, bounds, crossed[i])


@compiled
def _crossing_batch(xb, xa, wall, out_s, out_x):
    for i in range(xb.shape[0]):
        out_s[i] = task.crossing_fraction(xb[i, 0], xa[i, 0], wall)
        task.interpolate_state(xb[i], xa[i], out_s[i], out_x[i])


def test_outcomes_and_crossing_agree_compiled_and_in_python():
    """classify_step, crossing_fraction and interpolate_state give the same answers compiled and in Python,
    on states that reach every outcome."""
    rng = np.random.default_rng(6)
    n = 600
    x = rng.normal(scale=0.5, size=(n, 22))
    x[:100, 2] = -2.0                     # floor
    x[100:200, 1] = 3.0                   # out of the box
    x[200:300, 15:18] *= 100              # spin
    x[300:320, 5] = np.inf                # non-finite
    crossed = np.zeros(n, dtype=bool)
    crossed[320:400] = True
    bounds = task.Bounds(-1.5, -3.0, 1.6, 30.0)
    perch = np.zeros(3)
    got = np.empty(n, dtype=np.int64)
    _classify_batch(x, perch, bounds, crossed, got)
    ref = np.array([task.classify_step(x[i], perch, bounds, bool(crossed[i])) for i in range(n)])
    assert np.array_equal(got, ref)
    assert set(ref) == {task.Outcome.RUNNING, task.Outcome.CONTACT, task.Outcome.FLOOR, task.Outcome.DIVERGED,
                        task.Outcome.SPIN}
    xb, xa = rng.normal(size=(50, 22)), rng.normal(size=(50, 22))
    xb[:, 0], xa[:, 0] = -rng.uniform(0.01, 0.1, 50), rng.uniform(0.0, 0.1, 50)
    s, xc = np.empty(50), np.empty((50, 22))
    _crossing_batch(xb, xa, 0.0, s, xc)
    for i in range(50):
        si = task.crossing_fraction(xb[i, 0], xa[i, 0], 0.0)
        assert s[i] == si and abs(xc[i, 0]) < 1e-15
        assert task.crosses_wall(xb[i, 0], xa[i, 0], 0.0)


@pytest.mark.parametrize("error, pitch, speed, verdict", [
    (0.01, 90.0, 1.0, task.Verdict.PERCHED), (0.06, 90.0, 1.0, task.Verdict.MISSED),
    (0.01, 79.0, 1.0, task.Verdict.BAD_ATTITUDE), (0.01, 90.0, 2.5, task.Verdict.TOO_FAST),
    (0.06, 70.0, 3.0, task.Verdict.MISSED)])
def test_judge_contact_reads_the_bounds_in_order(error, pitch, speed, verdict):
    assert task.judge_contact(error, pitch, speed, 0.05, 10.0, 2.0) == verdict


# ------------------------------------------------------------------------------ compiled cache
def test_the_compiled_cache_follows_every_model_source(tmp_path, monkeypatch):
    """The digest that stamps every compiled kernel changes when any model source changes."""
    from perchbench.model import compile as comp

    assert numba_backend.step_batch._cache._cache_file._source_stamp[1] == comp._DIGEST == source_digest()
    files = [tmp_path / "a.py", tmp_path / "b.py"]
    for f in files:
        f.write_text("x = 1\n")
    monkeypatch.setattr(comp, "SOURCES", tuple(files))
    before = comp.source_digest()
    files[1].write_text("x = 2\n")
    assert comp.source_digest() != before
    numba_backend.step_batch(np.zeros((1, 22)), np.zeros((1, 4)), 0.01, True, VEHICLES["default"].model_parameters,
                             np.zeros((1, 3)), np.empty((1, 22)))
    assert is_cached(numba_backend.step_batch)
