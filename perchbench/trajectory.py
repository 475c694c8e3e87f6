"""The one trajectory interface: every planner returns a :class:`Trajectory`, every tracker reads one.

A trajectory is a map ``t -> flat outputs`` on ``[0, duration]`` (seconds, t = 0 at launch)::

    sample(t) -> FlatOutput(position_m, velocity_mps, acceleration_mps2, jerk_mps3, snap_mps4,
                            yaw_rad, yaw_rate_radps, [attitude, body_rate_radps, thrust_n,
                            yaw_accel_radps2])

``t`` may be a scalar (fields without the leading axis) or an array of K times (fields with a leading
K axis). Outside ``[0, duration]`` a trajectory continues at its end velocity with zero acceleration,
jerk and snap (and holds yaw and any attitude/rate/thrust references), so a tracker that lags behind
the plan keeps a consistent reference.

Two implementations, and a wrapper:

* :class:`PiecewisePolynomialTrajectory`: polynomial segments, derivatives exact.
* :class:`SampledTrajectory`: knots (t_k, p_k, v_k, a_k[, j_k[, s_k]]) joined by Hermite polynomials of
  degree 5 (7 when jerk is given, 9 with snap too), so velocity, acceleration, jerk and snap are the
  derivatives of one C2 (C3, C4) curve, equal to the given samples at the knots and consistent with finite differences of the
  positions in between. Attitude, body rates and thrust, when given, are interpolated linearly (the
  attitude re-projected onto SO(3)).

Both save to and load from CSV (:func:`save_csv`, :func:`load_csv`).
"""

from __future__ import annotations

import functools
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np

from perchbench.errors import UserInputError
from perchbench.rotations import from_quaternion, project_to_so3, to_quaternion


@dataclass(frozen=True)
class FlatOutput:
    """Trajectory samples; arrays have a leading axis K (absent for a scalar time).

    Attributes:
        t_s: (K,) times.
        position_m, velocity_mps, acceleration_mps2, jerk_mps3: (K, 3) world frame.
        snap_mps4: (K, 3) or None where the trajectory does not define it.
        yaw_rad, yaw_rate_radps: (K,) heading psi of the paper's e_y = (-sin psi, cos psi, 0).
        attitude: (K, 3, 3) body -> world rotation the plan assumes, or None.
        body_rate_radps: (K, 3) body-frame rates the plan assumes, or None.
        thrust_n: (K,) collective thrust the plan assumes, or None.
        yaw_accel_radps2: (K,) yaw acceleration, or None where the trajectory does not define it (read
            as 0 by the flatness map).
    """

    t_s: np.ndarray
    position_m: np.ndarray
    velocity_mps: np.ndarray
    acceleration_mps2: np.ndarray
    jerk_mps3: np.ndarray
    snap_mps4: np.ndarray | None
    yaw_rad: np.ndarray
    yaw_rate_radps: np.ndarray
    attitude: np.ndarray | None = None
    body_rate_radps: np.ndarray | None = None
    thrust_n: np.ndarray | None = None
    yaw_accel_radps2: np.ndarray | None = None

    def at(self, index) -> "FlatOutput":
        """The samples at ``index`` (an int drops the K axis)."""
        return FlatOutput(**{f.name: (None if getattr(self, f.name) is None else getattr(self, f.name)[index])
                             for f in fields(self)})


class Trajectory(ABC):
    """Interface of a planned trajectory. Implement ``duration`` and ``_sample_inside``.

    Attributes:
        aim_point_m: (3,) the point the planner aimed at when it is not the perch point (the ``rl``
            planner's re-aimed rollout, which the ``policy`` tracker is told), or None: the perch point.
    """

    aim_point_m: np.ndarray | None = None

    @property
    @abstractmethod
    def duration(self) -> float:
        """Planned time from launch (t = 0) to the perch (s)."""

    @abstractmethod
    def _sample_inside(self, t: np.ndarray) -> FlatOutput:
        """Samples at times (K,) inside [0, duration]."""

    def sample(self, t) -> FlatOutput:
        """Flat outputs at scalar ``t`` or an array of times (s); see :class:`FlatOutput`."""
        scalar = np.ndim(t) == 0
        t = np.atleast_1d(np.asarray(t, dtype=float))
        t_in = np.clip(t, 0.0, self.duration)
        out = self._sample_inside(t_in)
        outside = t != t_in
        if np.any(outside):
            dt = (t - t_in)[:, None]
            zero = np.where(outside[:, None], 0.0, 1.0)
            out = replace(
                out,
                t_s=t,
                position_m=out.position_m + dt * out.velocity_mps,
                acceleration_mps2=out.acceleration_mps2 * zero,
                jerk_mps3=out.jerk_mps3 * zero,
                snap_mps4=None if out.snap_mps4 is None else out.snap_mps4 * zero,
                yaw_rate_radps=out.yaw_rate_radps * zero[:, 0],
                yaw_accel_radps2=None if out.yaw_accel_radps2 is None else out.yaw_accel_radps2 * zero[:, 0],
                body_rate_radps=out.body_rate_radps,
            )
        return out.at(0) if scalar else out


