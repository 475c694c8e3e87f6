"""Tests of the trajectory interface: exact polynomial derivatives, Hermite-sampled trajectories,
extrapolation, sample shapes and the CSV format."""

from __future__ import annotations

import math

import numpy as np
import pytest

from perchbench.errors import UserInputError
from perchbench.rotations import expm_so3
from perchbench.trajectory import (
    PiecewisePolynomialTrajectory,
    SampledTrajectory,
    hermite_matrix,
    load_csv,
    save_csv,
)

RNG = np.random.Generator(np.random.PCG64(11))


def random_polynomial_trajectory(degree=7, breaks=(0.0, 0.6, 1.5, 2.0), yaw=True, seed=3):
    rng = np.random.Generator(np.random.PCG64(seed))
    breaks = np.asarray(breaks)
    coeffs = rng.normal(size=(len(breaks) - 1, 3, degree + 1))
    yaw_coeffs = rng.normal(size=(len(breaks) - 1, 4)) if yaw else None
    return PiecewisePolynomialTrajectory(breaks, coeffs, yaw_coeffs)


def poly_eval(c: np.ndarray, t: np.ndarray, order: int = 0) -> np.ndarray:
    """Evaluate sum_k c[:, k] t^k (c: (3, D+1)) or its derivative, the naive way, -> (K, 3)."""
    out = np.zeros((len(t), c.shape[0]))
    for k in range(order, c.shape[1]):
        out += np.outer(t ** (k - order), c[:, k]) * math.perm(k, order)
    return out


def central_difference(f, t, h):
    return (f(t + h) - f(t - h)) / (2 * h)


def assert_close_rel(actual, expected, rtol, what=""):
    scale = max(1.0, float(np.max(np.abs(expected))))
    err = float(np.max(np.abs(np.asarray(actual) - np.asarray(expected))))
    assert err <= rtol * scale, f"{what}: error {err:.3g} > {rtol:.1g} x {scale:.3g}"


# ---------------------------------------------------------------------------------- polynomial
def test_polynomial_values_match_naive_evaluation():
    traj = random_polynomial_trajectory()
    t = np.linspace(0.0, traj.duration, 57)
    seg = traj.segment_index(t)
    for order in range(5):
        expected = np.stack([poly_eval(traj.coeffs[s], np.array([t[i] - traj.breaks_s[s]]), order)[0]
                             for i, s in enumerate(seg)])
        np.testing.assert_allclose(traj.derivative(t, order), expected, rtol=1e-12, atol=1e-12)


def test_polynomial_derivatives_against_finite_differences():
    traj = random_polynomial_trajectory()
    # points inside segments, more than h away from the breaks
    t = np.concatenate([np.linspace(0.05, 0.55, 7), np.linspace(0.65, 1.45, 7), np.linspace(1.55, 1.95, 5)])
    h = 1e-5
    s = traj.sample(t)
    names = ["position_m", "velocity_mps", "acceleration_mps2", "jerk_mps3", "snap_mps4"]
    for k in range(1, 5):
        fd = central_difference(lambda tt, k=k: getattr(traj.sample(tt), names[k - 1]), t, h)
        assert_close_rel(getattr(s, names[k]), fd, 1e-6, names[k])
    fd_yaw = central_difference(lambda tt: traj.sample(tt).yaw_rad, t, h)
    assert_close_rel(s.yaw_rate_radps, fd_yaw, 1e-6, "yaw rate")
    fd_yaw_rate = central_difference(lambda tt: traj.sample(tt).yaw_rate_radps, t, h)
    assert_close_rel(s.yaw_accel_radps2, fd_yaw_rate, 1e-6, "yaw acceleration")
    assert np.max(np.abs(s.yaw_accel_radps2)) > 0.1


