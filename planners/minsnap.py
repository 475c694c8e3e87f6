"""Minimum-snap perching planner (``minsnap``).

Per axis a piecewise polynomial of degree 7 (one segment by default) from the launch state to the
perch, minimising the integral of |snap|^2, solved as a QP with OSQP; the duration is the shortest one
whose plan passes :func:`perchbench.feasibility.check_feasibility` with the configured margin, searched
upward from a toppra time-optimal lower bound. The math and the search are in ``docs/minsnap.md``.

QP in normalised time. Segment ``s`` lasts ``h_s = w_s T`` (fractions ``w_s`` summing to 1) and is
written in ``v = (t - t_s) / h_s`` in [0, 1]: ``p_s(v) = sum_k c[s, axis, k] v^k``. Then
``d^k p/dt^k = (w_s T)^-k d^k p/dv^k`` and

* cost: ``int |snap|^2 dt = T^-7 sum_s w_s^-7 c_s^T Q c_s`` with ``Q_ij = i!/(i-4)! j!/(j-4)! / (i+j-7)``;
* boundary rows: ``w^-k d^k p/dv^k = T^k d^k p/dt^k`` (the right-hand side is the only place T enters);
* continuity rows (C^6): ``w_s^-k p_s^(k)(1) - w_(s+1)^-k p_(s+1)^(k)(0) = 0``, k = 0..6;
* inequality rows: ``x(v_i) <= x_wall`` and ``z(v_i) >= floor_z + clearance`` at sample times.

So P and A do not depend on T: the OSQP problem is built once in :meth:`MinSnapPlanner.setup` and every
solve only updates ``l`` and ``u`` (and warm-starts). The equality-constrained optimum is linear in the
right-hand side, ``c = M b(T)``, M from the KKT system ``[[P, A^T], [A, 0]]`` (solved once, by the
null-space method); whenever it also satisfies the inequality rows it *is* the QP optimum, which the
duration search uses to evaluate many durations in one vectorised pass (OSQP solves the durations where
it does not). The returned plan is always OSQP's solution at the chosen duration.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import osqp
import scipy.sparse as sp

from perchbench.errors import UserInputError
from perchbench.launches import Launch, Target
from perchbench.planning import PlanFailed, Planner
from perchbench.toppra_path import facet_normals, make_arclength_path, make_outer_thrust_constraint, toppra_modules
from perchbench.trajectory import PiecewisePolynomialTrajectory
from perchbench.vehicle import Vehicle

DEGREE = 7
N_COEFFS = DEGREE + 1
START_ORDERS = 4  # p, v, a, j fixed at launch
END_ORDERS = 3  # p, v, a fixed at the perch (jerk free unless terminal_jerk_zero)
CONTINUITY_ORDERS = 7  # derivatives 0..6 continuous at interior knots (C^6)
_OSQP_INF = 1e30


# ------------------------------------------------------------------------------------ polynomials
def derivative_factors(order: int, n: int = N_COEFFS) -> np.ndarray:
    """``k! / (k - order)!`` for k = 0..n-1 (zero where k < order)."""
    return np.array([math.perm(k, order) if k >= order else 0 for k in range(n)], dtype=float)


def derivative_row(v: float, order: int, n: int = N_COEFFS) -> np.ndarray:
    """Row r with ``r @ c = d^order/dv^order sum_k c_k v^k`` at ``v``."""
    powers = np.arange(n) - order
    with np.errstate(divide="ignore", invalid="ignore"):
        vals = np.where(powers >= 0, float(v) ** np.maximum(powers, 0), 0.0)
    return derivative_factors(order, n) * vals


def snap_cost_matrix(n: int = N_COEFFS) -> np.ndarray:
    """Q with ``c^T Q c = int_0^1 (d^4/dv^4 sum_k c_k v^k)^2 dv``."""
    f = derivative_factors(4, n)
    q = np.zeros((n, n))
    for i in range(4, n):
        for j in range(4, n):
            q[i, j] = f[i] * f[j] / (i + j - 7)
    return q


def snap_cost(coeffs_s: np.ndarray, breaks_s: np.ndarray) -> float:
    """Closed-form ``int_0^T |snap(t)|^2 dt`` of a piecewise polynomial in seconds.

    ``coeffs_s``: (S, 3, 8) coefficients in local seconds (as in
    :class:`~perchbench.trajectory.PiecewisePolynomialTrajectory`), ``breaks_s``: (S + 1,).
    """
    coeffs_s = np.asarray(coeffs_s, float)
    n = coeffs_s.shape[-1]
    f = derivative_factors(4, n)
    total = 0.0
    for s, h in enumerate(np.diff(breaks_s)):
        for i in range(4, n):
            for j in range(4, n):
                e = i + j - 7
                total += float(np.sum(coeffs_s[s, :, i] * coeffs_s[s, :, j])) * f[i] * f[j] * h ** e / e
    return total


# ------------------------------------------------------------------------------------ plan record
@dataclass(frozen=True)
class PlanInfo:
    """How the last plan was made (``MinSnapPlanner.last_info``).

    Attributes:
        duration_s: chosen duration T.
        lower_bound_s: start of the search; lower_bound_source: ``toppra`` or ``kinematic (...)``.
        reference_duration_s: duration of the min-snap path handed to toppra.
        bracket_s: (largest infeasible, smallest feasible) duration found, or None where the search
            hit ``duration_min_s``.
        candidates: durations evaluated; passes: vectorised feasibility passes.
        osqp_status, osqp_iterations: of the final solve.
        inequalities_active: the final solution differs from the equality-constrained closed form.
    """

    duration_s: float
    lower_bound_s: float
    lower_bound_source: str
    reference_duration_s: float
    bracket_s: tuple[float, float] | None
    candidates: int
    passes: int
    osqp_status: str
    osqp_iterations: int
    inequalities_active: bool


@dataclass
class _Problem:
    """Per-launch QP data as polynomials in T: ``X(T) = sum_k T^k X_pow[k]`` (rows k = 0..3).

    ``coef_pow`` (4, n): closed-form (KKT) coefficients; ``dual_pow`` (4, m_eq): their multipliers;
    ``rhs_pow`` (4, m_eq): the equality right-hand side b(T); ``ineq_pow`` (4, m_in): the inequality
    rows applied to the closed-form coefficients.
    """

    coef_pow: np.ndarray
    dual_pow: np.ndarray
    rhs_pow: np.ndarray
    ineq_pow: np.ndarray


def _powers(durations) -> np.ndarray:
    """(K, 4): 1, T, T^2, T^3 for each duration."""
    t = np.asarray(durations, float).ravel()
    out = np.empty((len(t), 4))
    out[:, 0] = 1.0
    out[:, 1] = t
    np.multiply(t, t, out=out[:, 2])
    np.multiply(out[:, 2], t, out=out[:, 3])
    return out


# ------------------------------------------------------------------------------------ planner
class MinSnapPlanner(Planner):
    """Minimum-snap planner; parameters and defaults in ``minsnap.toml``, method in ``docs/minsnap.md``.

    After :meth:`plan`, ``last_info`` (:class:`PlanInfo`) says how the duration was chosen.
    """

    name = "minsnap"
    config_file = Path(__file__).with_suffix(".toml")

    def __init__(self, vehicle: Vehicle, target: Target, config: dict | None = None):
        super().__init__(vehicle, target, config)
        cap = float(self.config["body_rate_max_radps"])
        if cap <= 0:
            raise UserInputError(f"planner 'minsnap': parameter 'body_rate_max_radps' must be > 0, got {cap:g}")
        if cap < vehicle.body_rate_max_radps:
            # plans are checked against the tighter of the vehicle's limit and this cap
            self.vehicle = dataclasses.replace(vehicle, body_rate_max_radps=cap)
        self._read_config()
        self._ready = False
        self.last_info: PlanInfo | None = None

    # ---------------------------------------------------------------- configuration
    def _read_config(self) -> None:
        c = self.config
        where = f"planner '{self.name or 'minsnap'}'"

        def bad(key, rule):
            raise UserInputError(f"{where}: parameter '{key}' must be {rule}, got {c[key]!r}")

        for key in ("normal_speed_mps", "duration_min_s", "duration_max_s", "feasibility_dt_s",
                    "duration_tolerance", "osqp_eps_abs", "osqp_eps_rel"):
            if not c[key] > 0:
                bad(key, "> 0")
        for key in ("horizontal_decel_mps2", "floor_clearance_m", "toppra_reference_duration_s"):
            if c[key] < 0:
                bad(key, ">= 0")
        for key in ("segments", "search_batch", "refine_points", "constraint_samples_per_segment",
                    "osqp_max_iter", "osqp_check_termination"):
            if c[key] < 1:
                bad(key, ">= 1")
        if c["duration_max_s"] <= c["duration_min_s"]:
            bad("duration_max_s", f"> duration_min_s = {c['duration_min_s']}")
        if not 0 <= c["feasibility_margin"] < 0.5:
            bad("feasibility_margin", "in [0, 0.5)")
        if not c["search_growth"] > 1:
            bad("search_growth", "> 1")
        if c["toppra_gridpoints"] < 2:
            bad("toppra_gridpoints", ">= 2")
        if c["toppra_arclength_samples"] < 4:
            bad("toppra_arclength_samples", ">= 4")
        if c["toppra_path"] not in ("analytic", "spline"):
            bad("toppra_path", "'analytic' or 'spline'")
        segments = int(c["segments"])
        fractions = c["segment_fractions"]
        if len(fractions) == 0:
            w = np.full(segments, 1.0 / segments)
        else:
            try:
                w = np.array([float(f) for f in fractions])
            except (TypeError, ValueError):
                bad("segment_fractions", "a list of numbers")
            if len(w) != segments or np.any(~np.isfinite(w)) or np.any(w <= 0):
                bad("segment_fractions", f"{segments} positive numbers (one per segment) or empty")
            w = w / w.sum()
        self.segments = segments
        self.fractions = w
        knots = np.concatenate([[0.0], np.cumsum(w)])
        knots[-1] = 1.0
        self.knots = knots  # normalised segment boundaries

    # ---------------------------------------------------------------- set-up (once)
    def setup(self) -> None:
        """Build the QP (P, A, bounds), its KKT map, the OSQP problem and the toppra objects; once."""
        c = self.config
        S, n1 = self.segments, N_COEFFS
        n = S * 3 * n1
        w = self.fractions

        def col(s, axis):
            return (s * 3 + axis) * n1

        # cost: sum_s w_s^-7 c^T Q c (times T^-7, irrelevant), scaled to max entry 1
        q = snap_cost_matrix()
        p = np.zeros((n, n))
        for s in range(S):
            for a in range(3):
                i = col(s, a)
                p[i:i + n1, i:i + n1] = q * w[s] ** -7
        self.cost_scale = float(np.max(np.abs(p)))
        p /= self.cost_scale
        # equality rows; src: index of the boundary value in z = [start (4 x 3), end (3 x 3)] (-1: 0)
        rows, orders, src = [], [], []
        for a in range(3):
            for k in range(START_ORDERS):
                r = np.zeros(n)
                r[col(0, a):col(0, a) + n1] = derivative_row(0.0, k) * w[0] ** -k
                rows.append(r), orders.append(k), src.append(3 * k + a)
            for k in range(END_ORDERS + (1 if c["terminal_jerk_zero"] else 0)):
                r = np.zeros(n)
                r[col(S - 1, a):col(S - 1, a) + n1] = derivative_row(1.0, k) * w[S - 1] ** -k
                rows.append(r), orders.append(k), src.append(3 * START_ORDERS + 3 * k + a if k < END_ORDERS else -1)
            for s in range(S - 1):
                for k in range(CONTINUITY_ORDERS):
                    r = np.zeros(n)
                    r[col(s, a):col(s, a) + n1] = derivative_row(1.0, k) * w[s] ** -k
                    r[col(s + 1, a):col(s + 1, a) + n1] = -derivative_row(0.0, k) * w[s + 1] ** -k
                    rows.append(r), orders.append(0), src.append(-1)
        a_eq = np.array(rows)
        m_eq = len(rows)
        if m_eq > n:
            raise UserInputError(f"planner 'minsnap': {m_eq} equality rows for {n} coefficients; use more segments")
        row_scale = np.linalg.norm(a_eq, axis=1)  # unit rows: better conditioned for OSQP and the KKT map
        a_eq /= row_scale[:, None]
        # inequality rows at interior sample times (normalised), end excluded
        ns = int(c["constraint_samples_per_segment"])
        g_rows, g_lo, g_hi = [], [], []
        for u in np.arange(1, ns * S) / (ns * S):
            s = min(int(np.searchsorted(self.knots, u, side="right")) - 1, S - 1)
            v = (u - self.knots[s]) / w[s]
            if c["wall_constraint"]:
                r = np.zeros(n)
                r[col(s, 0):col(s, 0) + n1] = derivative_row(v, 0)
                g_rows.append(r), g_lo.append(-_OSQP_INF), g_hi.append(float(self.target.point_m[0]))
            if c["floor_constraint"]:
                r = np.zeros(n)
                r[col(s, 2):col(s, 2) + n1] = derivative_row(v, 0)
                g_rows.append(r), g_lo.append(self.target.floor_z_m + c["floor_clearance_m"]), g_hi.append(_OSQP_INF)
        g = np.array(g_rows).reshape(-1, n)
        self.P, self.A_eq, self.G = p, a_eq, g
        self.g_lo, self.g_hi = np.array(g_lo, float), np.array(g_hi, float)
        self._m_eq, self._n = m_eq, n
        # KKT map of the equality-constrained problem ([[P, A^T], [A, 0]] [c; y] = [0; b]), solved by the
        # null-space method (well conditioned where the bordered matrix is not): with A^+ and a basis N
        # of null(A) from the SVD, c = (A^+ - N (N^T P N)^-1 N^T P A^+) b and y = -(A^+)^T P c
        _, sing, vt = np.linalg.svd(a_eq)
        if sing.min() < 1e-10 * sing.max():
            raise UserInputError("planner 'minsnap': the boundary and continuity rows are degenerate")
        a_pinv = np.linalg.pinv(a_eq)
        null = vt[m_eq:].T
        coef_map = a_pinv
        if null.shape[1]:
            coef_map = a_pinv - null @ np.linalg.solve(null.T @ p @ null, null.T @ p @ a_pinv)
        dual_map = -(a_pinv.T @ p @ coef_map)
        n_z = 3 * (START_ORDERS + END_ORDERS)
        pick = np.zeros((4, m_eq, n_z))  # b(T) = sum_k T^k pick[k] @ z
        for r, (k, i) in enumerate(zip(orders, src)):
            if i >= 0:
                pick[k, r, i] = 1.0 / row_scale[r]
        x = np.vstack([coef_map, dual_map])
        coef_w = np.einsum("nr,krz->knz", x[:n], pick)
        blocks = [coef_w, np.einsum("mr,krz->kmz", x[n:], pick), pick, np.einsum("gn,knz->kgz", g, coef_w)]
        self._sizes = [n, m_eq, m_eq, len(g)]
        self._z_map = np.concatenate(blocks, axis=1).reshape(-1, n_z)  # (4 * sum(sizes), 21)
        # OSQP, built once; each solve updates l, u (and warm-starts x, y)
        a_full = np.vstack([a_eq, g]) if len(g) else a_eq
        self._l = np.concatenate([np.zeros(m_eq), self.g_lo])
        self._u = np.concatenate([np.zeros(m_eq), self.g_hi])
        self._osqp = osqp.OSQP()
        self._osqp.setup(
            sp.triu(sp.csc_matrix(p), format="csc"), np.zeros(n), sp.csc_matrix(a_full), self._l, self._u,
            eps_abs=float(c["osqp_eps_abs"]), eps_rel=float(c["osqp_eps_rel"]), max_iter=int(c["osqp_max_iter"]),
            polishing=bool(c["osqp_polish"]), check_termination=int(c["osqp_check_termination"]), verbose=False,
        )
        self._status_solved = int(osqp.SolverStatus.OSQP_SOLVED)
        self._status_infeasible = {int(osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE),
                                   int(osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE)}
        # the limits of the feasibility check
        v = self.vehicle
        m = float(c["feasibility_margin"])
        span = v.thrust_max_n - v.thrust_min_n
        self._span = span
        self._motor_lo = v.thrust_min_n + m * span
        self._motor_hi = v.thrust_max_n - m * span
        self._rate_max = (1 - m) * v.body_rate_max_radps
        self._inv_alloc = v.inverse_allocation_matrix
        inertia = np.asarray(v.inertia_kgm2, float)
        self._inertia = inertia
        diagonal = np.count_nonzero(inertia - np.diag(np.diag(inertia))) == 0
        self._inertia_diag = np.diag(inertia).copy() if diagonal else None
        # _shift[k] (8, 8): c @ _shift[k] are the coefficients (in v) of the k-th derivative
        self._shift = []
        for k in range(5):
            m_k = np.zeros((N_COEFFS, N_COEFFS))
            for j in range(k, N_COEFFS):
                m_k[j, j - k] = math.perm(j, k)
            self._shift.append(m_k)
        self._shift_ajs = np.stack([self._shift[k] for k in (2, 3, 4)], axis=1)  # (8, 3, 8)
        self._arange_cache = np.arange(1024, dtype=float)
        # toppra: one constraint and one algorithm object, reused (only the path changes)
        self._toppra = None
        self._toppra_error = "toppra disabled (use_toppra = false)"
        if c["use_toppra"]:
            try:
                self._setup_toppra()
            except Exception as err:  # pragma: no cover - toppra missing or broken
                self._toppra_error = f"toppra unavailable: {type(err).__name__}: {err}"
        self._ready = True

    def _setup_toppra(self) -> None:
        toppra, abstract_path, seidel = toppra_modules()
        logging.getLogger("toppra").setLevel(logging.ERROR)  # its per-call warnings would flood a run
        v = self.vehicle
        constraint = make_outer_thrust_constraint(toppra, facet_normals(), 4 * self._motor_hi, v.mass_kg,
                                                  v.gravity_mps2)
        grid = np.linspace(0.0, 1.0, int(self.config["toppra_gridpoints"]) + 1)
        line = toppra.SplineInterpolator([0.0, 1.0], [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
        algo = toppra.algorithm.TOPPRA([constraint], line, gridpoints=grid, solver_wrapper="seidel")
        self._toppra = (toppra, abstract_path, seidel, constraint, grid, algo)

    # ---------------------------------------------------------------- boundary conditions
    def boundary_conditions(self, launch: Launch) -> tuple[np.ndarray, np.ndarray]:
        """Start (4, 3): p, v, a, j at launch; end (3, 3): p, v, a at the perch (SI units).

        a0 = g R e3 - g z (hover thrust along the launch thrust axis); j0 = g R (Omega x e3) (steady
        thrust, the launch body rates turning the thrust axis: zero for the paper's launches).
        End: the perch point, (v_n, 0, 0), (-a_h, 0, -g).
        """
        g = self.vehicle.gravity_mps2
        r = np.asarray(launch.rotation, float)
        w = np.asarray(launch.body_rate_radps, float)
        start = np.empty((START_ORDERS, 3))
        start[0] = launch.position_m
        start[1] = launch.velocity_mps
        start[2] = g * r[:, 2]
        start[2, 2] -= g
        start[3] = g * (r[:, 0] * w[1] - r[:, 1] * w[0])  # g R (Omega x e3), Omega x e3 = (w_y, -w_x, 0)
        end = np.empty((END_ORDERS, 3))
        end[0] = self.target.point_m
        end[1] = (self.config["normal_speed_mps"], 0.0, 0.0)
        end[2] = (-self.config["horizontal_decel_mps2"], 0.0, -g)
        return start, end

    def _problem(self, start: np.ndarray, end: np.ndarray) -> _Problem:
        z = np.concatenate([start.ravel(), end.ravel()])
        out = (self._z_map @ z).reshape(4, -1)
        n, m_eq, _, _ = self._sizes
        return _Problem(coef_pow=out[:, :n], dual_pow=out[:, n:n + m_eq], rhs_pow=out[:, n + m_eq:n + 2 * m_eq],
                        ineq_pow=out[:, n + 2 * m_eq:])

    # ---------------------------------------------------------------- QP solves
    def _closed_form(self, prob: _Problem, durations) -> tuple[np.ndarray, np.ndarray]:
        """Equality-constrained optimum (K, n) and whether it meets every inequality row (K,)."""
        pw = _powers(durations)
        coef = pw @ prob.coef_pow
        if prob.ineq_pow.shape[1]:
            gc = pw @ prob.ineq_pow
            inactive = np.all((gc >= self.g_lo) & (gc <= self.g_hi), axis=1)
        else:
            inactive = np.ones(len(pw), bool)
        return coef, inactive

    def _osqp_solve(self, prob: _Problem, duration: float, warm: np.ndarray | None):
        """OSQP at ``duration``: (coefficients (n,) or None when the QP is infeasible, OSQP result).

        ``warm``: closed-form coefficients to start from (with their KKT multipliers), or None to
        start from OSQP's previous solution."""
        pw = np.array([1.0, duration, duration * duration, duration ** 3])
        m_eq = self._m_eq
        b = pw @ prob.rhs_pow
        l, u = self._l.copy(), self._u.copy()
        l[:m_eq] = b
        u[:m_eq] = b
        self._osqp.update(l=l, u=u)
        if warm is not None:
            y = np.zeros(len(l))
            y[:m_eq] = pw @ prob.dual_pow
            self._osqp.warm_start(x=warm, y=y)
        res = self._osqp.solve(raise_error=False)
        status = int(res.info.status_val)
        if status in self._status_infeasible:
            return None, res
        if status != self._status_solved:
            raise PlanFailed(f"OSQP status '{res.info.status}' at duration {duration:.4g} s")
        x = np.array(res.x, float)
        if np.abs(self.A_eq @ x - b).max() > 1e-6 * max(1.0, np.abs(b).max()):
            raise PlanFailed(f"OSQP solution misses the boundary conditions at duration {duration:.4g} s")
        return x, res

    def solve_for_duration(self, launch: Launch, duration_s: float, warm_start: bool | None = None):
        """The min-snap plan of a given duration, solved by OSQP (no search, no feasibility check).

        Raises PlanFailed when the wall/floor rows make the QP infeasible."""
        if not self._ready:
            self.setup()
        prob = self._problem(*self.boundary_conditions(launch))
        warm = self.config["osqp_warm_start"] if warm_start is None else warm_start
        closed, _ = self._closed_form(prob, [duration_s])
        x, res = self._osqp_solve(prob, float(duration_s), closed[0] if warm else None)
        if x is None:
            raise PlanFailed(f"QP infeasible at duration {duration_s:.4g} s (wall/floor constraints)")
        self.last_osqp = res
        return self._trajectory(x, float(duration_s))

    # ---------------------------------------------------------------- trajectories
    def _breaks(self, duration: float) -> np.ndarray:
        b = duration * self.knots
        b[-1] = duration
        return b

    def _trajectory(self, coef: np.ndarray, duration: float) -> PiecewisePolynomialTrajectory:
        """Normalised coefficients -> a trajectory in seconds: c_k / h_s^k."""
        c = coef.reshape(self.segments, 3, N_COEFFS)
        h = self.fractions * duration
        return PiecewisePolynomialTrajectory(self._breaks(duration), c / h[:, None, None] ** np.arange(N_COEFFS))

    def _evaluate_normalised(self, coef: np.ndarray, u: np.ndarray, order: int) -> np.ndarray:
        """d^order p / du^order (K, 3) of one coefficient vector at normalised times u (K,)."""
        c = coef.reshape(self.segments, 3, N_COEFFS)
        u = np.asarray(u, float)
        if self.segments == 1:
            return _vander(u) @ (c[0] @ self._shift[order]).T
        out = np.empty((len(u), 3))
        seg = np.clip(np.searchsorted(self.knots, u, side="right") - 1, 0, self.segments - 1)
        for s in range(self.segments):
            rows = seg == s
            w = self.fractions[s]
            out[rows] = _vander((u[rows] - self.knots[s]) / w) @ (c[s] @ self._shift[order]).T / w ** order
        return out

    # ---------------------------------------------------------------- feasibility (vectorised)
    def _slack(self, coef: np.ndarray, durations) -> np.ndarray:
        """Feasibility slack of each plan (K coefficient vectors, K durations): the plan passes
        ``check_feasibility(plan, vehicle, margin, feasibility_dt_s)`` when it is >= 0 (-inf for
        non-finite inputs).

        The same test as :func:`perchbench.feasibility.check_feasibility`: the same sample times
        ``linspace(0, T, max(3, ceil(T / dt) + 1))``, the same limits, the flatness map of
        :mod:`perchbench.flatness` in closed form for yaw 0 (:meth:`_rates`), vectorised over plans.
        The slack is the smallest margin left, each limit's normalised by its range, over samples:
        ``min((T_i - lo) / span, (hi - T_i) / span, (T - 4 lo) / (4 span), (4 hi - T) / (4 span),
        (rate_limit - |Omega|) / body_rate_max)``.
        """
        durations = np.asarray(durations, float)
        k_count = len(durations)
        dt = float(self.config["feasibility_dt_s"])
        counts = [max(3, int(math.ceil(T / dt)) + 1) for T in durations.tolist()]
        ends = np.cumsum(counts)
        offsets = ends - counts
        total = int(ends[-1])
        u = np.concatenate([self._arange(n) * (1.0 / (n - 1)) for n in counts])
        u[ends - 1] = 1.0
        c = coef.reshape(k_count, self.segments, 3, N_COEFFS)
        if self.segments == 1:
            v = u
            blocks = [(k, 0, int(offsets[k]), int(ends[k])) for k in range(k_count)]
        else:
            seg = np.clip(np.searchsorted(self.knots, u, side="right") - 1, 0, self.segments - 1)
            v = (u - self.knots[seg]) / self.fractions[seg]
            blocks = []
            for k in range(k_count):
                o, e = int(offsets[k]), int(ends[k])
                cuts = o + np.searchsorted(seg[o:e], np.arange(self.segments + 1))
                blocks += [(k, s, int(cuts[s]), int(cuts[s + 1])) for s in range(self.segments)
                           if cuts[s + 1] > cuts[s]]
        vt = np.empty((N_COEFFS, total))  # Vandermonde rows v^0..v^7
        vt[0] = 1.0
        vt[1] = v
        for k in range(2, N_COEFFS):
            np.multiply(vt[k - 1], v, out=vt[k])
        # (9, 8) per plan and segment: rows f = a - g (3), jerk (3), snap (3) in seconds
        h = self.fractions[None, :] * durations[:, None]
        dmat = np.einsum("ksaj,jor->ksoar", c, self._shift_ajs)
        dmat /= h[:, :, None, None, None] ** _ORDERS_AJS
        dmat = dmat.reshape(k_count, self.segments, 9, N_COEFFS)
        dmat[:, :, 2, 0] += self.vehicle.gravity_mps2
        rows = np.empty((9, total))
        for k, s, o, e in blocks:
            np.matmul(dmat[k, s], vt[:, o:e], out=rows[:, o:e])
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            f_norm, w, w_dot = self._rates(rows[0:3], rows[3:6], rows[6:9])
            wrench = np.empty((4, total))  # tau = J dOmega/dt + Omega x J Omega, and T
            if self._inertia_diag is not None:
                jx, jy, jz = self._inertia_diag
                wrench[0] = jx * w_dot[0] + (jz - jy) * w[1] * w[2]
                wrench[1] = jy * w_dot[1] + (jx - jz) * w[2] * w[0]
                wrench[2] = jz * w_dot[2] + (jy - jx) * w[0] * w[1]
            else:
                wrench[:3] = self._inertia @ w_dot + _cross(w, self._inertia @ w)
            np.multiply(f_norm, self.vehicle.mass_kg, out=wrench[3])
            motors = self._inv_alloc @ wrench
            margins = np.empty((5, total))  # in N of motor thrust
            np.subtract(motors.min(axis=0), self._motor_lo, out=margins[0])
            np.subtract(self._motor_hi, motors.max(axis=0), out=margins[1])
            np.multiply(wrench[3] - 4 * self._motor_lo, 0.25, out=margins[2])
            np.multiply(4 * self._motor_hi - wrench[3], 0.25, out=margins[3])
            rate = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
            np.multiply(self._rate_max - rate, self._span / self.vehicle.body_rate_max_radps, out=margins[4])
            slack = margins.min(axis=0) / self._span
        slack[~np.isfinite(slack)] = -np.inf
        return np.minimum.reduceat(slack, offsets)

    def _arange(self, n: int) -> np.ndarray:
        if n > len(self._arange_cache):
            self._arange_cache = np.arange(2 * n, dtype=float)
        return self._arange_cache[:n]

    @staticmethod
    def _rates(f: np.ndarray, j: np.ndarray, s: np.ndarray):
        """|f| (M,), body rates Omega and dOmega/dt (3, M) from the specific thrust f = a - g, the
        jerk j and the snap s ((3, M) each), for yaw 0 and zero yaw rate.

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

    # ---------------------------------------------------------------- lower bound
    def kinematic_lower_bound(self, start: np.ndarray, end: np.ndarray) -> float:
        """No plan within the collective thrust limit is shorter: with |a| <= a_max = 4 T_hi / m + g,
        |p_end - p0| <= |v0| T + a_max T^2 / 2 and |v_end - v0| <= a_max T."""
        a_max = 4 * self._motor_hi / self.vehicle.mass_kg + self.vehicle.gravity_mps2
        dist = _norm(end[0] - start[0])
        v0 = _norm(start[1])
        t_pos = (-v0 + math.sqrt(v0 * v0 + 2 * a_max * dist)) / a_max
        return max(t_pos, _norm(end[1] - start[1]) / a_max)

    def reference_duration(self, start: np.ndarray, end: np.ndarray) -> float:
        """Duration of the min-snap path handed to toppra: the configured one, or the time to cover
        |p_end - p0| at the mean of the start and end speeds, 2 |p_end - p0| / (|v0| + |v_end|)."""
        c = self.config
        if c["toppra_reference_duration_s"] > 0:
            t_ref = float(c["toppra_reference_duration_s"])
        else:
            t_ref = 2.0 * _norm(end[0] - start[0]) / max(_norm(start[1]) + _norm(end[1]), 1e-3)
        return min(max(t_ref, float(c["duration_min_s"])), float(c["duration_max_s"]))

    def toppra_duration(self, prob: _Problem, start: np.ndarray, end: np.ndarray, t_ref: float) -> float:
        """Time-optimal traversal (toppra, TOPP-RA with the seidel solver) of the min-snap path of
        duration ``t_ref``, re-parameterised by arc length, under the collective thrust limit, from
        path speed |v0| to |v_end|. Raises RuntimeError when toppra gives no parameterisation."""
        toppra, abstract_path, seidel, constraint, grid, algo = self._toppra
        coef = self._closed_form(prob, [t_ref])[0][0]

        def evaluate(u, order):
            return self._evaluate_normalised(coef, u, order)

        n_table = int(self.config["toppra_arclength_samples"])
        arc = make_arclength_path(abstract_path, evaluate, n_table)
        length = arc.length_m
        if not length > 1e-9:
            raise RuntimeError("path of zero length")
        if self.config["toppra_path"] == "spline":
            sigma = np.linspace(0.0, 1.0, n_table)
            path = toppra.SplineInterpolator(sigma, evaluate(arc.u_of(sigma), 0))
        else:
            d1 = evaluate(arc.u_of(grid), 1)
            if not np.all(np.sum(d1 * d1, axis=1) > (1e-9 * length) ** 2):
                raise RuntimeError("path has a cusp (zero speed inside)")
            path = arc
        algo.path = path
        algo.solver_wrapper = seidel([constraint], path, grid, solve_lp1d=True)
        _, sd, _ = algo.compute_parameterization(_norm(start[1]) / length, _norm(end[1]) / length)
        if sd is None or not np.all(np.isfinite(sd)):
            raise RuntimeError(f"no parameterisation ({algo.problem_data.return_code})")
        mean_sd = 0.5 * (sd[1:] + sd[:-1])
        if np.any(mean_sd <= 0):
            raise RuntimeError("zero path speed over a stage")
        return float(np.sum(np.diff(grid) / mean_sd))

    def lower_bound(self, prob: _Problem, start: np.ndarray, end: np.ndarray) -> tuple[float, str, float]:
        """(bound, source, reference duration): the toppra time (at least the kinematic bound), or the
        kinematic bound alone when toppra is off or fails."""
        t_kin = self.kinematic_lower_bound(start, end)
        t_ref = self.reference_duration(start, end)
        if self._toppra is None:
            return t_kin, f"kinematic ({self._toppra_error})", t_ref
        try:
            t_topp = self.toppra_duration(prob, start, end, t_ref)
        except Exception as err:  # noqa: BLE001 - toppra failing is no plan failure: fall back
            return t_kin, f"kinematic (toppra failed: {err})", t_ref
        return max(t_topp, t_kin), "toppra", t_ref

    # ---------------------------------------------------------------- plan
    def _check_endpoints(self, start: np.ndarray, end: np.ndarray) -> None:
        """Fail fast where no duration can work: the thrust at launch or at the perch outside the
        collective limits, a launch or perch below the floor clearance, a launch not before the wall."""
        m, g = self.vehicle.mass_kg, self.vehicle.gravity_mps2
        lo, hi = 4 * self._motor_lo, 4 * self._motor_hi
        for what, acc in (("launch", start[2]), ("perch", end[2])):
            thrust = m * math.sqrt(acc[0] ** 2 + acc[1] ** 2 + (acc[2] + g) ** 2)
            if not lo <= thrust <= hi:
                raise PlanFailed(
                    f"{what} thrust {thrust:.3g} N outside the collective limits [{lo:.3g}, {hi:.3g}] N "
                    f"(feasibility margin {self.config['feasibility_margin']:g}): no duration is feasible")
        if self.config["floor_constraint"]:
            floor = self.target.floor_z_m + self.config["floor_clearance_m"]
            for what, z in (("launch", start[0, 2]), ("perch point", end[0, 2])):
                if z < floor:
                    raise PlanFailed(f"{what} z = {z:.3g} m is below floor + clearance = {floor:.3g} m")
        if start[0, 0] >= self.target.point_m[0]:
            raise PlanFailed(f"launch x = {start[0, 0]:.3g} m is not in front of the wall")

    def _evaluate(self, prob: _Problem, durations, stats: dict, prefix: bool = False):
        """Slack of the QP optimum at each duration: (durations evaluated, slack). The closed form is
        used where it meets the wall/floor rows (then it is the QP optimum); OSQP solves the others
        (slack -inf where the QP is infeasible). ``prefix``: stop at the first duration that needs
        OSQP (evaluating it alone if it is the first), so a scan pass pays no solve beyond need."""
        durations = np.asarray(durations, float)
        coef, inactive = self._closed_form(prob, durations)
        if prefix and not inactive.all():
            keep = max(1, int(np.argmin(inactive)))
            durations, coef, inactive = durations[:keep], coef[:keep], inactive[:keep]
        qp_ok = np.ones(len(durations), bool)
        for i in np.flatnonzero(~inactive):
            try:
                x, _ = self._osqp_solve(prob, float(durations[i]), None)
            except PlanFailed as err:  # not converged: this duration is no candidate
                stats["osqp_failures"].append(str(err))
                x = None
            if x is None:
                qp_ok[i] = False
            else:
                coef[i] = x
        slack = np.full(len(durations), -np.inf)
        if qp_ok.any():
            slack[qp_ok] = self._slack(coef[qp_ok], durations[qp_ok])
        stats["candidates"] += len(durations)
        stats["passes"] += 1
        stats["qp_infeasible"] += int(np.count_nonzero(~qp_ok))
        return durations, slack

    def _search(self, prob: _Problem, t_lb: float, stats: dict):
        """Shortest duration with slack >= _SLACK_GUARD: (feasible, largest infeasible or None)."""
        c = self.config
        t_min, t_max = float(c["duration_min_s"]), float(c["duration_max_s"])
        growth, batch = float(c["search_growth"]), int(c["search_batch"])
        tol = min(float(c["duration_tolerance"]), growth - 1)
        guard = _SLACK_GUARD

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
            ts, ss = self._evaluate(prob, ups[i:i + batch], stats, prefix=True)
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
            ts, ss = self._evaluate(prob, downs, stats)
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
        m = int(c["refine_points"])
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
            ts, ss = self._evaluate(prob, pts, stats)
            seq = [lo] + pairs(ts, ss) + [hi]
            k = next(k for k, (_, s) in enumerate(seq) if s >= guard)
            lo, hi = seq[k - 1], seq[k]
        return hi[0], (None if lo is None else lo[0])

    def plan(self, launch: Launch) -> PiecewisePolynomialTrajectory:
        """The min-snap plan of the shortest feasible duration (see ``docs/minsnap.md``)."""
        if not self._ready:
            self.setup()
        start, end = self.boundary_conditions(launch)
        self._check_endpoints(start, end)
        prob = self._problem(start, end)
        t_lb, source, t_ref = self.lower_bound(prob, start, end)
        stats = {"candidates": 0, "passes": 0, "qp_infeasible": 0, "osqp_failures": []}
        feasible, infeasible = self._search(prob, t_lb, stats)
        if feasible is None:
            t_max = float(self.config["duration_max_s"])
            raise PlanFailed(
                f"no feasible duration in [{infeasible:.3g}, {t_max:.3g}] s with feasibility margin "
                f"{self.config['feasibility_margin']:g} ({stats['candidates']} durations tried, "
                f"{stats['qp_infeasible']} QP-infeasible or unsolved); at {t_max:.3g} s: {self._report(prob, t_max)}")
        # the returned plan: OSQP at the chosen duration
        closed, inactive = self._closed_form(prob, [feasible])
        x, res = self._osqp_solve(prob, feasible, closed[0] if self.config["osqp_warm_start"] else None)
        if x is None:  # pragma: no cover - the search only accepts QP-feasible durations
            raise PlanFailed(f"QP infeasible at the chosen duration {feasible:.4g} s")
        self.last_info = PlanInfo(
            duration_s=feasible, lower_bound_s=t_lb, lower_bound_source=source, reference_duration_s=t_ref,
            bracket_s=None if infeasible is None else (infeasible, feasible),
            candidates=stats["candidates"], passes=stats["passes"], osqp_status=str(res.info.status),
            osqp_iterations=int(res.info.iter), inequalities_active=not bool(inactive[0]),
        )
        return self._trajectory(x, feasible)

    def _report(self, prob: _Problem, duration: float) -> str:
        """check_feasibility's verdict at one duration (for failure messages)."""
        from perchbench.feasibility import check_feasibility

        coef, inactive = self._closed_form(prob, [duration])
        if not inactive[0]:
            try:
                x, _ = self._osqp_solve(prob, duration, None)
            except PlanFailed as err:
                return str(err)
            if x is None:
                return "QP infeasible (wall/floor constraints)"
            coef = x[None]
        rep = check_feasibility(self._trajectory(coef[0], duration), self.vehicle,
                                float(self.config["feasibility_margin"]), float(self.config["feasibility_dt_s"]))
        return rep.detail


_ORDERS_AJS = np.array([2, 3, 4])[None, None, :, None, None]
_SLACK_GUARD = 1e-5
"""The search accepts a duration when its slack is >= this (1e-5 of the thrust range, 65 uN for the
default vehicle): far below any physical margin, and above the difference between the exact dOmega/dt
used here and the central difference (step 1e-4 s) of perchbench.flatness, which reaches ~5e-7 of the
range near the limits, so the returned plan always passes check_feasibility."""


def _norm(x: np.ndarray) -> float:
    return math.sqrt(float(x[0]) ** 2 + float(x[1]) ** 2 + float(x[2]) ** 2)


def _vander(v: np.ndarray) -> np.ndarray:
    """(K, 8) powers v^0..v^7 (by repeated products: much faster than ``**``)."""
    out = np.empty((len(v), N_COEFFS))
    out[:, 0] = 1.0
    out[:, 1] = v
    for k in range(2, N_COEFFS):
        np.multiply(out[:, k - 1], v, out=out[:, k])
    return out


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of (3, M) arrays along axis 0."""
    return np.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])