class ShiftedTrajectory(Trajectory):
    """A plan made during a flight, in flight time: ``sample(t) = plan.sample(t - start_s)``.

    A replan's trajectory starts at its own t = 0 (the state it was planned from); the simulator flies it
    from flight time ``start_s`` on. ``duration`` is the flight time at which the plan ends
    (``start_s + plan.duration``). Before ``start_s`` the plan is extrapolated backwards at its start
    velocity (as :meth:`Trajectory.sample` does past either end).

    Attributes:
        plan: the planner's own trajectory (its attributes, e.g. a solver solution, stay reachable).
        start_s: flight time of the plan's t = 0 (s).
    """

    def __init__(self, plan: Trajectory, start_s: float):
        if isinstance(plan, ShiftedTrajectory):  # one level: shifts add up
            plan, start_s = plan.plan, plan.start_s + start_s
        self.plan = plan
        self.start_s = float(start_s)
        self.aim_point_m = plan.aim_point_m

    @property
    def duration(self) -> float:
        return self.start_s + self.plan.duration

    def _sample_inside(self, t: np.ndarray) -> FlatOutput:
        return self.sample(t)

    def sample(self, t) -> FlatOutput:
        scalar = np.ndim(t) == 0
        t = np.atleast_1d(np.asarray(t, dtype=float))
        tau = t - self.start_s
        tau = np.where((tau < 0) & (tau > -_ROUND_OFF_S), 0.0, tau)  # a tick time that equals start_s up to round-off
        out = replace(self.plan.sample(tau), t_s=t)
        return out.at(0) if scalar else out


_ROUND_OFF_S = 1e-9
"""Times this close before a shifted plan's start are its start (tick times are sums of periods)."""


def _derivative_factors(degree: int, order: int) -> np.ndarray:
    """``k! / (k - order)!`` for k = 0..degree (zero where k < order)."""
    return np.array([math.perm(k, order) if k >= order else 0 for k in range(degree + 1)], dtype=float)


