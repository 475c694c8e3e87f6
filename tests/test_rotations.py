"""Tests of perchbench.rotations: hat/vee, SO(3) projection, quaternions, exp map, the perching angles
and the paper's thrust-axis attitude construction."""

from __future__ import annotations

import numpy as np
import pytest

from perchbench.rotations import (
    attitude_error_deg,
    axis_angle,
    expm_so3,
    from_quaternion,
    hat,
    perch_attitude,
    pitch_deg,
    project_to_so3,
    rotation_angle,
    rotation_from_thrust_axis,
    to_quaternion,
    vee,
)

RNG = np.random.Generator(np.random.PCG64(20240611))


def random_rotations(n: int) -> np.ndarray:
    """Uniform random rotations (n, 3, 3) from normalised Gaussian quaternions."""
    q = RNG.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def assert_rotation(r: np.ndarray, tol: float = 1e-12) -> None:
    r = np.asarray(r)
    eye = np.broadcast_to(np.eye(3), r.shape)
    np.testing.assert_allclose(np.swapaxes(r, -1, -2) @ r, eye, atol=tol)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=tol)


# ----------------------------------------------------------------------------------------- hat / vee
def test_hat_vee_are_inverse():
    w = RNG.normal(size=(20, 3))
    np.testing.assert_allclose(vee(hat(w)), w, atol=1e-15)
    m = hat(w)
    np.testing.assert_allclose(m, -np.swapaxes(m, -1, -2), atol=0)  # skew-symmetric
    np.testing.assert_allclose(hat(vee(m)), m, atol=1e-15)


def test_vee_takes_antisymmetric_part():
    w = RNG.normal(size=3)
    s = RNG.normal(size=(3, 3))
    s = s + s.T  # symmetric part must be ignored
    np.testing.assert_allclose(vee(hat(w) + s), w, atol=1e-14)


def test_hat_is_cross_product():
    w = RNG.normal(size=(50, 3))
    y = RNG.normal(size=(50, 3))
    np.testing.assert_allclose((hat(w) @ y[..., None])[..., 0], np.cross(w, y), atol=1e-14)
    # unbatched, and the textbook example e_x x e_y = e_z
    np.testing.assert_allclose(hat([1.0, 0.0, 0.0]) @ np.array([0.0, 1.0, 0.0]), [0.0, 0.0, 1.0])


# ------------------------------------------------------------------------------------ project_to_so3
def test_project_to_so3_gives_rotations():
    m = RNG.normal(size=(40, 3, 3))
    r = project_to_so3(m)
    assert_rotation(r)


def test_project_to_so3_handles_reflections():
    # a matrix with negative determinant still maps to det +1
    m = np.diag([1.0, 1.0, -1.0]) @ random_rotations(1)[0]
    assert np.linalg.det(m) < 0
    assert_rotation(project_to_so3(m))


def test_project_to_so3_is_identity_on_rotations():
    r = random_rotations(30)
    np.testing.assert_allclose(project_to_so3(r), r, atol=1e-14)


def test_project_to_so3_is_the_closest_rotation():
    # a small perturbation of a rotation projects back near it, and closer than the original rotation
    r = random_rotations(10)
    m = r + 1e-3 * RNG.normal(size=r.shape)
    p = project_to_so3(m)
    assert np.all(np.linalg.norm(p - m, axis=(-2, -1)) <= np.linalg.norm(r - m, axis=(-2, -1)) + 1e-15)
    # symmetric perturbation in the body frame is removed exactly: R (I + S) -> R for symmetric S
    s = 1e-3 * RNG.normal(size=(10, 3, 3))
    s = s + np.swapaxes(s, -1, -2)
    np.testing.assert_allclose(project_to_so3(r @ (np.eye(3) + s)), r, atol=1e-13)


# -------------------------------------------------------------------------------------- quaternions
def test_quaternion_round_trip_random():
    r = random_rotations(200)
    q = to_quaternion(r)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-15)
    assert np.all(q[:, 0] >= 0)
    np.testing.assert_allclose(from_quaternion(q), r, atol=1e-14)


def test_quaternion_from_rotation_is_known_value():
    # rotation by angle about axis n is q = (cos(angle/2), sin(angle/2) n)
    n = np.array([1.0, 2.0, -2.0]) / 3.0
    angle = 0.7
    q = to_quaternion(axis_angle(n, angle))
    np.testing.assert_allclose(q, np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * n]), atol=1e-15)