def test_polynomial_segments_and_validation():
    traj = random_polynomial_trajectory()
    assert traj.duration == 2.0 and traj.degree == 7
    np.testing.assert_array_equal(traj.segment_index(np.array([0.0, 0.59, 0.6, 1.99, 2.0])), [0, 0, 1, 2, 2])
    with pytest.raises(ValueError):
        PiecewisePolynomialTrajectory([0.5, 1.0], np.zeros((1, 3, 4)))
    with pytest.raises(ValueError):
        PiecewisePolynomialTrajectory([0.0, 1.0, 1.0], np.zeros((2, 3, 4)))
    with pytest.raises(ValueError):
        PiecewisePolynomialTrajectory([0.0, 1.0], np.zeros((2, 3, 4)))
    zero_yaw = random_polynomial_trajectory(yaw=False).sample(np.array([0.3, 1.0]))
    np.testing.assert_array_equal(zero_yaw.yaw_rad, 0.0)
    np.testing.assert_array_equal(zero_yaw.yaw_rate_radps, 0.0)


# ------------------------------------------------------------------------------------- Hermite basis
@pytest.mark.parametrize("n", [3, 4])
def test_hermite_matrix_interpolates_endpoint_derivatives(n):
    m = hermite_matrix(n)
    assert hermite_matrix(n) is m and not m.flags.writeable  # one cached matrix that no caller can change
    d = RNG.normal(size=2 * n)
    c = m @ d
    for order in range(n):
        for s, offset in ((0.0, 0), (1.0, n)):
            terms = [math.perm(k, order) * c[k] * s ** (k - order) for k in range(order, 2 * n)]
            # round-off of the sum: its terms reach 1e3 (entries of the inverse up to 84 for n = 4)
            assert sum(terms) == pytest.approx(d[offset + order], abs=1e-14 * sum(map(abs, terms)) + 1e-15)


# ------------------------------------------------------------------------------------------ sampled
def knots(k=9, seed=5):
    """Knots of a smooth curve (sinusoids) with perturbed derivatives, so that the interpolant is not
    trivially a polynomial and its next derivative jumps at the knots; uneven spacing."""
    rng = np.random.Generator(np.random.PCG64(seed))
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.1, 0.3, size=k - 1))])
    w = rng.uniform(1.0, 3.0, size=3)
    phase = rng.uniform(0, 2 * np.pi, size=3)
    arg = t[:, None] * w + phase
    p = np.sin(arg)
    v = w * np.cos(arg) + 0.1 * rng.normal(size=(k, 3))
    a = -w**2 * np.sin(arg) + 0.1 * rng.normal(size=(k, 3))
    j = -w**3 * np.cos(arg) + 0.1 * rng.normal(size=(k, 3))
    return t, p, v, a, j


@pytest.mark.parametrize("with_jerk", [False, True])
def test_sampled_reproduces_knot_values(with_jerk):
    t, p, v, a, j = knots()
    traj = SampledTrajectory(t, p, v, a, j if with_jerk else None)
    given = [p, v, a, j] if with_jerk else [p, v, a]
    names = ["position_m", "velocity_mps", "acceleration_mps2", "jerk_mps3"]
    s = traj.sample(t)
    for name, value in zip(names, given):
        # every knot but the last starts a segment (local time 0): exact up to the Hermite matrix
        np.testing.assert_allclose(getattr(s, name)[:-1], value[:-1], atol=1e-13, rtol=0, err_msg=name)
        # the last is the end of the last segment, a sum of terms c_k h^k / h^order that cancel:
        # round-off only, amplified by 1 / h^order (h ~ 0.1 s here)
        np.testing.assert_allclose(getattr(s, name)[-1], value[-1], atol=1e-9, rtol=0, err_msg=name)
    assert traj.degree == (7 if with_jerk else 5)
    assert traj.duration == pytest.approx(t[-1], abs=0)


