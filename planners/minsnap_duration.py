"""Duration choice of the ``minsnap`` planner: a lower bound T_lb, then the shortest feasible duration.

:class:`LowerBound` gives T_lb: the time-optimal traversal (toppra) of the min-snap path of a reference
duration under the collective thrust limit, at least :func:`kinematic_lower_bound`.
:class:`DurationSearch` scans upward from T_lb by a constant ratio (or downward where T_lb already
passes), then refines the bracket (largest infeasible, smallest feasible] to a relative width
``tolerance``, evaluating many durations per vectorised pass. The steps are in ``docs/minsnap.md``.

Boundary values: start (4, 3) p, v, a, j at launch; end (3, 3) p, v, a at the perch (SI units).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from perchbench.planners.minsnap_feasibility import SLACK_GUARD
from perchbench.planners.minsnap_qp import MinSnapQP, _Problem
from perchbench.planning import PlanFailed
from perchbench.toppra_path import facet_normals, make_arclength_path, make_outer_thrust_constraint, toppra_modules

PathFunction = Callable[[np.ndarray, int], np.ndarray]
"""``path(u, order)``: d^order p / du^order (K, 3) of a path at normalised times u (K,) in [0, 1]."""


def _norm(x: np.ndarray) -> float:
    return math.sqrt(float(x[0]) ** 2 + float(x[1]) ** 2 + float(x[2]) ** 2)


# ------------------------------------------------------------------------------------ lower bound
@dataclass(frozen=True)
class BoundSettings:
    """Parameters of the lower bound.

    Attributes:
        use_toppra: false: the kinematic bound alone.
        gridpoints: stages of the TOPP-RA discretisation.
        arclength_samples: polyline samples tabulating the arc length.
        path: ``analytic`` (chain rule on the polynomial) or ``spline`` (toppra spline through
            equal-arc-length samples).
        reference_duration_s: duration of the path handed to toppra; 0: from the boundary speeds.
        duration_min_s, duration_max_s: the reference duration is clipped to this interval.
    """

    use_toppra: bool
    gridpoints: int
    arclength_samples: int
    path: str
    reference_duration_s: float
    duration_min_s: float
    duration_max_s: float


def kinematic_lower_bound(start: np.ndarray, end: np.ndarray, accel_max_mps2: float) -> float:
    """No plan with |a| <= a_max is shorter (s): |p_end - p0| <= |v0| T + a_max T^2 / 2 and
    |v_end - v0| <= a_max T."""
    a_max = accel_max_mps2
    dist = _norm(end[0] - start[0])
    v0 = _norm(start[1])
    t_pos = (-v0 + math.sqrt(v0 * v0 + 2 * a_max * dist)) / a_max
    return max(t_pos, _norm(end[1] - start[1]) / a_max)


def reference_duration(start: np.ndarray, end: np.ndarray, settings: BoundSettings) -> float:
    """Duration (s) of the min-snap path handed to toppra: the configured one, or the time to cover
    |p_end - p0| at the mean of the start and end speeds, 2 |p_end - p0| / (|v0| + |v_end|), clipped
    to [duration_min_s, duration_max_s]."""
    if settings.reference_duration_s > 0:
        t_ref = float(settings.reference_duration_s)
    else:
        t_ref = 2.0 * _norm(end[0] - start[0]) / max(_norm(start[1]) + _norm(end[1]), 1e-3)
    return min(max(t_ref, settings.duration_min_s), settings.duration_max_s)


class LowerBound:
    """T_lb of the search under the collective thrust limit ``|m (a - g)| <= collective_max_n``.

    The toppra constraint and algorithm objects are built once here; each bound only swaps the path.
    """

    def __init__(self, settings: BoundSettings, collective_max_n: float, mass_kg: float, gravity_mps2: float,
                 yaw_rad: float = 0.0):
        self.settings = settings
        self.yaw_rad = float(yaw_rad)
        """The facets of the outer thrust polytope turn with the plans' heading, so that the bound of a problem
        turned about z is the same bound."""
        self.accel_max_mps2 = collective_max_n / mass_kg + gravity_mps2
        self._toppra = None
        self._toppra_error = "toppra disabled (use_toppra = false)"
        if settings.use_toppra:
            try:
                self._toppra = self._setup_toppra(collective_max_n, mass_kg, gravity_mps2)
            except Exception as err:  # pragma: no cover - toppra missing or broken
                self._toppra_error = f"toppra unavailable: {type(err).__name__}: {err}"

    def _setup_toppra(self, collective_max_n: float, mass_kg: float, gravity_mps2: float) -> tuple:
        toppra, abstract_path, seidel = toppra_modules()
        logging.getLogger("toppra").setLevel(logging.ERROR)  # its per-call warnings would flood a run
        normals = facet_normals()
        if self.yaw_rad != 0.0:
            c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
            normals = normals @ np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # rows Rz(psi) n_i
        constraint = make_outer_thrust_constraint(toppra, normals, collective_max_n, mass_kg, gravity_mps2)
        grid = np.linspace(0.0, 1.0, self.settings.gridpoints + 1)
        line = toppra.SplineInterpolator([0.0, 1.0], [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
        algo = toppra.algorithm.TOPPRA([constraint], line, gridpoints=grid, solver_wrapper="seidel")
        return toppra, abstract_path, seidel, constraint, grid, algo

    def kinematic(self, start: np.ndarray, end: np.ndarray) -> float:
        return kinematic_lower_bound(start, end, self.accel_max_mps2)

    def toppra_duration(self, path: PathFunction, start: np.ndarray, end: np.ndarray) -> float:
        """Time-optimal traversal (s; toppra, TOPP-RA with the seidel solver) of ``path``,
        re-parameterised by arc length, under the collective thrust limit, from path speed |v0| to
        |v_end|. Raises RuntimeError when toppra gives no parameterisation."""
        toppra, abstract_path, seidel, constraint, grid, algo = self._toppra
        n_table = self.settings.arclength_samples
        arc = make_arclength_path(abstract_path, path, n_table)
        length = arc.length_m
        if not length > 1e-9:
            raise RuntimeError("path of zero length")
        if self.settings.path == "spline":
            sigma = np.linspace(0.0, 1.0, n_table)
            toppra_path = toppra.SplineInterpolator(sigma, path(arc.u_of(sigma), 0))
        else:
            d1 = path(arc.u_of(grid), 1)
            if not np.all(np.sum(d1 * d1, axis=1) > (1e-9 * length) ** 2):
                raise RuntimeError("path has a cusp (zero speed inside)")
            toppra_path = arc
        algo.path = toppra_path
        algo.solver_wrapper = seidel([constraint], toppra_path, grid, solve_lp1d=True)
        _, sd, _ = algo.compute_parameterization(_norm(start[1]) / length, _norm(end[1]) / length)
        if sd is None or not np.all(np.isfinite(sd)):
            raise RuntimeError(f"no parameterisation ({algo.problem_data.return_code})")
        mean_sd = 0.5 * (sd[1:] + sd[:-1])
        if np.any(mean_sd <= 0):
            raise RuntimeError("zero path speed over a stage")
        return float(np.sum(np.diff(grid) / mean_sd))

    def __call__(self, path_at: Callable[[float], PathFunction], start: np.ndarray,
                 end: np.ndarray) -> tuple[float, str, float]:
        """(bound (s), source, reference duration (s)): the toppra time of ``path_at(t_ref)`` (at least
        the kinematic bound), or the kinematic bound alone when toppra is off or fails."""
        t_kin = self.kinematic(start, end)
        t_ref = reference_duration(start, end, self.settings)
        if self._toppra is None:
            return t_kin, f"kinematic ({self._toppra_error})", t_ref
        try:
            t_topp = self.toppra_duration(path_at(t_ref), start, end)
        except Exception as err:  # noqa: BLE001 - toppra failing is no plan failure: fall back
            return t_kin, f"kinematic (toppra failed: {err})", t_ref
        return max(t_topp, t_kin), "toppra", t_ref


# ------------------------------------------------------------------------------------ search
@dataclass(frozen=True)
class SearchSettings:
    """Parameters of the duration search.

    Attributes:
        duration_min_s, duration_max_s: search interval (s).
        growth: ratio between successive durations of the upward scan and the downward steps (> 1).
        batch: durations per pass of the scan.
        tolerance: relative width of the final bracket.
        refine_points: durations per refinement pass.
    """

    duration_min_s: float
    duration_max_s: float
    growth: float
    batch: int
    tolerance: float
    refine_points: int


@dataclass
class SearchStats:
    """Counters of one search: durations evaluated, vectorised passes, durations whose QP is
    infeasible or unsolved, and OSQP's failure messages."""

    candidates: int = 0
    passes: int = 0
    qp_infeasible: int = 0
    osqp_failures: list[str] = field(default_factory=list)