@pytest.mark.parametrize(
    "axis, angle, branch",
    [
        ([0.3, -0.5, 0.8], 0.4, 0),  # small angle: w largest
        ([1.0, 0.1, -0.2], 2.9, 1),  # ~166 deg about ~x: x largest
        ([0.1, 1.0, 0.2], 2.9, 2),  # ~y
        ([-0.2, 0.1, 1.0], 2.9, 3),  # ~z
        ([1.0, 0.0, 0.0], np.pi, 1),  # exactly 180 deg (w = 0)
        ([0.0, 1.0, 0.0], np.pi, 2),
        ([0.0, 0.0, 1.0], np.pi, 3),
        ([0.6, 0.0, 0.8], np.pi - 1e-9, 3),  # near 180 deg, off-axis
        ([0.8, -0.6, 0.0], np.pi - 1e-7, 1),
    ],
)
def test_quaternion_round_trip_all_shepperd_branches(axis, angle, branch):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    r = axis_angle(axis, angle)
    expected = np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])
    # the test case really exercises the intended branch (largest |component|)
    assert np.argmax(np.abs(expected)) == branch
    q = to_quaternion(r)
    np.testing.assert_allclose(from_quaternion(q), r, atol=1e-14)
    # q and -q are the same rotation; at 180 deg w = 0 and either sign is correct
    sign = 1.0 if np.dot(q, expected) >= 0 else -1.0
    np.testing.assert_allclose(sign * q, expected, atol=1e-14)
    assert q[0] >= 0


def test_quaternion_batch_matches_single():
    r = random_rotations(7)
    q = to_quaternion(r)
    for k in range(7):
        np.testing.assert_allclose(to_quaternion(r[k]), q[k], atol=0)
    assert to_quaternion(np.eye(3)).shape == (4,)
    np.testing.assert_allclose(to_quaternion(np.eye(3)), [1.0, 0.0, 0.0, 0.0], atol=0)


def test_from_quaternion_normalises():
    q = np.array([2.0, 0.0, 0.0, 2.0])  # 90 deg about z, not unit length
    np.testing.assert_allclose(from_quaternion(q), axis_angle([0.0, 0.0, 1.0], np.pi / 2), atol=1e-15)


# ---------------------------------------------------------------------------------- exp / axis-angle
def test_axis_angle_textbook():
    # 90 deg about z maps x -> y, y -> -x
    r = axis_angle([0.0, 0.0, 1.0], np.pi / 2)
    np.testing.assert_allclose(r @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(r @ [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], atol=1e-15)
    assert_rotation(axis_angle(np.tile([0.0, 0.6, 0.8], (5, 1)), RNG.uniform(-4, 4, size=5)))


def test_expm_so3_matches_axis_angle():
    w = RNG.normal(size=(50, 3)) * 2.0
    theta = np.linalg.norm(w, axis=-1)
    np.testing.assert_allclose(expm_so3(w), axis_angle(w / theta[:, None], theta), atol=1e-14)


def test_expm_so3_matches_matrix_exponential_series():
    from scipy.linalg import expm

    for w in RNG.normal(size=(10, 3)) * 1.5:
        np.testing.assert_allclose(expm_so3(w), expm(hat(w)), atol=1e-13)


def test_expm_so3_small_and_zero():
    np.testing.assert_allclose(expm_so3(np.zeros(3)), np.eye(3), atol=0)
    w = np.array([1e-13, -2e-13, 3e-13])
    np.testing.assert_allclose(expm_so3(w), np.eye(3) + hat(w), atol=1e-25)
    assert_rotation(expm_so3(np.array([[0.0, 0.0, 0.0], [1e-8, 0, 0], [0.0, 3.0, 0.0]])))


def test_rotation_angle():
    r = random_rotations(10)
    w = RNG.normal(size=(10, 3))
    w = w / np.linalg.norm(w, axis=-1, keepdims=True) * RNG.uniform(0.1, 3.0, size=(10, 1))
    np.testing.assert_allclose(rotation_angle(r, r @ expm_so3(w)), np.linalg.norm(w, axis=-1), atol=1e-7)
    np.testing.assert_allclose(rotation_angle(r, r), 0.0, atol=1e-7)


# ------------------------------------------------------------------------------ perching angles
def test_pitch_and_attitude_error_hover_and_perch():
    assert pitch_deg(np.eye(3)) == pytest.approx(0.0, abs=1e-12)
    assert attitude_error_deg(np.eye(3)) == pytest.approx(90.0, abs=1e-12)
    rp = perch_attitude()
    assert pitch_deg(rp) == pytest.approx(90.0, abs=1e-12)
    assert attitude_error_deg(rp) == pytest.approx(0.0, abs=1e-6)
    np.testing.assert_allclose(rp[:, 2], [-1.0, 0.0, 0.0], atol=1e-15)
    # docs/conventions.md: with yaw 0, R_P = [z, y, -x] (columns)
    np.testing.assert_allclose(rp, np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]), atol=1e-15)
    assert_rotation(rp)


@pytest.mark.parametrize("theta_deg", [-30.0, 10.0, 45.0, 60.0, 89.0, 100.0, 135.0])
def test_pitch_is_rotation_about_y(theta_deg):
    # pitching the thrust axis towards -x: rotation by -theta about +y takes z to (-sin, 0, cos)
    r = axis_angle([0.0, 1.0, 0.0], -np.radians(theta_deg))
    np.testing.assert_allclose(r[:, 2], [-np.sin(np.radians(theta_deg)), 0.0, np.cos(np.radians(theta_deg))],
                               atol=1e-15)
    assert pitch_deg(r) == pytest.approx(theta_deg, abs=1e-10)
    assert attitude_error_deg(r) == pytest.approx(abs(90.0 - theta_deg), abs=1e-6)