class PiecewisePolynomialTrajectory(Trajectory):
    """Polynomial segments in local time: on ``[breaks[s], breaks[s+1]]``,
    ``p(t) = sum_k coeffs[s, :, k] (t - breaks[s])^k``.

    Args:
        breaks_s: (S + 1,) increasing segment boundaries, ``breaks_s[0] == 0``.
        coeffs: (S, 3, D + 1) position coefficients (m / s^k), lowest order first.
        yaw_coeffs: (S, D_yaw + 1) yaw coefficients (rad / s^k), or None for yaw = 0.
    """

    def __init__(self, breaks_s: np.ndarray, coeffs: np.ndarray, yaw_coeffs: np.ndarray | None = None):
        self.breaks_s = np.asarray(breaks_s, dtype=float)
        self.coeffs = np.asarray(coeffs, dtype=float)
        if self.breaks_s[0] != 0.0 or np.any(np.diff(self.breaks_s) <= 0):
            raise ValueError("breaks must start at 0 and increase")
        if self.coeffs.ndim != 3 or self.coeffs.shape[:2] != (len(self.breaks_s) - 1, 3):
            raise ValueError(f"coeffs must be (S, 3, D+1), got {self.coeffs.shape}")
        self.yaw_coeffs = None if yaw_coeffs is None else np.asarray(yaw_coeffs, dtype=float)

    @property
    def duration(self) -> float:
        return float(self.breaks_s[-1])

    @property
    def degree(self) -> int:
        return self.coeffs.shape[2] - 1

    def segment_index(self, t: np.ndarray) -> np.ndarray:
        """Index of the segment holding each time (K,)."""
        return np.clip(np.searchsorted(self.breaks_s, t, side="right") - 1, 0, len(self.breaks_s) - 2)

    def derivative(self, t, order: int) -> np.ndarray:
        """The ``order``-th time derivative of position at times (K,) -> (K, 3)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        seg = self.segment_index(t)
        tau = t - self.breaks_s[seg]
        return self._eval(self.coeffs[seg], tau, order)

    @staticmethod
    def _eval(c: np.ndarray, tau: np.ndarray, order: int) -> np.ndarray:
        """Evaluate coefficient rows c (K, ..., D+1) at local times tau (K,)."""
        degree = c.shape[-1] - 1
        factors = _derivative_factors(degree, order)
        powers = np.arange(degree + 1) - order
        with np.errstate(divide="ignore", invalid="ignore"):
            basis = np.where(powers >= 0, tau[:, None] ** np.maximum(powers, 0), 0.0) * factors
        basis = basis.reshape((basis.shape[0],) + (1,) * (c.ndim - 2) + (degree + 1,))
        return np.sum(c * basis, axis=-1)

    def _sample_inside(self, t: np.ndarray) -> FlatOutput:
        seg = self.segment_index(t)
        tau = t - self.breaks_s[seg]
        c = self.coeffs[seg]
        d = [self._eval(c, tau, k) for k in range(5)]
        if self.yaw_coeffs is None:
            yaw = np.zeros_like(t)
            yaw_rate = np.zeros_like(t)
            yaw_accel = np.zeros_like(t)
        else:
            yc = self.yaw_coeffs[seg]
            yaw = self._eval(yc, tau, 0)
            yaw_rate = self._eval(yc, tau, 1)
            yaw_accel = self._eval(yc, tau, 2)
        return FlatOutput(t_s=t, position_m=d[0], velocity_mps=d[1], acceleration_mps2=d[2],
                          jerk_mps3=d[3], snap_mps4=d[4], yaw_rad=yaw, yaw_rate_radps=yaw_rate,
                          yaw_accel_radps2=yaw_accel)


@functools.lru_cache(maxsize=None)
def hermite_matrix(n_derivatives: int) -> np.ndarray:
    """Map from endpoint derivatives to the coefficients of one Hermite polynomial on s in [0, 1].

    With ``n = n_derivatives`` (3: p, v, a -> degree 5; 4: p, v, a, j -> degree 7) the returned
    (2n, 2n) matrix M gives ``c = M @ [d0_0 .. d0_{n-1}, d1_0 .. d1_{n-1}]`` where ``d*_k`` is the
    k-th derivative with respect to s at s = 0 and s = 1.
    """
    size = 2 * n_derivatives
    rows = []
    for s in (0.0, 1.0):
        for order in range(n_derivatives):
            f = _derivative_factors(size - 1, order)
            p = np.arange(size) - order
            rows.append(np.where(p >= 0, f * (s ** np.maximum(p, 0) if s else (p == 0)), 0.0))
    m = np.linalg.inv(np.array(rows, dtype=float))
    m.setflags(write=False)  # cached: one matrix per size, shared by every caller
    return m


class KnotReferences:
    """Mix-in for a piecewise polynomial whose breaks are knots carrying the attitude, body rates and
    thrust the plan assumes (``knot_attitude`` (K, 3, 3), ``knot_body_rate`` (K, 3), ``knot_thrust``
    (K,), each optional): sampled by linear interpolation between knots, the attitude re-projected
    onto SO(3)."""

    knot_attitude: np.ndarray | None = None
    knot_body_rate: np.ndarray | None = None
    knot_thrust: np.ndarray | None = None

    def _lerp(self, values: np.ndarray, t: np.ndarray) -> np.ndarray:
        seg = self.segment_index(t)
        w = (t - self.breaks_s[seg]) / np.diff(self.breaks_s)[seg]
        w = w.reshape((-1,) + (1,) * (values.ndim - 1))
        return (1 - w) * values[seg] + w * values[seg + 1]

    def _sample_inside(self, t: np.ndarray) -> FlatOutput:
        out = super()._sample_inside(t)
        extra = {}
        if self.knot_attitude is not None:
            extra["attitude"] = project_to_so3(self._lerp(self.knot_attitude, t))
        if self.knot_body_rate is not None:
            extra["body_rate_radps"] = self._lerp(self.knot_body_rate, t)
        if self.knot_thrust is not None:
            extra["thrust_n"] = self._lerp(self.knot_thrust, t)
        return replace(out, **extra)


class SampledTrajectory(KnotReferences, PiecewisePolynomialTrajectory):
    """A trajectory from samples (rollouts, collocation), interpolated by Hermite polynomials.

    Args:
        t_s: (K,) increasing knot times, ``t_s[0] == 0``.
        position_m, velocity_mps, acceleration_mps2: (K, 3).
        jerk_mps3: (K, 3) or None; given, the interpolant is degree 7 and C3.
        snap_mps4: (K, 3) or None (needs the jerk); given, degree 9 and C4: the snap the trackers'
            flatness feed-forward reads is the samples' own at the knots.
        yaw_rad: (K,) or None (yaw 0); interpolated linearly, yaw rate its slope.
        attitude: (K, 3, 3), body_rate_radps: (K, 3), thrust_n: (K,): optional references.
        aim_point_m: (3,) or None: :attr:`Trajectory.aim_point_m`.
    """

    def __init__(self, t_s, position_m, velocity_mps, acceleration_mps2, jerk_mps3=None, yaw_rad=None,
                 attitude=None, body_rate_radps=None, thrust_n=None, aim_point_m=None, snap_mps4=None):
        t = np.asarray(t_s, dtype=float)
        if t.ndim != 1 or len(t) < 2:
            raise ValueError("a sampled trajectory needs at least two knots")
        t = t - t[0]
        h = np.diff(t)
        if not np.all(h > 0):
            raise ValueError("knot times must increase")
        derivs = [np.asarray(position_m, float), np.asarray(velocity_mps, float),
                  np.asarray(acceleration_mps2, float)]
        if jerk_mps3 is not None:
            derivs.append(np.asarray(jerk_mps3, float))
        if snap_mps4 is not None:
            if jerk_mps3 is None:
                raise ValueError("a sampled trajectory with snap needs its jerk too")
            derivs.append(np.asarray(snap_mps4, float))
        n = len(derivs)
        m = hermite_matrix(n)
        # endpoint derivatives with respect to s = (t - t_k) / h: d^k/ds^k = h^k d^k/dt^k
        powers = h[:, None] ** np.arange(2 * n)  # (S, 2n): h^k
        ends = np.empty((len(h), 3, 2 * n))
        for k, d in enumerate(derivs):
            ends[:, :, k] = d[:-1] * powers[:, k:k + 1]
            ends[:, :, n + k] = d[1:] * powers[:, k:k + 1]
        c_s = (ends.reshape(-1, 2 * n) @ m.T).reshape(len(h), 3, 2 * n)  # coefficients in s, (S, 3, 2n)
        c_t = c_s / powers[:, None, :]
        self.knot_t_s = t
        self.knot_yaw_rad = None if yaw_rad is None else np.asarray(yaw_rad, float)
        yaw_coeffs = None
        if yaw_rad is not None:
            y = np.asarray(yaw_rad, float)
            yaw_coeffs = np.stack([y[:-1], np.diff(y) / h], axis=-1)
        super().__init__(t, c_t, yaw_coeffs)
        self.knot_attitude = None if attitude is None else np.asarray(attitude, float)
        self.knot_body_rate = None if body_rate_radps is None else np.asarray(body_rate_radps, float)
        self.knot_thrust = None if thrust_n is None else np.asarray(thrust_n, float)
        self.knot_values = derivs
        self.aim_point_m = None if aim_point_m is None else np.asarray(aim_point_m, float)



# --------------------------------------------------------------------------------------------- CSV
_AXES = ("x", "y", "z")
_BASE_COLUMNS = (["t"] + list(_AXES) + [f"v{a}" for a in _AXES] + [f"a{a}" for a in _AXES]
                 + [f"j{a}" for a in _AXES] + ["yaw"])


def save_csv(traj: Trajectory, path: str | Path, dt_s: float = 0.002) -> None:
    """Write a trajectory as samples (SI units, header row).

    Columns ``t, x, y, z, vx, vy, vz, ax, ay, az, jx, jy, jz, yaw`` and, where the plan has them,
    ``qw, qx, qy, qz`` (attitude), ``wx, wy, wz`` (body rates), ``thrust``. A
    :class:`SampledTrajectory` is written at its knots (loading gives it back exactly); any other at
    ``dt_s`` spacing plus the end point.
    """
    if isinstance(traj, SampledTrajectory):
        t = traj.knot_t_s
    else:
        n = max(2, int(math.ceil(traj.duration / dt_s)) + 1)
        t = np.linspace(0.0, traj.duration, n)
    s = traj.sample(t)
    if isinstance(traj, SampledTrajectory):
        # knot values verbatim (the interpolant matches them up to round-off)
        p, v, a = traj.knot_values[:3]
        s = replace(s, position_m=p, velocity_mps=v, acceleration_mps2=a,
                    jerk_mps3=traj.knot_values[3] if len(traj.knot_values) > 3 else s.jerk_mps3)
    cols = [t[:, None], s.position_m, s.velocity_mps, s.acceleration_mps2, s.jerk_mps3, s.yaw_rad[:, None]]
    header = list(_BASE_COLUMNS)
    if s.attitude is not None:
        cols.append(to_quaternion(s.attitude))
        header += ["qw", "qx", "qy", "qz"]
    if s.body_rate_radps is not None:
        cols.append(s.body_rate_radps)
        header += ["wx", "wy", "wz"]
    if s.thrust_n is not None:
        cols.append(s.thrust_n[:, None])
        header += ["thrust"]
    has_jerk = not isinstance(traj, SampledTrajectory) or len(traj.knot_values) > 3
    header_line = ",".join(header)
    comment = "" if has_jerk else "# jerk columns are derived, not knot data\n"
    data = np.hstack(cols)
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(comment)
        fh.write(header_line + "\n")
        np.savetxt(fh, data, delimiter=",", fmt="%.17g")


def load_csv(path: str | Path) -> SampledTrajectory:
    """Read a trajectory written by :func:`save_csv` (or any CSV with those columns)."""
    path = Path(path)
    if not path.is_file():
        raise UserInputError(f"trajectory file not found: {path}")
    with open(path, encoding="utf-8") as fh:
        all_lines = fh.readlines()
    comments = [ln for ln in all_lines if ln.startswith("#")]
    lines = [ln for ln in all_lines if not ln.startswith("#") and ln.strip()]
    if len(lines) < 3:
        raise UserInputError(f"trajectory file {path}: needs a header row and at least two rows of samples")
    header = lines[0].strip().split(",")
    missing = [c for c in _BASE_COLUMNS if c not in header]
    if missing and set(missing) - {"jx", "jy", "jz", "yaw"}:
        raise UserInputError(f"trajectory file {path}: missing columns {', '.join(missing)}")
    try:
        data = np.loadtxt(lines[1:], delimiter=",", ndmin=2)
    except ValueError as err:
        raise UserInputError(f"trajectory file {path}: {err}") from None
    if data.shape[1] != len(header):
        raise UserInputError(f"trajectory file {path}: {data.shape[1]} values per row, {len(header)} columns")
    col = {name: data[:, i] for i, name in enumerate(header)}
    vec = lambda *names: np.stack([col[n] for n in names], axis=-1)  # noqa: E731
    jerk = vec("jx", "jy", "jz") if all(c in col for c in ("jx", "jy", "jz")) else None
    has_jerk_knots = not any("derived" in ln for ln in comments)
    try:
        return SampledTrajectory(
            t_s=col["t"],
            position_m=vec("x", "y", "z"),
            velocity_mps=vec("vx", "vy", "vz"),
            acceleration_mps2=vec("ax", "ay", "az"),
            jerk_mps3=jerk if has_jerk_knots else None,
            yaw_rad=col.get("yaw"),
            attitude=from_quaternion(vec("qw", "qx", "qy", "qz")) if "qw" in col else None,
            body_rate_radps=vec("wx", "wy", "wz") if "wx" in col else None,
            thrust_n=col.get("thrust"),
        )
    except ValueError as err:  # e.g. times not increasing
        raise UserInputError(f"trajectory file {path}: {err}") from None
