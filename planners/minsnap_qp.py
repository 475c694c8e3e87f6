"""The minimum-snap QP of the ``minsnap`` planner, in normalised time.

Segment ``s`` lasts ``h_s = w_s T`` (fractions ``w_s`` summing to 1) and is written in
``v = (t - t_s) / h_s`` in [0, 1]: ``p_s(v) = sum_k c[s, axis, k] v^k``. Then
``d^k p/dt^k = (w_s T)^-k d^k p/dv^k`` and

* cost: ``int |snap|^2 dt = T^-7 sum_s w_s^-7 c_s^T Q c_s`` with ``Q_ij = i!/(i-4)! j!/(j-4)! / (i+j-7)``;
* boundary rows: ``w^-k d^k p/dv^k = T^k d^k p/dt^k`` (the right-hand side is the only place T enters);
* continuity rows (C^6): ``w_s^-k p_s^(k)(1) - w_(s+1)^-k p_(s+1)^(k)(0) = 0``, k = 0..6;
* inequality rows: the surface ``-n . p(v_i) <= -n . p*`` (on the wall ``x(v_i) <= x_wall``) and
  ``z(v_i) >= floor_z + clearance`` at sample times; past a vertical surface, optionally the thrust turn
  ``w(u_i) . (a(u_i) + g e_z) >= f_min`` with ``w(u) = cos(theta(u)) e_z + sin(theta(u)) h``
  turning from up onto the normal (``h`` the normal's horizontal heading): ``theta(u) = i clip((u -
  u_0) / (1 - u_0), 0, 1)`` with i the incline and the turn starting at ``u_0``. The thrust never passes
  near zero on its way past the horizontal. In normalised time the row is ``w . w_s^-2 d^2p/dv^2 >=
  T^2 (f_min - g w_z)``. With a turn of fixed length tau (s) the turn starts at ``u_0 = max(0, 1 -
  tau / T)``, so its rows depend on T: each is the combination ``cos(theta) R_z + sin(theta) R_h`` of
  two fixed rows (the thrust's up and h components), formed per duration; with ``u_0`` a fixed
  fraction of the plan only their bounds do.

So P, the equality rows and the surface and floor rows do not depend on T: :class:`MinSnapQP` builds
the OSQP problem once and every solve updates ``l`` and ``u`` (and the turn rows' values, and
warm-starts). The equality-constrained optimum is linear in the right-hand side, ``c = M b(T)``, M
from the KKT system ``[[P, A^T], [A, 0]]`` (solved once, by the null-space method); for one launch it
is a polynomial in T (:class:`_Problem`), evaluated for many durations at once by
:meth:`MinSnapQP.closed_form`. Whenever it also satisfies the inequality rows it *is* the QP
optimum.

Where the closed form breaks an inequality row the QP is solved by one of two solvers (``qp_solver``):

* ``daqp`` (default): on the null space of the equality rows. With N a basis of null(A_eq) and c0 the
  closed form, every coefficient vector meeting the equalities is ``c = c0 + N xi``, and because c0 is
  the equality-constrained optimum (``N^T P c0 = 0``) the cost is ``c0^T P c0 + xi^T (N^T P N) xi``. So
  the QP is ``min xi^T H xi`` subject to ``g_lo - G c0 <= (G N) xi <= g_hi - G c0``, with
  ``H = N^T P N`` and ``G N`` fixed at set-up: ``3 S`` variables (3 for one segment), solved exactly by
  DAQP's dual active-set method (a few tens of microseconds);
* ``osqp``: OSQP (ADMM, then polishing) on the full problem, warm-started at the closed form.

Both return the same optimum (cost to ~1e-11 in the tests); a solve reports its outcome as a
:class:`SolveStatus`.

Coefficient vectors have length ``n = S * 3 * 8``, ordered (segment, axis, power).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import daqp
import numpy as np
import osqp
import scipy.sparse as sp

from perchbench.errors import UserInputError
from perchbench.planning import PlanFailed
from perchbench.trajectory import PiecewisePolynomialTrajectory

DEGREE = 7
N_COEFFS = DEGREE + 1
START_ORDERS = 4  # p, v, a, j fixed at launch
END_ORDERS = 3  # p, v, a fixed at the perch (jerk free unless terminal_jerk_zero)
CONTINUITY_ORDERS = 7  # derivatives 0..6 continuous at interior knots (C^6)
_OSQP_INF = 1e30  # also DAQP's infinity
_DAQP_OPTIMAL = (1, 2)  # DAQP's exit flags: 1 optimal, 2 soft optimal
_DAQP_INFEASIBLE = -1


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
    """Closed-form ``int_0^T |snap(t)|^2 dt`` (m^2 / s^7) of a piecewise polynomial in seconds.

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