def one_sided(traj, t_knot, order):
    """Left and right limits of the order-th derivative at an interior knot, from the two segments."""
    s = int(np.searchsorted(traj.breaks_s, t_knot))
    left = traj._eval(traj.coeffs[s - 1][None], np.array([traj.breaks_s[s] - traj.breaks_s[s - 1]]), order)[0]
    right = traj._eval(traj.coeffs[s][None], np.array([0.0]), order)[0]
    return left, right


@pytest.mark.parametrize("with_jerk", [False, True])
def test_sampled_continuity_at_knots(with_jerk):
    t, p, v, a, j = knots()
    traj = SampledTrajectory(t, p, v, a, j if with_jerk else None)
    smooth = 4 if with_jerk else 3  # C2 (C3 with jerk)
    jumps = []
    for tk in t[1:-1]:
        for order in range(smooth):
            left, right = one_sided(traj, tk, order)
            np.testing.assert_allclose(left, right, atol=1e-9 * 10**order, rtol=0, err_msg=f"order {order}")
        left, right = one_sided(traj, tk, smooth)
        jumps.append(np.max(np.abs(left - right)))
    # the next derivative is generically discontinuous: the check above is not vacuous
    assert max(jumps) > 1e-2
    # the same continuity seen through sample() a hair either side of a knot: the jump in the
    # acceleration is bounded by 2 eps max|jerk|
    tk, eps = t[3], 1e-9
    lo, hi = traj.sample(tk - eps), traj.sample(tk + eps)
    jerk = max(np.max(np.abs(lo.jerk_mps3)), np.max(np.abs(hi.jerk_mps3)))
    np.testing.assert_allclose(lo.acceleration_mps2, hi.acceleration_mps2, atol=3 * eps * jerk + 1e-10)


@pytest.mark.parametrize("with_jerk", [False, True])
def test_sampled_derivatives_agree_with_finite_differences(with_jerk):
    t, p, v, a, j = knots()
    traj = SampledTrajectory(t, p, v, a, j if with_jerk else None)
    # interior points of every segment, at least h away from the knots
    tt = np.concatenate([np.linspace(t[i] + 0.01, t[i + 1] - 0.01, 4) for i in range(len(t) - 1)])
    h = 1e-6
    s = traj.sample(tt)
    fd_v = central_difference(lambda x: traj.sample(x).position_m, tt, h)
    fd_a = central_difference(lambda x: traj.sample(x).velocity_mps, tt, h)
    fd_j = central_difference(lambda x: traj.sample(x).acceleration_mps2, tt, h)
    assert_close_rel(s.velocity_mps, fd_v, 1e-6, "velocity")
    assert_close_rel(s.acceleration_mps2, fd_a, 1e-6, "acceleration")
    assert_close_rel(s.jerk_mps3, fd_j, 1e-6, "jerk")
    # and the second difference of the positions gives the acceleration, to its truncation error
    # h^2 / 12 max|snap| plus round-off 4 eps |p| / h^2
    h2 = 1e-3
    fd2 = (traj.sample(tt + h2).position_m - 2 * s.position_m + traj.sample(tt - h2).position_m) / h2**2
    bound = h2**2 / 12 * 2 * np.max(np.abs(s.snap_mps4)) + 4e-16 * np.max(np.abs(s.position_m)) / h2**2
    assert np.max(np.abs(fd2 - s.acceleration_mps2)) < bound


@pytest.mark.parametrize("with_jerk, degree", [(False, 5), (True, 7)])
def test_sampled_reproduces_polynomials(with_jerk, degree):
    c = RNG.normal(size=(3, degree + 1))
    t = np.array([0.0, 0.3, 0.5, 1.1, 1.4, 2.0])
    derivs = [poly_eval(c, t, k) for k in range(4)]
    traj = SampledTrajectory(t, *derivs[:3], derivs[3] if with_jerk else None)
    tt = np.linspace(0.0, 2.0, 101)
    for order, name in enumerate(["position_m", "velocity_mps", "acceleration_mps2", "jerk_mps3"]):
        np.testing.assert_allclose(getattr(traj.sample(tt), name), poly_eval(c, tt, order), atol=1e-9,
                                   err_msg=name)
    # one degree more is not reproduced (the interpolant really is of that degree)
    c2 = np.concatenate([c, RNG.normal(size=(3, 1))], axis=1)
    d2 = [poly_eval(c2, t, k) for k in range(4)]
    traj2 = SampledTrajectory(t, *d2[:3], d2[3] if with_jerk else None)
    assert np.max(np.abs(traj2.sample(tt).position_m - poly_eval(c2, tt))) > 1e-6


