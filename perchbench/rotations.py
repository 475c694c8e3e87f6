"""Rotation helpers on SO(3), batched over leading axes.

All functions accept arrays with arbitrary leading batch axes ``(..., 3)`` or ``(..., 3, 3)``.
Rotation matrices map body-frame vectors to the world frame: ``v_world = R @ v_body``; the columns of
``R`` are the body axes ``b_x, b_y, b_z`` expressed in the world frame.
"""

from __future__ import annotations

import numpy as np


def hat(w: np.ndarray) -> np.ndarray:
    """Hat map R^3 -> so(3): ``hat(w) @ y == cross(w, y)``. ``w``: (..., 3) -> (..., 3, 3)."""
    w = np.asarray(w, dtype=float)
    out = np.zeros(w.shape[:-1] + (3, 3))
    out[..., 0, 1] = -w[..., 2]
    out[..., 0, 2] = w[..., 1]
    out[..., 1, 0] = w[..., 2]
    out[..., 1, 2] = -w[..., 0]
    out[..., 2, 0] = -w[..., 1]
    out[..., 2, 1] = w[..., 0]
    return out


def vee(m: np.ndarray) -> np.ndarray:
    """Vee map so(3) -> R^3, the inverse of :func:`hat`; uses the antisymmetric part of ``m``."""
    m = np.asarray(m, dtype=float)
    return 0.5 * np.stack(
        [m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], axis=-1
    )


def project_to_so3(m: np.ndarray) -> np.ndarray:
    """Closest rotation (Frobenius norm) to each 3x3 matrix, by SVD polar decomposition."""
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt))
    u = u.copy()
    u[..., :, 2] *= d[..., None]
    return u @ vt


def axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: rotation by ``angle`` (rad, (...)) about unit ``axis`` ((..., 3))."""
    axis = np.asarray(axis, dtype=float)
    angle = np.asarray(angle, dtype=float)[..., None, None]
    k = hat(axis)
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


def expm_so3(w: np.ndarray) -> np.ndarray:
    """Exponential map so(3) -> SO(3) of the rotation vector ``w`` ((..., 3), rad)."""
    w = np.asarray(w, dtype=float)
    theta = np.linalg.norm(w, axis=-1)
    small = theta < 1e-12
    safe = np.where(small, 1.0, theta)
    axis = w / safe[..., None]
    r = axis_angle(axis, theta)
    return np.where(small[..., None, None], np.eye(3) + hat(w), r)


def rotation_angle(r_a: np.ndarray, r_b: np.ndarray) -> np.ndarray:
    """Angle (rad) of the relative rotation ``r_a^T r_b``; (..., 3, 3) x2 -> (...)."""
    rel = np.swapaxes(r_a, -1, -2) @ r_b
    c = 0.5 * (np.trace(rel, axis1=-2, axis2=-1) - 1.0)
    return np.arccos(np.clip(c, -1.0, 1.0))


def to_quaternion(r: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> unit quaternions (..., 4) ordered (w, x, y, z), w >= 0."""
    r = np.asarray(r, dtype=float)
    m00, m11, m22 = r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]
    # Four candidate formulas; take the numerically best one per element (Shepperd's method).
    qw = 0.5 * np.sqrt(np.maximum(0.0, 1 + m00 + m11 + m22))
    qx = 0.5 * np.sqrt(np.maximum(0.0, 1 + m00 - m11 - m22))
    qy = 0.5 * np.sqrt(np.maximum(0.0, 1 - m00 + m11 - m22))
    qz = 0.5 * np.sqrt(np.maximum(0.0, 1 - m00 - m11 + m22))
    stacked = np.stack([qw, qx, qy, qz], axis=-1)
    best = np.argmax(stacked, axis=-1)
    s21 = r[..., 2, 1] - r[..., 1, 2]
    s02 = r[..., 0, 2] - r[..., 2, 0]
    s10 = r[..., 1, 0] - r[..., 0, 1]
    a01 = r[..., 0, 1] + r[..., 1, 0]
    a02 = r[..., 0, 2] + r[..., 2, 0]
    a12 = r[..., 1, 2] + r[..., 2, 1]
    cands = [
        np.stack([qw, s21 / (4 * qw + 1e-300), s02 / (4 * qw + 1e-300), s10 / (4 * qw + 1e-300)], -1),
        np.stack([s21 / (4 * qx + 1e-300), qx, a01 / (4 * qx + 1e-300), a02 / (4 * qx + 1e-300)], -1),
        np.stack([s02 / (4 * qy + 1e-300), a01 / (4 * qy + 1e-300), qy, a12 / (4 * qy + 1e-300)], -1),
        np.stack([s10 / (4 * qz + 1e-300), a02 / (4 * qz + 1e-300), a12 / (4 * qz + 1e-300), qz], -1),
    ]
    q = np.choose(best[..., None], cands)
    q = q * np.where(q[..., :1] < 0, -1.0, 1.0)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def from_quaternion(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) ordered (w, x, y, z) -> rotation matrices (..., 3, 3)."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def pitch_deg(r: np.ndarray) -> np.ndarray:
    """Perching pitch (deg): ``degrees(atan2(-b_z . x, b_z . z))``; 0 in hover, 90 when perched."""
    bz = np.asarray(r)[..., :, 2]
    return np.degrees(np.arctan2(-bz[..., 0], bz[..., 2]))