class DurationSearch:
    """The shortest duration whose QP optimum has slack >= :data:`SLACK_GUARD`.

    ``slack(coef (K, n), durations (K,)) -> (K,)`` is the feasibility slack of plans given by their
    normalised coefficients (:meth:`FastFeasibility.slack
    <perchbench.planners.minsnap_feasibility.FastFeasibility.slack>`).
    """

    def __init__(self, qp: MinSnapQP, slack: Callable[[np.ndarray, np.ndarray], np.ndarray],
                 settings: SearchSettings):
        self.qp = qp
        self.slack = slack
        self.settings = settings

    def evaluate(self, prob: _Problem, durations, stats: SearchStats, prefix: bool = False):
        """Slack of the QP optimum at each duration: (durations evaluated (K,), slack (K,)). The closed
        form is used where it meets the wall/floor rows (then it is the QP optimum); the QP solver solves
        the others (slack -inf where the QP is infeasible). ``prefix``: stop at the first duration that
        needs OSQP (evaluating it alone if it is the first), so a scan pass pays no solve beyond need."""
        durations = np.asarray(durations, float)
        coef, inactive = self.qp.closed_form(prob, durations)
        if prefix and not inactive.all():
            keep = max(1, int(np.argmin(inactive)))
            durations, coef, inactive = durations[:keep], coef[:keep], inactive[:keep]
        qp_ok = np.ones(len(durations), bool)
        for i in np.flatnonzero(~inactive):
            try:
                x, _, _ = self.qp.solve(prob, float(durations[i]))
            except PlanFailed as err:  # not converged: this duration is no candidate
                stats.osqp_failures.append(str(err))
                x = None
            if x is None:
                qp_ok[i] = False
            else:
                coef[i] = x
        slack = np.full(len(durations), -np.inf)
        if qp_ok.any():
            slack[qp_ok] = self.slack(coef[qp_ok], durations[qp_ok])
        stats.candidates += len(durations)
        stats.passes += 1
        stats.qp_infeasible += int(np.count_nonzero(~qp_ok))
        return durations, slack

    def search(self, prob: _Problem, t_lb: float, stats: SearchStats):
        """Search from the bound ``t_lb`` (s): (smallest feasible duration, largest infeasible one or
        None where the search hit duration_min_s), or (None, start of the scan) where nothing up to
        duration_max_s is feasible."""
        c = self.settings
        t_min, t_max = c.duration_min_s, c.duration_max_s
        growth, batch = c.growth, c.batch
        tol = min(c.tolerance, growth - 1)
        guard = SLACK_GUARD

        def pairs(ts, ss):
            return [(float(t), float(s)) for t, s in zip(ts, ss)]

        t0 = min(max(t_lb, t_min), t_max)
        lo = hi = None  # (duration, slack): slack < guard at lo, >= guard at hi
        # 1. upward scan from the bound: t0 growth^k, then t_max; `batch` durations per pass
        n_up = int(math.floor(math.log(t_max / t0) / math.log(growth) + 1e-9)) + 1
        ups = t0 * growth ** np.arange(n_up)
        if ups[-1] < t_max * (1 - 1e-9):
            ups = np.append(ups, t_max)
        i = 0
        prev = None
        while i < len(ups):
            ts, ss = self.evaluate(prob, ups[i:i + batch], stats, prefix=True)
            i += len(ts)
            good = np.flatnonzero(ss >= guard)
            if len(good):
                j = int(good[0])
                hi = (float(ts[j]), float(ss[j]))
                lo = pairs(ts, ss)[j - 1] if j > 0 else prev
                break
            prev = (float(ts[-1]), float(ss[-1]))
        if hi is None:
            return None, t0
        # 2. the bound itself passed: step downward until a duration fails (or duration_min_s)
        while lo is None and hi[0] > t_min * (1 + 1e-9):
            downs = hi[0] / growth ** np.arange(1, batch + 1)
            downs = downs[downs > t_min * (1 + 1e-9)]
            if len(downs) < batch:
                downs = np.append(downs, t_min)
            ts, ss = self.evaluate(prob, downs, stats)
            bad = np.flatnonzero(ss < guard)
            if len(bad) == 0:
                hi = (float(ts[-1]), float(ss[-1]))
                continue
            j = int(bad[0])
            lo = (float(ts[j]), float(ss[j]))
            if j > 0:
                hi = (float(ts[j - 1]), float(ss[j - 1]))
        # 3. refine (lo, hi] to a ratio <= 1 + tol: predict the root of the slack by regula falsi in
        #    log T, evaluate `refine_points` durations spaced by the ratio 1 + tol/1.05 around it and
        #    keep the first change of sign along (lo, points..., hi)
        step = 1.0 + tol / 1.05
        m = c.refine_points
        passes = 0
        while lo is not None and hi[0] / lo[0] > 1 + tol:
            passes += 1
            x_lo, x_hi = math.log(lo[0]), math.log(hi[0])
            if np.isfinite(lo[1]) and passes <= 3:
                x = x_lo + (x_hi - x_lo) * (guard - lo[1]) / (hi[1] - lo[1])
            else:  # no usable slack (QP infeasible) or slow progress: geometric bisection
                x = 0.5 * (x_lo + x_hi)
            pts = math.exp(x) * step ** (np.arange(m) - 0.5 * (m - 1))
            pts = pts[(pts > lo[0] * (1 + 1e-9)) & (pts < hi[0] * (1 - 1e-9))]
            if len(pts) == 0:
                pts = np.array([math.exp(0.5 * (x_lo + x_hi))])
            ts, ss = self.evaluate(prob, pts, stats)
            seq = [lo] + pairs(ts, ss) + [hi]
            k = next(k for k, (_, s) in enumerate(seq) if s >= guard)
            lo, hi = seq[k - 1], seq[k]
        return hi[0], (None if lo is None else lo[0])