def test_sampled_shifts_time_origin_and_validates():
    t, p, v, a, _ = knots()
    traj = SampledTrajectory(t + 5.0, p, v, a)
    np.testing.assert_allclose(traj.sample(t).position_m, p, atol=1e-12)
    with pytest.raises(ValueError):
        SampledTrajectory([0.0], p[:1], v[:1], a[:1])
    for bad_t in ([0.0, 0.5, 0.5, 1.0], [0.0, 0.5, 0.4, 1.0]):
        with pytest.raises(ValueError):
            SampledTrajectory(bad_t, p[:4], v[:4], a[:4])


def test_sampled_references_are_interpolated():
    t, p, v, a, _ = knots(k=4)
    att = expm_so3(RNG.normal(size=(4, 3)) * 0.3)
    rates = RNG.normal(size=(4, 3))
    thrust = RNG.uniform(5, 15, size=4)
    yaw = RNG.normal(size=4)
    traj = SampledTrajectory(t, p, v, a, yaw_rad=yaw, attitude=att, body_rate_radps=rates, thrust_n=thrust)
    s = traj.sample(t)
    np.testing.assert_allclose(s.attitude, att, atol=1e-14)
    np.testing.assert_allclose(s.body_rate_radps, rates, atol=1e-14)
    np.testing.assert_allclose(s.thrust_n, thrust, atol=1e-13)
    np.testing.assert_allclose(s.yaw_rad, yaw, atol=1e-14)
    mid = 0.5 * (t[1] + t[2])
    m = traj.sample(mid)
    np.testing.assert_allclose(m.thrust_n, 0.5 * (thrust[1] + thrust[2]), rtol=1e-13)
    np.testing.assert_allclose(m.yaw_rate_radps, (yaw[2] - yaw[1]) / (t[2] - t[1]), rtol=1e-12)
    np.testing.assert_allclose(m.attitude.T @ m.attitude, np.eye(3), atol=1e-13)  # re-projected


# ------------------------------------------------------------------------------------- extrapolation
@pytest.mark.parametrize("kind", ["polynomial", "sampled"])
def test_extrapolation_beyond_duration(kind):
    if kind == "polynomial":
        traj = random_polynomial_trajectory()
    else:
        t, p, v, a, j = knots()
        traj = SampledTrajectory(t, p, v, a, j, yaw_rad=RNG.normal(size=len(t)),
                                 attitude=expm_so3(RNG.normal(size=(len(t), 3))), thrust_n=np.ones(len(t)))
    T = traj.duration
    end = traj.sample(T)
    assert np.max(np.abs(end.acceleration_mps2)) > 1e-3  # the end is not trivially at rest
    tt = np.array([T + 0.1, T + 1.0, T + 7.5])
    s = traj.sample(tt)
    np.testing.assert_allclose(s.position_m, end.position_m + (tt - T)[:, None] * end.velocity_mps, rtol=1e-14)
    np.testing.assert_allclose(s.velocity_mps, np.broadcast_to(end.velocity_mps, (3, 3)), rtol=0)
    np.testing.assert_array_equal(s.acceleration_mps2, 0.0)
    np.testing.assert_array_equal(s.jerk_mps3, 0.0)
    np.testing.assert_array_equal(s.snap_mps4, 0.0)
    np.testing.assert_array_equal(s.yaw_rad, end.yaw_rad)  # heading held
    np.testing.assert_array_equal(s.yaw_rate_radps, 0.0)
    np.testing.assert_array_equal(s.yaw_accel_radps2, 0.0)
    np.testing.assert_array_equal(s.t_s, tt)
    if end.attitude is not None:
        np.testing.assert_allclose(s.attitude, np.broadcast_to(end.attitude, (3, 3, 3)), rtol=0)
        np.testing.assert_allclose(s.thrust_n, end.thrust_n, rtol=0)
    # mixing inside and outside times only changes the outside ones
    mixed = traj.sample(np.array([0.5 * T, T + 1.0]))
    inside = traj.sample(0.5 * T)
    np.testing.assert_array_equal(mixed.acceleration_mps2[0], inside.acceleration_mps2)
    np.testing.assert_array_equal(mixed.acceleration_mps2[1], 0.0)
    # continuity of position and velocity across the end
    np.testing.assert_allclose(traj.sample(T + 1e-9).position_m, end.position_m, atol=1e-8)