def _powers(durations) -> np.ndarray:
    """(K, 4): 1, T, T^2, T^3 for each duration."""
    t = np.asarray(durations, float).ravel()
    out = np.empty((len(t), 4))
    out[:, 0] = 1.0
    out[:, 1] = t
    np.multiply(t, t, out=out[:, 2])
    np.multiply(out[:, 2], t, out=out[:, 3])
    return out


def _vander(v: np.ndarray) -> np.ndarray:
    """(K, 8) powers v^0..v^7 of v (K,) (by repeated products: much faster than ``**``)."""
    out = np.empty((len(v), N_COEFFS))
    out[:, 0] = 1.0
    out[:, 1] = v
    for k in range(2, N_COEFFS):
        np.multiply(out[:, k - 1], v, out=out[:, k])
    return out


# ------------------------------------------------------------------------------------ segments
@dataclass(frozen=True)
class SegmentLayout:
    """How the normalised time u = t / T in [0, 1] is split into segments.

    Attributes:
        fractions: (S,) relative segment durations w_s, summing to 1.
        knots: (S + 1,) normalised segment boundaries, 0 and cumulative sums of w, the last exactly 1.
    """

    fractions: np.ndarray
    knots: np.ndarray

    @classmethod
    def from_fractions(cls, fractions: np.ndarray) -> SegmentLayout:
        knots = np.concatenate([[0.0], np.cumsum(fractions)])
        knots[-1] = 1.0
        return cls(fractions=fractions, knots=knots)

    @property
    def segments(self) -> int:
        return len(self.fractions)

    def breaks(self, duration: float) -> np.ndarray:
        """(S + 1,) segment boundaries in seconds for a plan of ``duration`` s."""
        b = duration * self.knots
        b[-1] = duration
        return b

    def trajectory(self, coef: np.ndarray, duration: float, yaw_rad: float = 0.0) -> PiecewisePolynomialTrajectory:
        """Normalised coefficients (n,) -> a trajectory in seconds: c_k / h_s^k with h_s = w_s T, at the
        constant heading ``yaw_rad``."""
        c = coef.reshape(self.segments, 3, N_COEFFS)
        h = self.fractions * duration
        yaw = None if yaw_rad == 0.0 else np.tile([[float(yaw_rad)]], (self.segments, 1))
        return PiecewisePolynomialTrajectory(self.breaks(duration), c / h[:, None, None] ** np.arange(N_COEFFS), yaw)


# ------------------------------------------------------------------------------------ the QP
QP_SOLVERS = ("daqp", "osqp")
"""Values of ``qp_solver`` (module docstring)."""


class SolveStatus(enum.Enum):
    """How one solve of the QP ended."""

    CLOSED_FORM = "closed form"  # no inequality row active: the equality-constrained optimum, no solver run
    SOLVED = "solved"            # the solver's optimum
    INFEASIBLE = "infeasible"    # no coefficients meet the wall/floor rows at this duration


