"""Fast feasibility test of min-snap plans, vectorised over many candidate durations.

:class:`FastFeasibility` gives the same verdict as :func:`perchbench.feasibility.check_feasibility`
(same sample times, same limits) as a *slack*: the smallest margin left over the samples, each limit's
normalised by its range, >= 0 where the plan passes. The flatness map of :mod:`perchbench.flatness` is
evaluated in closed form for yaw 0 (:func:`_rates`; a constant heading is turned out of the flat outputs first), with the exact dOmega/dt, and the motor thrusts
follow from the inverse dynamics (:func:`perchbench.model.equations.body_torque`) and the inverse allocation matrix.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from perchbench.model import equations

from perchbench.planners.minsnap_qp import N_COEFFS, SegmentLayout, _vander
from perchbench.problem.vehicle import Vehicle

SLACK_GUARD = 1e-5
"""The search accepts a duration when its slack is >= this (1e-5 of the thrust range, 65 uN for the
default vehicle): far below any physical margin, and above the difference between the exact dOmega/dt
used here and the central difference (step 1e-4 s) of perchbench.flatness, which reaches ~5e-7 of the
range near the limits, so the returned plan always passes check_feasibility."""


def _shift_matrix(order: int) -> np.ndarray:
    """(8, 8) D with ``c @ D`` the coefficients (in v) of the ``order``-th derivative of
    ``sum_k c_k v^k``: ``D[j, j - order] = j! / (j - order)!``."""
    m = np.zeros((N_COEFFS, N_COEFFS))
    for j in range(order, N_COEFFS):
        m[j, j - order] = math.perm(j, order)
    return m


_SHIFT = [_shift_matrix(k) for k in range(5)]  # derivative orders 0..4
_SHIFT_AJS = np.stack([_SHIFT[k] for k in (2, 3, 4)], axis=1)  # (8, 3, 8): acceleration, jerk, snap
_ORDERS_AJS = np.array([2, 3, 4])[None, None, :, None, None]


@dataclass(frozen=True)
class FeasibilityLimits:
    """The limits of ``check_feasibility(plan, vehicle, margin, dt_s)``, margin applied (SI units).

    Attributes:
        motor_lo_n, motor_hi_n: per-motor thrust interval, ``[T_min + m span, T_max - m span]``.
        span_n: ``T_max - T_min``, the motor thrust range.
        rate_max_radps: ``(1 - m) body_rate_max``; body_rate_max_radps: the vehicle's limit.
        mass_kg, gravity_mps2: of the vehicle.
        inverse_allocation: (4, 4) maps (torque (3), collective thrust) to the four motor thrusts.
        inertia: (3, 3) J in the body frame (kg m^2).
        dt_s: sample spacing of the check.
    """

    motor_lo_n: float
    motor_hi_n: float
    span_n: float
    rate_max_radps: float
    body_rate_max_radps: float
    mass_kg: float
    gravity_mps2: float
    inverse_allocation: np.ndarray
    inertia: np.ndarray
    dt_s: float

    @classmethod
    def from_vehicle(cls, vehicle: Vehicle, margin: float, dt_s: float) -> FeasibilityLimits:
        span = vehicle.thrust_max_n - vehicle.thrust_min_n
        inertia = np.asarray(vehicle.inertia_kgm2, float)
        return cls(
            motor_lo_n=vehicle.thrust_min_n + margin * span, motor_hi_n=vehicle.thrust_max_n - margin * span,
            span_n=span, rate_max_radps=(1 - margin) * vehicle.body_rate_max_radps,
            body_rate_max_radps=vehicle.body_rate_max_radps, mass_kg=vehicle.mass_kg,
            gravity_mps2=vehicle.gravity_mps2, inverse_allocation=vehicle.inverse_allocation_matrix,
            inertia=inertia, dt_s=dt_s,
        )


def evaluate_normalised(coef: np.ndarray, u: np.ndarray, order: int, layout: SegmentLayout) -> np.ndarray:
    """d^order p / du^order (K, 3) of one coefficient vector (n,) at normalised times u (K,) in [0, 1]
    (order 0..4)."""
    c = coef.reshape(layout.segments, 3, N_COEFFS)
    u = np.asarray(u, float)
    if layout.segments == 1:
        return _vander(u) @ (c[0] @ _SHIFT[order]).T
    out = np.empty((len(u), 3))
    seg = np.clip(np.searchsorted(layout.knots, u, side="right") - 1, 0, layout.segments - 1)
    for s in range(layout.segments):
        rows = seg == s
        w = layout.fractions[s]
        out[rows] = _vander((u[rows] - layout.knots[s]) / w) @ (c[s] @ _SHIFT[order]).T / w ** order
    return out


def _rates(f: np.ndarray, j: np.ndarray, s: np.ndarray):
    """|f| (M,), body rates Omega and dOmega/dt (3, M) from the specific thrust f = a - g, the
    jerk j and the snap s ((3, M) each, SI units), for yaw 0 and zero yaw rate.

    :func:`perchbench.flatness.attitude_and_rates` in closed form: with e_y = (0, 1, 0),
    b_x = (f_z, 0, -f_x) / sqrt(q), q = f_x^2 + f_z^2, and Omega = vee(R^T dR/dt) =
    (-b_y . db_z/dt, b_x . db_z/dt, b_y . db_x/dt)::

        Omega_x = (f_y (f_x j_x + f_z j_z) - q j_y) / (|f|^2 sqrt q)
        Omega_y = (f_z j_x - f_x j_z) / (|f| sqrt q)
        Omega_z = f_y (f_z j_x - f_x j_z) / (|f| q)

    dOmega/dt is their exact time derivative (df/dt = j, dj/dt = s), where
    :mod:`perchbench.flatness` takes a central difference of step 1e-4 s (they agree to ~1e-8).
    """
    fx, fy, fz = f
    jx, jy, jz = j
    sx, sy, sz = s
    q = fx * fx + fz * fz
    f_sq = q + fy * fy
    f_norm = np.sqrt(f_sq)
    sq = np.sqrt(q)
    qd = fx * jx + fz * jz  # (dq/dt) / 2
    r_f = (qd + fy * jy) / f_sq  # (f . j) / |f|^2 = (d|f|/dt) / |f|
    r_q = qd / q  # (d sqrt(q)/dt) / sqrt(q)
    n_y = fz * jx - fx * jz
    n_y_dot = fz * sx - fx * sz
    n_x = fy * qd - q * jy
    n_x_dot = fy * (jx * jx + jz * jz + fx * sx + fz * sz) - qd * jy - q * sy
    d_x = f_sq * sq
    d_y = f_norm * sq
    d_z = f_norm * q
    w = np.empty((3, len(q)))
    w_dot = np.empty((3, len(q)))
    np.divide(n_x, d_x, out=w[0])
    np.divide(n_y, d_y, out=w[1])
    np.divide(fy * n_y, d_z, out=w[2])
    w_dot[0] = n_x_dot / d_x - w[0] * (2 * r_f + r_q)
    w_dot[1] = n_y_dot / d_y - w[1] * (r_f + r_q)
    w_dot[2] = (jy * n_y + fy * n_y_dot) / d_z - w[2] * (r_f + 2 * r_q)
    return f_norm, w, w_dot


class FastFeasibility:
    """Feasibility slack of min-snap plans of one segment layout under fixed limits."""

    def __init__(self, layout: SegmentLayout, limits: FeasibilityLimits, yaw_rad: float = 0.0):
        self.layout = layout
        self.limits = limits
        self._arange_cache = np.arange(1024, dtype=float)
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        self._unyaw = None if yaw_rad == 0.0 else np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        """``Rz(-psi)``: the plans' constant heading ``psi`` turned out of f, j and s, so that the closed form
        for yaw 0 (:func:`_rates`) gives their body rates (None for psi = 0)."""

    def slack(self, coef: np.ndarray, durations) -> np.ndarray:
        """Feasibility slack (K,) of K plans, normalised coefficients (K, n) at durations (K,) in s:
        the plan passes ``check_feasibility(plan, vehicle, margin, dt_s)`` when it is >= 0 (-inf for
        non-finite inputs).

        The same sample times ``linspace(0, T, max(3, ceil(T / dt) + 1))`` and the same limits as
        :func:`perchbench.feasibility.check_feasibility`. The slack is the smallest margin left over
        samples, each limit's normalised by its range:
        ``min((T_i - lo) / span, (hi - T_i) / span, (T - 4 lo) / (4 span), (4 hi - T) / (4 span),
        (rate_limit - |Omega|) / body_rate_max)`` (T_i: motor thrusts, T: collective thrust).
        """
        lim, layout = self.limits, self.layout
        durations = np.asarray(durations, float)
        k_count = len(durations)
        dt = lim.dt_s
        counts = [max(3, int(math.ceil(T / dt)) + 1) for T in durations.tolist()]
        ends = np.cumsum(counts)
        offsets = ends - counts
        total = int(ends[-1])
        u = np.concatenate([self._arange(n) * (1.0 / (n - 1)) for n in counts])
        u[ends - 1] = 1.0
        c = coef.reshape(k_count, layout.segments, 3, N_COEFFS)
        if layout.segments == 1:
            v = u
            blocks = [(k, 0, int(offsets[k]), int(ends[k])) for k in range(k_count)]
        else:
            seg = np.clip(np.searchsorted(layout.knots, u, side="right") - 1, 0, layout.segments - 1)
            v = (u - layout.knots[seg]) / layout.fractions[seg]
            blocks = []
            for k in range(k_count):
                o, e = int(offsets[k]), int(ends[k])
                cuts = o + np.searchsorted(seg[o:e], np.arange(layout.segments + 1))
                blocks += [(k, s, int(cuts[s]), int(cuts[s + 1])) for s in range(layout.segments)
                           if cuts[s + 1] > cuts[s]]
        vt = np.empty((N_COEFFS, total))  # Vandermonde rows v^0..v^7
        vt[0] = 1.0
        vt[1] = v
        for k in range(2, N_COEFFS):
            np.multiply(vt[k - 1], v, out=vt[k])
        # (9, 8) per plan and segment: rows f = a - g (3), jerk (3), snap (3) in seconds
        h = layout.fractions[None, :] * durations[:, None]
        dmat = np.einsum("ksaj,jor->ksoar", c, _SHIFT_AJS)
        dmat /= h[:, :, None, None, None] ** _ORDERS_AJS
        dmat = dmat.reshape(k_count, layout.segments, 9, N_COEFFS)
        dmat[:, :, 2, 0] += lim.gravity_mps2
        rows = np.empty((9, total))
        for k, s, o, e in blocks:
            np.matmul(dmat[k, s], vt[:, o:e], out=rows[:, o:e])
        if self._unyaw is not None:
            rows = (self._unyaw @ rows.reshape(3, 3, total)).reshape(9, total)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            f_norm, w, w_dot = _rates(rows[0:3], rows[3:6], rows[6:9])
            wrench = np.empty((4, total))  # torque (3) and collective thrust T
            wrench[0], wrench[1], wrench[2] = equations.body_torque(lim.inertia, w, w_dot)
            np.multiply(f_norm, lim.mass_kg, out=wrench[3])
            motors = lim.inverse_allocation @ wrench
            margins = np.empty((5, total))  # in N of motor thrust
            np.subtract(motors.min(axis=0), lim.motor_lo_n, out=margins[0])
            np.subtract(lim.motor_hi_n, motors.max(axis=0), out=margins[1])
            np.multiply(wrench[3] - 4 * lim.motor_lo_n, 0.25, out=margins[2])
            np.multiply(4 * lim.motor_hi_n - wrench[3], 0.25, out=margins[3])
            rate = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
            np.multiply(lim.rate_max_radps - rate, lim.span_n / lim.body_rate_max_radps, out=margins[4])
            slack = margins.min(axis=0) / lim.span_n
        slack[~np.isfinite(slack)] = -np.inf
        return np.minimum.reduceat(slack, offsets)

    def _arange(self, n: int) -> np.ndarray:
        """0, 1, ..., n - 1 as floats (a view of a cached array)."""
        if n > len(self._arange_cache):
            self._arange_cache = np.arange(2 * n, dtype=float)
        return self._arange_cache[:n]