def attitude_error_deg(r: np.ndarray) -> np.ndarray:
    """Angle (deg) between the thrust axis ``b_z`` and the perched direction ``-x``."""
    bz = np.asarray(r)[..., :, 2]
    bz = bz / np.linalg.norm(bz, axis=-1, keepdims=True)
    return np.degrees(np.arccos(np.clip(-bz[..., 0], -1.0, 1.0)))


def rotation_from_thrust_axis(b_z: np.ndarray, yaw_rad: np.ndarray) -> np.ndarray:
    """Desired attitude from a thrust direction and a heading, the paper's construction (Sec. IV-A).

    ``e_y = (-sin psi, cos psi, 0)``, ``b_x = e_y x b_z / |.|``, ``b_y = b_z x b_x``. Unlike the
    b_x-projection of Lee et al., this is regular at pitch 90 deg with yaw 0 (the perched attitude),
    and singular only when ``b_z`` is parallel to ``e_y`` (rolled 90 deg), which a perch never is.

    b_z: (..., 3), yaw_rad: (...) -> (..., 3, 3) with columns (b_x, b_y, b_z).
    """
    b_z = np.asarray(b_z, dtype=float)
    b_z = b_z / np.linalg.norm(b_z, axis=-1, keepdims=True)
    yaw = np.asarray(yaw_rad, dtype=float)
    e_y = np.stack([-np.sin(yaw), np.cos(yaw), np.zeros_like(yaw)], axis=-1)
    e_y = np.broadcast_to(e_y, b_z.shape)
    b_x = np.cross(e_y, b_z)
    b_x = b_x / np.linalg.norm(b_x, axis=-1, keepdims=True)
    b_y = np.cross(b_z, b_x)
    return np.stack([b_x, b_y, b_z], axis=-1)


def tilt_to_thrust_axis(rotation: np.ndarray, b_z: np.ndarray) -> np.ndarray:
    """``rotation`` (..., 3, 3) turned by the smallest rotation that takes its thrust axis onto ``b_z``
    (..., 3): the attitude with thrust axis ``b_z`` nearest to ``rotation`` (no turn about the axis).

    With ``a`` the current axis and ``c = a . b``, ``s = a x b``: ``Q = I + hat(s) + hat(s)^2 / (1 + c)``
    (Rodrigues); for ``b`` opposite to ``a`` (c -> -1) the turn is about ``rotation``'s x axis by pi.
    Returns (..., 3, 3).
    """
    r = np.asarray(rotation, dtype=float)
    b = np.asarray(b_z, dtype=float)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    a = r[..., :, 2]
    c = np.sum(a * b, axis=-1)
    s = np.cross(a, b)
    k = hat(s)
    near_opposite = c < -1.0 + 1e-9
    q = np.eye(3) + k + (k @ k) / np.where(near_opposite, 1.0, 1.0 + c)[..., None, None]
    if np.any(near_opposite):
        flip = axis_angle(r[..., :, 0], np.full(c.shape, np.pi))
        q = np.where(near_opposite[..., None, None], flip, q)
    return q @ r


def thrust_axis_heading(rotation: np.ndarray) -> np.ndarray:
    """A heading psi for :func:`rotation_from_thrust_axis` from an attitude ``rotation`` (..., 3, 3).

    ``psi = atan2(-R01, R11)``, the heading of the body y axis. The construction's ``b_y`` is ``e_y``
    projected onto the plane normal to ``b_z``, so this rebuilds ``rotation`` exactly whenever ``b_y`` is
    horizontal (hover with roll or pitch about a horizontal axis), and it stays smooth through pitch
    90 deg, where the heading of ``b_x`` (Euler ZYX yaw, ``atan2(R10, R00)``) is undefined. With ``b_z``
    horizontal the construction can only make ``b_x = +-z``: a rotation about the thrust axis away from
    that is not representable by any heading, and the rebuilt attitude differs by it. Returns (...) in
    (-pi, pi].
    """
    r = np.asarray(rotation, dtype=float)
    return np.arctan2(-r[..., 0, 1], r[..., 1, 1])


def perch_attitude(yaw_rad: float = 0.0) -> np.ndarray:
    """The perched attitude R_P: thrust axis ``b_z = -x`` (underside to the wall), heading ``yaw_rad``."""
    return rotation_from_thrust_axis(np.array([-1.0, 0.0, 0.0]), np.asarray(yaw_rad, dtype=float))