# ------------------------------------------------------------------------------------------- shapes
@pytest.mark.parametrize("kind", ["polynomial", "sampled"])
def test_scalar_and_array_sample_shapes(kind):
    if kind == "polynomial":
        traj = random_polynomial_trajectory()
    else:
        t, p, v, a, _ = knots()
        traj = SampledTrajectory(t, p, v, a, attitude=expm_so3(RNG.normal(size=(len(t), 3))),
                                 body_rate_radps=RNG.normal(size=(len(t), 3)), thrust_n=np.ones(len(t)))
    s = traj.sample(0.3)
    assert s.position_m.shape == s.velocity_mps.shape == s.acceleration_mps2.shape == (3,)
    assert s.jerk_mps3.shape == s.snap_mps4.shape == (3,)
    assert np.ndim(s.yaw_rad) == 0 and np.ndim(s.yaw_rate_radps) == 0 and np.ndim(s.t_s) == 0
    arr = traj.sample(np.array([0.1, 0.3, 0.5, 5.0]))
    assert arr.position_m.shape == arr.jerk_mps3.shape == arr.snap_mps4.shape == (4, 3)
    assert arr.yaw_rad.shape == arr.yaw_rate_radps.shape == arr.t_s.shape == (4,)
    np.testing.assert_allclose(arr.position_m[1], s.position_m, rtol=0, atol=0)
    one = traj.sample(np.array([0.3]))
    assert one.position_m.shape == (1, 3)
    outside = traj.sample(traj.duration + 1.0)
    assert outside.position_m.shape == (3,) and np.ndim(outside.yaw_rad) == 0
    if kind == "sampled":
        assert s.attitude.shape == (3, 3) and arr.attitude.shape == (4, 3, 3)
        assert s.body_rate_radps.shape == (3,) and arr.body_rate_radps.shape == (4, 3)
        assert np.ndim(s.thrust_n) == 0 and arr.thrust_n.shape == (4,)
        assert outside.attitude.shape == (3, 3)
    else:
        assert s.attitude is None and s.body_rate_radps is None and s.thrust_n is None
    # at(): index a batch back to one sample
    np.testing.assert_array_equal(arr.at(1).position_m, s.position_m)


# ---------------------------------------------------------------------------------------------- CSV
def full_sampled(with_jerk=True):
    t, p, v, a, j = knots()
    k = len(t)
    return SampledTrajectory(t, p, v, a, j if with_jerk else None, yaw_rad=RNG.normal(size=k),
                             attitude=expm_so3(RNG.normal(size=(k, 3))), body_rate_radps=RNG.normal(size=(k, 3)),
                             thrust_n=RNG.uniform(5.0, 15.0, size=k))