@dataclass(frozen=True)
class QPSettings:
    """Rows and solver options of the QP.

    Attributes:
        terminal_jerk_zero: also fix the end jerk to 0.
        samples_per_segment: inequality rows sit at ``samples_per_segment * S - 1`` interior,
            equally spaced normalised times (end excluded).
        wall: add the surface rows ``-n . p <= -n . p*`` (``surface_normal`` n, ``surface_point_m`` p*;
            on the wall ``x <= x*``); floor: add ``z >= floor_min_z_m`` rows (m).
        wall_clearance_m, wall_clearance_ramp: the surface rows keep ``n . (p - p*) >= c(u)``, ``c(u) =
            wall_clearance_m min(1, (1 - u) / wall_clearance_ramp)`` at normalised time u: a clearance that
            falls to 0 over the last ``wall_clearance_ramp`` of the plan (0: the rows above).
        eps_abs, eps_rel, max_iter, polish, check_termination: OSQP settings.
        solver: one of :data:`QP_SOLVERS`, for the solves where an inequality row is active.
        thrust_turn, incline_rad, heading_axis: add the thrust-turn rows (module docstring), turning by
            the incline through the horizontal direction heading_axis (3,), with the lower bound
            thrust_turn_min_mps2 (m/s^2). The turn starts at the fraction thrust_turn_start of the
            plan or, where thrust_turn_duration_s > 0, lasts that long (s) at its end (all of a shorter
            plan); :attr:`MinSnapQP.turn_duration_s` starts at that value and may be changed.
    """

    terminal_jerk_zero: bool
    samples_per_segment: int
    wall: bool
    surface_point_m: np.ndarray
    surface_normal: np.ndarray
    floor: bool
    floor_min_z_m: float
    eps_abs: float
    eps_rel: float
    max_iter: int
    polish: bool
    check_termination: int
    solver: str = "daqp"
    thrust_turn: bool = False
    incline_rad: float = 0.0
    heading_axis: np.ndarray | None = None
    thrust_turn_min_mps2: float = 0.0
    thrust_turn_start: float = 0.0
    thrust_turn_duration_s: float = 0.0
    gravity_mps2: float = 9.81
    wall_clearance_m: float = 0.0
    wall_clearance_ramp: float = 0.3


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