def test_attitude_error_is_angle_to_minus_x():
    r = random_rotations(100)
    expected = np.degrees(np.arccos(np.clip(-r[:, 0, 2], -1, 1)))
    np.testing.assert_allclose(attitude_error_deg(r), expected, atol=1e-10)
    # independent of rotations about b_z and of yaw about x (the wall normal)
    rp = perch_attitude()
    assert attitude_error_deg(rp @ axis_angle([0, 0, 1.0], 1.0)) == pytest.approx(0.0, abs=1e-6)
    tilted = axis_angle([0, 0, 1.0], np.radians(20.0)) @ rp  # thrust axis 20 deg off the wall normal
    assert attitude_error_deg(tilted) == pytest.approx(20.0, abs=1e-10)
    # batched shapes
    assert attitude_error_deg(r).shape == (100,) and pitch_deg(r).shape == (100,)


# -------------------------------------------------------------------------- rotation_from_thrust_axis
def test_rotation_from_thrust_axis_has_given_bz_and_is_rotation():
    b_z = RNG.normal(size=(200, 3))
    b_z /= np.linalg.norm(b_z, axis=-1, keepdims=True)
    b_z = b_z[np.abs(b_z[:, 1]) < 0.95]  # away from the singular set b_z || e_y (yaw 0 below)
    yaw = RNG.uniform(-np.pi, np.pi, size=len(b_z))
    e_y = np.stack([-np.sin(yaw), np.cos(yaw), np.zeros_like(yaw)], -1)
    keep = np.abs(np.sum(b_z * e_y, -1)) < 0.95
    b_z, yaw, e_y = b_z[keep], yaw[keep], e_y[keep]
    r = rotation_from_thrust_axis(3.0 * b_z, yaw)  # the norm of the input does not matter
    assert_rotation(r)
    np.testing.assert_allclose(r[..., :, 2], b_z, atol=1e-14)
    # heading: b_x is perpendicular to e_y (the paper's construction)
    np.testing.assert_allclose(np.sum(r[..., :, 0] * e_y, -1), 0.0, atol=1e-14)


@pytest.mark.parametrize("yaw", [0.0, 0.4, -1.2, 3.0])
def test_rotation_from_thrust_axis_in_hover_is_yaw(yaw):
    np.testing.assert_allclose(rotation_from_thrust_axis(np.array([0.0, 0.0, 1.0]), yaw),
                               axis_angle([0.0, 0.0, 1.0], yaw), atol=1e-15)


def test_rotation_from_thrust_axis_regular_at_perch():
    # at b_z = -x with yaw 0 the construction is smooth: nearby thrust axes give nearby rotations
    r0 = rotation_from_thrust_axis(np.array([-1.0, 0.0, 0.0]), 0.0)
    assert np.all(np.isfinite(r0))
    assert_rotation(r0)
    np.testing.assert_allclose(r0, perch_attitude(0.0), atol=0)
    for eps in (1e-3, 1e-5, 1e-7):
        d = RNG.normal(size=(20, 3))
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        r = rotation_from_thrust_axis(np.array([-1.0, 0.0, 0.0]) + eps * d, 0.0)
        change = np.linalg.norm(r - r0, axis=(-2, -1))
        assert np.all(change < 5 * eps), (eps, change.max())  # Lipschitz, no blow-up
    # perch attitude with yaw: b_z stays -x and b_x stays perpendicular to e_y
    for yaw in (0.3, -0.5):
        rp = perch_attitude(yaw)
        assert_rotation(rp)
        np.testing.assert_allclose(rp[:, 2], [-1.0, 0.0, 0.0], atol=1e-15)
        np.testing.assert_allclose(rp[:, 0] @ [-np.sin(yaw), np.cos(yaw), 0.0], 0.0, atol=1e-15)


def test_tilt_to_thrust_axis_is_the_smallest_turn_onto_the_axis():
    from perchbench.rotations import rotation_angle, tilt_to_thrust_axis

    rng = np.random.default_rng(3)
    r = expm_so3(rng.normal(size=(200, 3)))
    b = rng.normal(size=(200, 3))
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    out = tilt_to_thrust_axis(r, b)
    assert np.allclose(out[:, :, 2], b, atol=1e-12)
    assert np.allclose(out @ np.swapaxes(out, 1, 2), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(out), 1.0)
    # the turn is exactly the angle between the axes: nothing about the axis is added
    between = np.arccos(np.clip(np.sum(r[:, :, 2] * b, axis=1), -1, 1))
    assert np.allclose(rotation_angle(r, out), between, atol=1e-7)
    # already aligned: unchanged; opposite: a half turn
    assert np.allclose(tilt_to_thrust_axis(r, r[:, :, 2]), r, atol=1e-12)
    flipped = tilt_to_thrust_axis(r[:3], -r[:3, :, 2])
    assert np.allclose(flipped[:, :, 2], -r[:3, :, 2], atol=1e-12)