@pytest.mark.parametrize("with_jerk", [True, False])
def test_csv_round_trip_sampled_is_exact(tmp_path, with_jerk):
    traj = full_sampled(with_jerk)
    path = tmp_path / "traj.csv"
    save_csv(traj, path)
    back = load_csv(path)
    assert isinstance(back, SampledTrajectory)
    assert back.degree == traj.degree
    np.testing.assert_allclose(back.knot_t_s, traj.knot_t_s, atol=1e-12, rtol=0)
    for mine, theirs in zip(traj.knot_values, back.knot_values):
        np.testing.assert_allclose(theirs, mine, atol=1e-12, rtol=0)
    tt = np.linspace(0.0, traj.duration + 0.5, 97)
    a, b = traj.sample(tt), back.sample(tt)
    for name in ("position_m", "velocity_mps", "acceleration_mps2", "jerk_mps3", "snap_mps4", "yaw_rad",
                 "yaw_rate_radps", "body_rate_radps", "thrust_n"):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), atol=1e-9, rtol=1e-12, err_msg=name)
    # attitude (stored as quaternions), body rates and thrust columns survive
    np.testing.assert_allclose(back.knot_attitude, traj.knot_attitude, atol=1e-12)
    np.testing.assert_allclose(back.knot_body_rate, traj.knot_body_rate, atol=1e-12)
    np.testing.assert_allclose(back.knot_thrust, traj.knot_thrust, atol=1e-12)
    header = [ln for ln in path.read_text().splitlines() if not ln.startswith("#")][0].split(",")
    assert header[:14] == ["t", "x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az", "jx", "jy", "jz", "yaw"]
    assert header[14:] == ["qw", "qx", "qy", "qz", "wx", "wy", "wz", "thrust"]


def test_csv_round_trip_polynomial_within_interpolation_error(tmp_path):
    # a degree-9 polynomial is not in the degree-7 Hermite space: the loaded copy differs by the
    # Hermite remainder |f^(8)| / 8! * (s (1 - s))^4 h^8 <= |f^(8)| h^8 / (8! * 256)
    dt = 0.05
    c = RNG.normal(size=(1, 3, 10))
    yaw_c = np.array([[0.1, 0.4, -0.3, 0.2]])
    traj = PiecewisePolynomialTrajectory([0.0, 1.5], c, yaw_c)
    path = tmp_path / "poly.csv"
    save_csv(traj, path, dt_s=dt)
    back = load_csv(path)
    h = float(np.max(np.diff(back.knot_t_s)))
    assert h <= dt + 1e-12
    tt = np.linspace(0.0, 1.5, 301)
    f8 = np.max(np.abs(traj.derivative(tt, 8)))
    bound = f8 * h**8 / (math.factorial(8) * 256)
    err = np.max(np.abs(back.sample(tt).position_m - traj.sample(tt).position_m))
    assert err <= bound + 1e-12, (err, bound)
    # the knots themselves are exact
    np.testing.assert_allclose(back.sample(back.knot_t_s).position_m, traj.sample(back.knot_t_s).position_m,
                               atol=1e-12)
    np.testing.assert_allclose(back.sample(tt).velocity_mps, traj.sample(tt).velocity_mps, atol=1e-8)
    np.testing.assert_allclose(back.sample(tt).acceleration_mps2, traj.sample(tt).acceleration_mps2, atol=1e-6)
    # yaw is interpolated linearly: error <= max|yaw''| h^2 / 8
    yaw_err = np.max(np.abs(back.sample(tt).yaw_rad - traj.sample(tt).yaw_rad))
    yaw2 = np.max(np.abs(2 * yaw_c[0, 2] + 6 * yaw_c[0, 3] * tt))
    assert yaw_err <= yaw2 * h**2 / 8 + 1e-12
    assert back.duration == pytest.approx(1.5, abs=1e-12)