class MinSnapQP:
    """The min-snap QP of one segment layout: cost P (n, n), equality rows A_eq (m_eq, n), inequality
    rows G (m_in, n) with bounds g_lo <= G c <= g_hi, its closed-form KKT map and one OSQP problem.

    Boundary values enter as z = [start (4, 3): p, v, a, j; end (3, 3): p, v, a] (SI units), flattened
    row by row to (21,).
    """

    def __init__(self, layout: SegmentLayout, settings: QPSettings):
        self.layout = layout
        S, n1 = layout.segments, N_COEFFS
        n = S * 3 * n1
        w = layout.fractions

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
            for k in range(END_ORDERS + (1 if settings.terminal_jerk_zero else 0)):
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
        ns = settings.samples_per_segment
        g_rows, g_lo, g_hi = [], [], []
        turn_u, turn_z, turn_h = [], [], []
        for u in np.arange(1, ns * S) / (ns * S):
            s = min(int(np.searchsorted(layout.knots, u, side="right")) - 1, S - 1)
            v = (u - layout.knots[s]) / w[s]
            if settings.wall:  # -n . p <= -n . p*, written with the normal's nonzero components only
                r = np.zeros(n)
                into = 0.0 - np.asarray(settings.surface_normal, float)
                bound = None
                for axis in np.flatnonzero(into):
                    r[col(s, axis):col(s, axis) + n1] = derivative_row(v, 0) * into[axis]
                    term = into[axis] * float(settings.surface_point_m[axis])
                    bound = term if bound is None else bound + term
                clearance = settings.wall_clearance_m * min(max((1.0 - u) / settings.wall_clearance_ramp, 0.0), 1.0)
                g_rows.append(r), g_lo.append(-_OSQP_INF), g_hi.append(bound - clearance)
            if settings.floor:
                r = np.zeros(n)
                r[col(s, 2):col(s, 2) + n1] = derivative_row(v, 0)
                g_rows.append(r), g_lo.append(settings.floor_min_z_m), g_hi.append(_OSQP_INF)
            if settings.thrust_turn:  # R_z, R_h: the thrust's up and h components (module docstring)
                rz, rh = np.zeros(n), np.zeros(n)
                d2 = derivative_row(v, 2) * w[s] ** -2
                rz[col(s, 2):col(s, 2) + n1] = d2
                heading = np.asarray(settings.heading_axis, float)
                for axis in np.flatnonzero(np.abs(heading) > 1e-15):
                    rh[col(s, axis):col(s, axis) + n1] = d2 * heading[axis]
                turn_u.append(u), turn_z.append(rz), turn_h.append(rh)
        g = np.array(g_rows).reshape(-1, n)
        self.P, self.A_eq, self.G = p, a_eq, g
        """The surface and floor rows G (m_in, n), g_lo <= G c <= g_hi; the thrust-turn rows, which may
        depend on T, are :meth:`turn_rows`."""
        self.g_lo, self.g_hi = np.array(g_lo, float), np.array(g_hi, float)
        self.turn_u = np.array(turn_u, float)
        self.turn_z, self.turn_h = np.array(turn_z).reshape(-1, n), np.array(turn_h).reshape(-1, n)
        self._turn = settings
        self.turn_duration_s = float(settings.thrust_turn_duration_s)
        """The turn's length (s) the next solves use (0: from ``thrust_turn_start``); a planner that tries
        several turns sets it before each."""
        self.m_eq, self.n = m_eq, n
        self._z_map, self._sizes = self._kkt_map(p, a_eq, np.vstack([g, self.turn_z, self.turn_h]), orders, src,
                                                 row_scale)
        # the reduced problem of DAQP (module docstring): a basis of null(A_eq), H = N^T P N, G N
        if settings.solver not in QP_SOLVERS:
            raise UserInputError(f"planner 'minsnap': qp_solver must be one of {', '.join(QP_SOLVERS)}, "
                                 f"got {settings.solver!r}")
        self.solver = settings.solver
        self._null = np.linalg.svd(a_eq)[2][m_eq:].T
        self._h_null = self._null.T @ p @ self._null
        self._g_null = g @ self._null
        self._turn_z_null, self._turn_h_null = self.turn_z @ self._null, self.turn_h @ self._null
        # OSQP, built once on the rows [A_eq; G; turn rows], the turn rows with the nonzeros of R_z and
        # R_h (explicit zeros kept); each solve updates l, u, the turn rows' values (and warm-starts x, y)
        m_fixed = m_eq + len(g)
        pattern = sp.csc_matrix(np.vstack([a_eq, g, np.abs(self.turn_z) + np.abs(self.turn_h)]))
        self._a_rows = pattern.indices  # row and column of each stored entry
        self._a_cols = np.repeat(np.arange(n), np.diff(pattern.indptr))
        self._a_turn = self._a_rows >= m_fixed
        pattern.data = np.vstack([a_eq, g, self.turn_z])[self._a_rows, self._a_cols]  # the turn rows at theta = 0
        self._a_full, self._m_fixed = pattern, m_fixed
        self._l = np.concatenate([np.zeros(m_eq), self.g_lo, np.zeros(len(self.turn_u))])
        self._u = np.concatenate([np.zeros(m_eq), self.g_hi, np.zeros(len(self.turn_u))])
        self._osqp = osqp.OSQP()
        self._osqp.setup(
            sp.triu(sp.csc_matrix(p), format="csc"), np.zeros(n), self._a_full, self._l, self._u,
            eps_abs=settings.eps_abs, eps_rel=settings.eps_rel, max_iter=settings.max_iter,
            polishing=settings.polish, check_termination=settings.check_termination, verbose=False,
        )
        self._rho0 = float(self._osqp.settings.rho)
        """OSQP's step size at set-up; adaptive rho changes it during a solve, and each solve starts from it."""
        self._status_solved = int(osqp.SolverStatus.OSQP_SOLVED)
        self._status_infeasible = {int(osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE),
                                   int(osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE)}

    @staticmethod
    def _kkt_map(p, a_eq, g, orders, src, row_scale):
        """(map (4 * sum(sizes), 21), sizes [n, m_eq, m_eq, m_in]): z -> the rows k = 0..3 of every
        block of :class:`_Problem`, stacked.

        The KKT system of the equality-constrained problem, ``[[P, A^T], [A, 0]] [c; y] = [0; b]``, is
        solved by the null-space method (well conditioned where the bordered matrix is not): with A^+
        and a basis N of null(A) from the SVD, ``c = (A^+ - N (N^T P N)^-1 N^T P A^+) b`` and
        ``y = -(A^+)^T P c``. Row r of b(T) is ``T^orders[r] z[src[r]] / row_scale[r]`` (0 where
        src[r] < 0)."""
        n, m_eq = p.shape[0], a_eq.shape[0]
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
        return np.concatenate(blocks, axis=1).reshape(-1, n_z), [n, m_eq, m_eq, len(g)]

    def problem(self, start: np.ndarray, end: np.ndarray) -> _Problem:
        """The QP data of one launch: start (4, 3) p, v, a, j; end (3, 3) p, v, a (SI units)."""
        z = np.concatenate([start.ravel(), end.ravel()])
        out = (self._z_map @ z).reshape(4, -1)
        n, m_eq, _, _ = self._sizes
        return _Problem(coef_pow=out[:, :n], dual_pow=out[:, n:n + m_eq], rhs_pow=out[:, n + m_eq:n + 2 * m_eq],
                        ineq_pow=out[:, n + 2 * m_eq:])

    def turn_angles(self, durations) -> np.ndarray:
        """theta (K, m_turn): the turn's angle at each thrust-turn sample for K durations (s)."""
        t = np.asarray(durations, float).reshape(-1, 1)
        st = self._turn
        if self.turn_duration_s > 0:
            u0 = np.maximum(1.0 - self.turn_duration_s / t, 0.0)
        else:
            u0 = np.full_like(t, st.thrust_turn_start)
        return st.incline_rad * np.clip((self.turn_u - u0) / (1.0 - u0), 0.0, 1.0)

    def turn_rows(self, duration: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The thrust-turn rows at ``duration`` (s): (rows (m_turn, n), lower, upper), in normalised time
        (module docstring)."""
        theta = self.turn_angles([duration])[0]
        cos, sin = np.cos(theta), np.sin(theta)
        rows = cos[:, None] * self.turn_z + sin[:, None] * self.turn_h
        return rows, *self._turn_bounds(duration, cos)

    def _turn_bounds(self, duration, cos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The bounds of the thrust-turn rows: ``T^2 (f_min - g w_z)`` below, none above."""
        st = self._turn
        lower = np.asarray(duration, float) ** 2 * (st.thrust_turn_min_mps2 - st.gravity_mps2 * cos)
        return lower, np.full_like(lower, _OSQP_INF)

    def closed_form(self, prob: _Problem, durations) -> tuple[np.ndarray, np.ndarray]:
        """Equality-constrained optimum (K, n) at K durations (s) and whether it meets every
        inequality row (K,)."""
        pw = _powers(durations)
        coef = pw @ prob.coef_pow
        m_g, m_t = len(self.G), len(self.turn_u)
        gc = pw @ prob.ineq_pow
        inactive = np.all((gc[:, :m_g] >= self.g_lo) & (gc[:, :m_g] <= self.g_hi), axis=1)
        if m_t:
            theta = self.turn_angles(durations)
            cos = np.cos(theta)
            tc = cos * gc[:, m_g:m_g + m_t] + np.sin(theta) * gc[:, m_g + m_t:]
            lower, upper = self._turn_bounds(np.asarray(durations, float).reshape(-1, 1), cos)
            inactive &= np.all((tc >= lower) & (tc <= upper), axis=1)
        return coef, inactive

    def solve(self, prob: _Problem, duration: float, warm: np.ndarray | None = None):
        """The QP's optimum at ``duration`` (s) with the configured solver: (coefficients (n,) or None,
        :class:`SolveStatus`, iterations). The closed form where it meets every inequality row; else DAQP
        or OSQP (``warm``: OSQP's start, see :meth:`osqp_solve`). Raises PlanFailed where the solver
        fails."""
        coef, inactive = self.closed_form(prob, [duration])
        if inactive[0]:
            return coef[0], SolveStatus.CLOSED_FORM, 0
        if self.solver == "daqp":
            return self.daqp_solve(prob, duration, coef[0])
        x, res = self.osqp_solve(prob, duration, warm)
        return x, (SolveStatus.INFEASIBLE if x is None else SolveStatus.SOLVED), int(res.info.iter)

    def daqp_solve(self, prob: _Problem, duration: float, closed: np.ndarray):
        """DAQP on the null space of the equality rows (module docstring), from the closed form
        ``closed`` (n,) at ``duration``: (coefficients or None where infeasible, status, iterations)."""
        rows, lo, hi = self.G, self.g_lo, self.g_hi
        rows_null = self._g_null
        if len(self.turn_u):
            theta = self.turn_angles([duration])[0]
            cos, sin = np.cos(theta), np.sin(theta)
            t_lo, t_hi = self._turn_bounds(duration, cos)
            rows = np.vstack([rows, cos[:, None] * self.turn_z + sin[:, None] * self.turn_h])
            rows_null = np.vstack([rows_null, cos[:, None] * self._turn_z_null + sin[:, None] * self._turn_h_null])
            lo, hi = np.concatenate([lo, t_lo]), np.concatenate([hi, t_hi])
        gc = rows @ closed
        lower = np.where(lo <= -_OSQP_INF, -_OSQP_INF, lo - gc)
        upper = np.where(hi >= _OSQP_INF, _OSQP_INF, hi - gc)
        xi, _, flag, info = daqp.solve(self._h_null, np.zeros(len(self._h_null)), rows_null, upper, lower,
                                       None, primal_tol=1e-12)
        if flag == _DAQP_INFEASIBLE:
            return None, SolveStatus.INFEASIBLE, int(info["iterations"])
        if flag not in _DAQP_OPTIMAL:
            raise PlanFailed(f"DAQP exit flag {flag} at duration {duration:.4g} s")
        return closed + self._null @ xi, SolveStatus.SOLVED, int(info["iterations"])

    def osqp_solve(self, prob: _Problem, duration: float, warm: np.ndarray | None):
        """OSQP at ``duration`` (s): (coefficients (n,) or None when the QP is infeasible, OSQP result).

        ``warm``: closed-form coefficients (n,) to start from (with their KKT multipliers), or None to
        start from OSQP's previous solution. Every solve starts at the set-up step size rho (adaptive
        rho leaves the last solve's value behind), so with ``warm`` a solve depends on nothing but its
        problem: a flight's plans do not depend on what the same planner solved before. Raises
        PlanFailed when OSQP does not converge or its solution misses the equality rows by more than
        1e-6 (relative)."""
        pw = np.array([1.0, duration, duration * duration, duration ** 3])
        m_eq = self.m_eq
        b = pw @ prob.rhs_pow
        l, u = self._l.copy(), self._u.copy()
        l[:m_eq] = b
        u[:m_eq] = b
        if len(self.turn_u):
            rows, l[self._m_fixed:], u[self._m_fixed:] = self.turn_rows(duration)
            values = self._a_full.data.copy()
            values[self._a_turn] = rows[self._a_rows[self._a_turn] - self._m_fixed, self._a_cols[self._a_turn]]
            self._osqp.update(Ax=values)
        self._osqp.update(l=l, u=u)
        self._osqp.update_settings(rho=self._rho0)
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