def test_load_csv_errors(tmp_path):
    with pytest.raises(UserInputError) as err:
        load_csv(tmp_path / "absent.csv")
    assert "absent.csv" in str(err.value) and "\n" not in str(err.value)
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x,y\n0,1,2\n1,1,2\n")
    with pytest.raises(UserInputError, match="missing columns"):
        load_csv(bad)
    garbled = tmp_path / "garbled.csv"
    garbled.write_text("t,x,y,z,vx,vy,vz,ax,ay,az\n0,1,2,3,4,5,6,7,8,nine\n1,1,2,3,4,5,6,7,8,9\n")
    with pytest.raises(UserInputError):
        load_csv(garbled)
    # empty files, a header without samples, one sample, short rows, times going backwards: one-line
    # UserInputError naming the file (not an IndexError / bare ValueError from the internals)
    head = "t,x,y,z,vx,vy,vz,ax,ay,az\n"
    row0, row1 = "0,0,0,0,0,0,0,0,0,0\n", "1,0,0,0,0,0,0,0,0,0\n"
    for name, text in [("empty", ""), ("header", head), ("one", head + row0),
                       ("short", head + "0,0,0,0,0,0,0,0,0\n1,0,0,0,0,0,0,0,0\n"),
                       ("backwards", head + row1 + row0), ("repeated", head + row0 + row0)]:
        f = tmp_path / f"{name}.csv"
        f.write_text(text)
        with pytest.raises(UserInputError) as err:
            load_csv(f)
        assert f"{name}.csv" in str(err.value) and "\n" not in str(err.value), name


def test_load_csv_closes_the_file(tmp_path, monkeypatch):
    import builtins

    path = tmp_path / "t.csv"
    save_csv(full_sampled(with_jerk=False), path)
    opened = []
    real_open = builtins.open

    def tracking_open(*args, **kwargs):
        fh = real_open(*args, **kwargs)
        opened.append(fh)
        return fh

    monkeypatch.setattr(builtins, "open", tracking_open)
    load_csv(path)
    monkeypatch.undo()
    assert opened and all(fh.closed for fh in opened)


def test_load_csv_minimal_columns(tmp_path):
    # jerk and yaw columns are optional for hand-written files
    path = tmp_path / "min.csv"
    path.write_text("t,x,y,z,vx,vy,vz,ax,ay,az\n0,0,0,0,1,0,0,0,0,0\n1,1,0,0,1,0,0,0,0,0\n")
    traj = load_csv(path)
    assert traj.duration == 1.0
    np.testing.assert_allclose(traj.sample(0.25).position_m, [0.25, 0.0, 0.0], atol=1e-14)
    assert traj.sample(0.25).yaw_rad == 0.0


def test_a_sampled_trajectory_with_snap_reproduces_a_degree_9_polynomial():
    """Knots carrying position to snap of a degree-9 polynomial: the degree-9 Hermite interpolant is that
    polynomial, so its snap between the knots is the polynomial's (the samples' own snap, not a finite
    difference); snap without jerk is refused."""
    from perchbench.trajectory import SampledTrajectory

    rng = np.random.default_rng(4)
    polys = [np.polynomial.Polynomial(rng.normal(size=10)) for _ in range(3)]
    t = np.array([0.0, 0.7, 1.5])
    d = [np.stack([p.deriv(k)(t) if k else p(t) for p in polys], axis=1) for k in range(5)]
    traj = SampledTrajectory(t, d[0], d[1], d[2], jerk_mps3=d[3], snap_mps4=d[4])
    s = np.linspace(0.0, 1.5, 31)
    out = traj.sample(s)
    np.testing.assert_allclose(out.snap_mps4, np.stack([p.deriv(4)(s) for p in polys], axis=1), rtol=1e-9, atol=1e-8)
    np.testing.assert_allclose(out.position_m, np.stack([p(s) for p in polys], axis=1), rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match="needs its jerk"):
        SampledTrajectory(t, d[0], d[1], d[2], snap_mps4=d[4])
