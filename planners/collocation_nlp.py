"""The NLP of the ``collocation`` planner: decision variables, constraints, cost and IPOPT options.

Each part is one function over an :class:`NlpBuilder`, called in this order by
:meth:`perchbench.planners.collocation.CollocationPlanner.setup`:

1. :func:`add_free_final_time` - the final time T and the interval lengths h_k = T/N (N intervals);
2. a transcription, :func:`hermite_simpson` or :func:`legendre` - the state and control variables
   (their bounds set in step 3) and the collocation equations (dynamics defects) of dx/dt = f(x, u); it
   returns a :class:`Transcription` (the points the later parts constrain, and its quadrature rule);
3. :func:`add_path_constraints` - bounds on states and motor commands (quaternion box, body rates, motor
   states, thrust margin), |Omega|^2 and |dOmega/dt|^2 at every point, the heading constraint, and the
   indices of the wall and floor bounds that ``plan`` sets per launch;
4. :func:`add_terminal_constraints` - the perch: p(T), attitude, contact speeds, body rate and thrust;
5. :func:`collocation_cost` - effort, body-rate (and heading) integral plus the time price;
6. :func:`ipopt_options` - the ``nlpsol`` options of the solver and of its warm-start variants.

The built NLP, its solvers and its layout are a :class:`Grid`: the planner builds one for launches and,
with ``replan_intervals`` other than ``intervals``, a second, coarser one for replans.

Notation: nx the state size (13: p (3, m), v (3, m/s), q (4, homogeneous quaternion w, x, y, z),
Omega (3, rad/s); 17 with motor states T_1..T_4 (N)), controls u the four motor commands (N), N the
number of intervals. Matrices of points are (rows, columns) with one column per point, as CasADi's
``Function.map`` takes them.

The NLP parameters p = (x0 (nx), perch point (3, m), floor z (1, m), e_y (2)) make one NLP serve every
launch; e_y = (-sin psi0, cos psi0) is the horizontal axis perpendicular to the launch heading psi0.

The CasADi model enters through :class:`PlanningModel` (built by the caller), so this module depends on
no particular model module.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import casadi as ca
import numpy as np

from perchbench.problem.vehicle import Vehicle

KNOTS = "Xk"
"""Name of the knot-state block (nx, N): x_1..x_N, its last column the end state x_N = x(T)."""

COMMAND_EFFORT_FACTOR = 1e-3
"""With motor states, the effort on the commands u (the decision variables) relative to the effort on
the motor thrusts: small, it only regularises the commands."""


@dataclass(frozen=True)
class PlanningModel:
    """The CasADi model the NLP is written over.

    Attributes:
        vehicle: the planning vehicle (thrust range, hover thrust, body-rate limit).
        nx: state size (13, or 17 with motor states).
        motor_states: True when the motor thrusts are states x[13:17] (first-order lag) and u their
            commands; False when u are the motor thrusts themselves.
        rhs: ``f(x (nx,), u (4,)) -> dx/dt (nx,)``, an SX ``casadi.Function`` (mapped over points).
        rotation: ``q (4,) -> R(q) (3, 3)``, the homogeneous quaternion map, for SX and MX expressions.
        angular_acceleration: ``(x (nx,), u (4,)) -> dOmega/dt (3,)`` in rad/s^2, on SX expressions.
    """

    vehicle: Vehicle
    nx: int
    motor_states: bool
    rhs: ca.Function
    rotation: Callable[[Any], Any]
    angular_acceleration: Callable[[Any, Any], Any]


@dataclass
class Nlp:
    """The assembled NLP ``min f(w, p) s.t. lbg <= g(w, p) <= ubg, lbw <= w <= ubw``.

    Attributes:
        w: (n_w, 1) decision vector, the blocks in creation order, each column-major.
        g: (n_g, 1) constraint vector.
        p: (nx + 6, 1) parameters (see the module docstring).
        lbw, ubw: (n_w,) variable bounds; lbg, ubg: (n_g,) constraint bounds.
        sizes: entries of every block, in order.
        offsets: block name -> (first index in w, rows, columns).
    """

    w: ca.MX
    g: ca.MX
    p: ca.MX
    lbw: np.ndarray
    ubw: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    sizes: list[int]
    offsets: dict[str, tuple[int, int, int]]


@dataclass
class Grid:
    """One transcription of the OCP on ``n`` intervals, built once, with its IPOPT solvers.

    Attributes:
        n: intervals N; method: "hermite-simpson" or "legendre"; tau: Legendre's local times (else None).
        nx: state size; nlp: the assembled :class:`Nlp`; x_index, z_index: indices in w of the wall
            and floor bounds (:func:`add_path_constraints`).
        solver: IPOPT from a guess; warm_solver: IPOPT's warm-start mode for launches (or None);
        replan_solver: warm-start mode with the replans' iteration cap (or None);
        first_replan_solver: on a replans' grid, the normal mode with the cap of a flight's first
            replan there, which starts from a plan of the launch grid and so has no multipliers (else None).
        g_fun: ``g(w, p)``; mid_fun: the compressed midpoint states ``(w, p) -> (nx, N)``.
        staged: with ``solver = "fatrop"``, the NLP in stage order
            (:class:`~perchbench.planners.collocation_stages.StagedNlp`), else None; fatrop_solver: FATROP
            on it; fatrop_replan_solver: FATROP from a previous solution with the replans' iteration cap (or
            None); fatrop_first_replan_solver: on a replans' grid, with the cap of a flight's first replan there.
    """

    n: int
    method: str
    tau: np.ndarray | None
    nx: int
    nlp: Nlp
    x_index: np.ndarray
    z_index: np.ndarray
    solver: Any
    warm_solver: Any
    replan_solver: Any
    first_replan_solver: Any
    g_fun: ca.Function
    mid_fun: ca.Function
    staged: Any = None
    fatrop_solver: Any = None
    fatrop_replan_solver: Any = None
    fatrop_first_replan_solver: Any = None

    @property
    def blocks(self) -> tuple[str, ...]:
        """Block names of w, in order."""
        return tuple(self.nlp.offsets)

    @property
    def n_variables(self) -> int:
        return int(self.nlp.w.shape[0])

    @property
    def n_constraints(self) -> int:
        return int(self.nlp.g.shape[0])

    def point_times(self, duration: float) -> dict[str, np.ndarray]:
        """Times (s) of every block's columns for a final time ``duration``."""
        n, h = self.n, duration / self.n
        k = np.arange(n)
        if self.method == "hermite-simpson":
            return {"Xk": (k + 1) * h, "Xm": (k + 0.5) * h, "Uk": np.arange(n + 1) * h, "Um": (k + 0.5) * h}
        out = {"Xk": (k + 1) * h, "U": (k + 0.5) * h}
        for r in range(1, len(self.tau)):
            out[f"Xc{r}"] = (k + self.tau[r]) * h
        return out

    def unpack(self, w: np.ndarray) -> dict[str, np.ndarray]:
        """Decision vector (n_w,) -> named blocks, each (rows, columns)."""
        return {name: np.asarray(w[start:start + rows * cols], float).reshape(cols, rows).T
                for name, (start, rows, cols) in self.nlp.offsets.items()}

    def pack(self, blocks: dict[str, np.ndarray]) -> np.ndarray:
        """Named blocks (rows, columns) -> decision vector (n_w,)."""
        return np.concatenate([np.asarray(blocks[name], float).T.ravel() for name in self.blocks])


class NlpBuilder:
    """Collects the decision variables (named blocks with bounds) and the constraints of the NLP.

    Block names: "T" and "H" the final time and interval lengths; names starting with "X" state blocks
    (nx rows), with "U" control blocks (4 rows). Bounds of a block are given at creation or later with
    :meth:`bound`.

    Attributes:
        x0: (nx, 1) launch state parameter; target: (3, 1) perch point (m); floor: (1, 1) floor z (m);
        e_y: (2, 1) launch heading axis (-sin psi0, cos psi0); params: (nx + 6, 1) all four stacked.
        offsets: block name -> (first index in w, rows, columns), in creation order.
    """

    def __init__(self, nx: int):
        self.nx = nx
        self.x0 = ca.MX.sym("x0", nx)
        self.target = ca.MX.sym("target", 3)
        self.floor = ca.MX.sym("floor")
        self.e_y = ca.MX.sym("ey", 2)
        self.params = ca.vertcat(self.x0, self.target, self.floor, self.e_y)
        self.offsets: dict[str, tuple[int, int, int]] = {}
        self._w: list[ca.MX] = []
        self._bounds: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._g: list[ca.MX] = []
        self._lbg: list[np.ndarray] = []
        self._ubg: list[np.ndarray] = []

    def var(self, name: str, rows: int, cols: int, lo=-np.inf, hi=np.inf) -> ca.MX:
        """A new block of ``rows * cols`` variables, returned as a (rows, cols) matrix; ``lo``, ``hi``:
        scalars or (rows,) bounds, the same for every column."""
        self.offsets[name] = (sum(int(p.shape[0]) for p in self._w), rows, cols)
        sym = ca.MX.sym(name, rows * cols)
        self._w.append(sym)
        self.bound(name, lo, hi)
        return ca.reshape(sym, rows, cols)

    def bound(self, name: str, lo, hi) -> None:
        """Set the bounds of block ``name``: scalars or (rows,) arrays, the same for every column."""
        _, rows, cols = self.offsets[name]
        lo = np.broadcast_to(np.asarray(lo, float).reshape(-1, 1), (rows, cols))
        hi = np.broadcast_to(np.asarray(hi, float).reshape(-1, 1), (rows, cols))
        self._bounds[name] = (lo.T.ravel(), hi.T.ravel())  # column-major, as ca.reshape reads the vector

    def block(self, name: str) -> ca.MX:
        """The (rows, cols) matrix of variable block ``name``."""
        start, rows, cols = self.offsets[name]
        return ca.reshape(self._w[list(self.offsets).index(name)], rows, cols)

    def con(self, expr, lo, hi) -> None:
        """The constraint ``lo <= vec(expr) <= hi`` (``lo``, ``hi`` scalars or matching vectors)."""
        expr = ca.vec(expr)
        self._g.append(expr)
        self._lbg.append(np.broadcast_to(np.asarray(lo, float), (expr.shape[0],)).copy())
        self._ubg.append(np.broadcast_to(np.asarray(hi, float), (expr.shape[0],)).copy())

    def finish(self) -> Nlp:
        """The decision vector, the constraint vector and their bounds."""
        return Nlp(w=ca.vertcat(*self._w), g=ca.vertcat(*self._g), p=self.params,
                   lbw=np.concatenate([self._bounds[name][0] for name in self.offsets]),
                   ubw=np.concatenate([self._bounds[name][1] for name in self.offsets]),
                   lbg=np.concatenate(self._lbg), ubg=np.concatenate(self._ubg),
                   sizes=[int(s.shape[0]) for s in self._w], offsets=self.offsets)


@dataclass
class Transcription:
    """What the constraints and the cost need of a transcription (MX expressions of w and p).

    Attributes:
        state_blocks: names of the state blocks, :data:`KNOTS` first.
        control_blocks: names of the control blocks.
        path_states: (nx, K) every state point but the launch (fixed) and the end knot.
        end_state: (nx, 1) x_N = x(T).
        end_control: (4, 1) the command at T.
        accel_points: ((nx, M), (4, M)) state points with the command there: Hermite-Simpson every point,
            the launch included; Legendre the start and collocation points of every interval, each with
            its interval's command.
        heading_states: (nx, L) the points where the heading constraint holds.
        mid_states: (nx, N) the midpoint states when they are functions of w rather than variables
            (compressed Hermite-Simpson), else (nx, 0).
        quadrature: ``quadrature(integrand_map) -> (1, 1)``, the integral int_0^T l(x, u) dt by the
            transcription's rule, for ``integrand_map(k)`` a function of (nx, k) states and (4, k)
            commands returning the (1, k) integrand values.
        tau: Legendre: (d + 1,) local collocation times in [0, 1), tau_0 = 0; Hermite-Simpson: None.
    """

    state_blocks: tuple[str, ...]
    control_blocks: tuple[str, ...]
    path_states: ca.MX
    end_state: ca.MX
    end_control: ca.MX
    accel_points: tuple[ca.MX, ca.MX]
    heading_states: ca.MX
    mid_states: ca.MX
    quadrature: Callable[[Callable[[int], Callable]], ca.MX] = field(repr=False)
    tau: np.ndarray | None = None


def motor_command_bounds(vehicle: Vehicle, thrust_margin: float) -> tuple[float, float]:
    """Motor-command bounds (N) [T_min + m span, T_max - m span], span = T_max - T_min, m the margin
    (fraction of the span) left to the tracker's feedback."""
    span = vehicle.thrust_max_n - vehicle.thrust_min_n
    return vehicle.thrust_min_n + thrust_margin * span, vehicle.thrust_max_n - thrust_margin * span


def add_free_final_time(nlp: NlpBuilder, n: int, duration_min_s: float, duration_max_s: float) -> tuple[ca.MX, ca.MX]:
    """The final time T in [T_lo, T_hi] (s) and one interval length per interval, chained equal::

        N h_0 = T,   h_{k+1} = h_k   (k = 0..N-2),   h_k in [T_lo / N, T_hi / N]

    so T is no dense column of the KKT matrix (each defect sees only its own h_k). Returns T (1, 1) and
    h (1, N)."""
    t_final = nlp.var("T", 1, 1, duration_min_s, duration_max_s)
    hvec = nlp.var("H", 1, n, duration_min_s / n, duration_max_s / n)
    nlp.con(n * hvec[0] - t_final, 0, 0)
    nlp.con(hvec[1:] - hvec[:-1], 0, 0)
    return t_final, hvec


def hermite_simpson(nlp: NlpBuilder, model: PlanningModel, hvec: ca.MX, compressed: bool) -> Transcription:
    """Hermite-Simpson collocation on N intervals of length h (``hvec``, (1, N)).

    Variables: knot states x_1..x_N (block "Xk", (nx, N); x_0 is the launch parameter), knot commands
    u_0..u_N ("Uk", (4, N + 1)), midpoint commands u_{k+1/2} ("Um", (4, N)) and, separated form,
    midpoint states x_{k+1/2} ("Xm", (nx, N)). With f_k = f(x_k, u_k), f_{k+1/2} = f(x_{k+1/2}, u_{k+1/2})::

        x_{k+1/2} = (x_k + x_{k+1}) / 2 + h/8 (f_k - f_{k+1})           (separated: a defect = 0;
                                                                          compressed: the definition)
        x_{k+1} - x_k - h/6 (f_k + 4 f_{k+1/2} + f_{k+1}) = 0

    The command on each interval is the quadratic through u_k, u_{k+1/2}, u_{k+1}; the quadrature is
    Simpson's rule, int l dt = sum_k h_k (l_k + 4 l_{k+1/2} + l_{k+1}) / 6.
    """
    n = hvec.shape[1]
    nx = model.nx
    f = model.rhs
    h = ca.repmat(hvec, nx, 1)
    xk = nlp.var(KNOTS, nx, n)
    if not compressed:
        xm = nlp.var("Xm", nx, n)
    uk = nlp.var("Uk", 4, n + 1)
    um = nlp.var("Um", 4, n)
    x_all = ca.horzcat(nlp.x0, xk)
    fk = f.map(n + 1)(x_all, uk)
    x_mid = 0.5 * (x_all[:, :-1] + x_all[:, 1:]) + (h / 8) * (fk[:, :-1] - fk[:, 1:])
    if compressed:  # midpoint states are the Hermite interpolant, not variables
        xm = x_mid
    else:
        nlp.con(xm - x_mid, 0, 0)
    fm = f.map(n)(xm, um)
    nlp.con(x_all[:, 1:] - x_all[:, :-1] - (h / 6) * (fk[:, :-1] + 4 * fm + fk[:, 1:]), 0, 0)

    def quadrature(integrand_map):
        lk = integrand_map(n + 1)(x_all, uk)
        lm = integrand_map(n)(xm, um)
        return ca.mtimes(hvec, (lk[:, :-1] + 4 * lm + lk[:, 1:]).T) / 6

    path_x = ca.horzcat(xk[:, :-1], xm)
    x_end = xk[:, n - 1]
    return Transcription(
        state_blocks=(KNOTS,) if compressed else (KNOTS, "Xm"), control_blocks=("Uk", "Um"),
        path_states=path_x, end_state=x_end, end_control=uk[:, n],
        accel_points=(ca.horzcat(x_all, xm), ca.horzcat(uk, um)),
        heading_states=ca.horzcat(path_x, x_end),
        mid_states=xm if compressed else ca.MX.zeros(nx, 0), quadrature=quadrature)


def legendre(nlp: NlpBuilder, model: PlanningModel, hvec: ca.MX, degree: int) -> Transcription:
    """Legendre collocation of degree d on N intervals of length h (``hvec``, (1, N)).

    Local times tau_0 = 0 and tau_1..tau_d the Legendre points of ``casadi.collocation_points``; with
    L_j the Lagrange polynomials on them, C[j, r] = dL_j/dtau (tau_r), D[j] = L_j(1), B[j] = int_0^1 L_j.
    Variables: knot states x_1..x_N ("Xk", (nx, N)), collocation states x_{k,r} ("Xc1".."Xc<d>", each
    (nx, N)) and one command per interval ("U", (4, N)). With x_{k,0} = x_k::

        h f(x_{k,r}, u_k) - sum_j C[j, r] x_{k,j} = 0    (r = 1..d)
        x_{k+1} - sum_j D[j] x_{k,j} = 0

    Quadrature: int l dt = sum_r B[r] sum_k h_k l(x_{k,r}, u_k). The commands are constant on each
    interval, so the heading constraint is held at the knots only.
    """
    n = hvec.shape[1]
    nx = model.nx
    h = ca.repmat(hvec, nx, 1)
    tau = np.append(0.0, ca.collocation_points(degree, "legendre"))
    cmat, dvec, bvec = _collocation_coefficients(tau)
    xk = nlp.var(KNOTS, nx, n)
    xc = [nlp.var(f"Xc{r}", nx, n) for r in range(1, degree + 1)]
    uk = nlp.var("U", 4, n)
    x_all = ca.horzcat(nlp.x0, xk)
    pts = [x_all[:, :-1]] + xc  # X_{k,j}, j = 0..d, each (nx, n)
    fmap = model.rhs.map(n)
    for r in range(1, degree + 1):
        slope = sum(cmat[j, r] * pts[j] for j in range(degree + 1))
        nlp.con(h * fmap(pts[r], uk) - slope, 0, 0)
    nlp.con(x_all[:, 1:] - sum(dvec[j] * pts[j] for j in range(degree + 1)), 0, 0)

    def quadrature(integrand_map):
        lmap = integrand_map(n)
        running = 0
        for r in range(1, degree + 1):
            running += bvec[r] * ca.mtimes(hvec, lmap(pts[r], uk).T)
        return running

    return Transcription(
        state_blocks=(KNOTS,) + tuple(f"Xc{r}" for r in range(1, degree + 1)), control_blocks=("U",),
        path_states=ca.horzcat(xk[:, :-1], *xc), end_state=xk[:, n - 1], end_control=uk[:, n - 1],
        accel_points=(ca.horzcat(x_all[:, :-1], *xc), ca.repmat(uk, 1, degree + 1)),  # with their interval's control
        heading_states=xk, mid_states=ca.MX.zeros(nx, 0), quadrature=quadrature, tau=tau)


def heading_error(model: PlanningModel, x, e_y):
    """b_x . e_y(psi0) (SX or MX scalar) of state ``x`` (nx,), e_y = (-sin psi0, cos psi0) (2,):
    zero when the body x axis is perpendicular to the launch heading's horizontal normal."""
    r = model.rotation(x[6:10])
    return e_y[0] * r[0, 0] + e_y[1] * r[1, 0]


def along(vec, axis: np.ndarray):
    """``axis . vec`` for a CasADi (3,) expression and a numeric (3,) axis, written with the nonzero
    components only (a coordinate axis gives that entry itself, so the wall's NLP is today's graph)."""
    terms = [vec[k] if a == 1.0 else (-vec[k] if a == -1.0 else float(a) * vec[k])
             for k, a in enumerate(np.asarray(axis, float)) if a != 0.0]
    out = terms[0]
    for t in terms[1:]:
        out = out + t
    return out


def coordinate_axis(axis: np.ndarray) -> tuple[int, float] | None:
    """(k, sign) where ``axis`` is ``sign * e_k`` exactly, else None."""
    a = np.asarray(axis, float)
    nonzero = np.flatnonzero(a)
    if len(nonzero) == 1 and abs(a[nonzero[0]]) == 1.0:
        return int(nonzero[0]), float(a[nonzero[0]])
    return None


def point_constraint_functions(model: PlanningModel, angular_acceleration_max_radps2: float) -> dict[str, ca.Function]:
    """The path constraints' functions of one point, SX, to be mapped over points:
    ``rate_sq(x) = |Omega|^2``, ``accel_sq(x, u) = |dOmega/dt|^2 / max(alpha, 1)^2`` (alpha =
    ``angular_acceleration_max_radps2``) and ``heading(x, e_y) = b_x . e_y``."""
    xs = ca.SX.sym("x", model.nx)
    us = ca.SX.sym("u", 4)
    eys = ca.SX.sym("ey", 2)
    scale = max(angular_acceleration_max_radps2, 1.0)
    return {"rate_sq": ca.Function("rate_sq", [xs], [ca.sumsqr(xs[10:13])]),
            "accel_sq": ca.Function("accel_sq", [xs, us], [ca.sumsqr(model.angular_acceleration(xs, us) / scale)]),
            "heading": ca.Function("heading", [xs, eys], [heading_error(model, xs, eys)])}


def add_path_constraints(nlp: NlpBuilder, tr: Transcription, model: PlanningModel, *,
                         command_bounds_n: tuple[float, float], body_rate_max_radps: float,
                         angular_acceleration_max_radps2: float, heading_constraint: bool,
                         surface_normal: np.ndarray = np.array([-1.0, 0.0, 0.0]),
                         surface_constraint: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Path constraints at the collocation points.

    * bounds on every state variable: quaternion entries in [-1.5, 1.5] (|q| stays near 1), each body
      rate in [-Omega_max, Omega_max], motor states (if any) in [T_min, T_max];
    * bounds on every command: ``command_bounds_n`` = [T_min + m span, T_max - m span] (the thrust margin);
    * |Omega|^2 <= Omega_max^2 at every point but the launch;
    * |dOmega/dt|^2 / alpha^2 <= 1 at every point, the launch included, dOmega/dt from the motor states
      or the commands (alpha = ``angular_acceleration_max_radps2``, scaled by max(alpha, 1); 0 leaves it out);
    * heading: b_x . e_y(psi0) = 0 at ``tr.heading_states`` (``heading_constraint``).

    The surface, ``n . (p - p*) >= 0`` at every state point but the end knot (which the terminal equality
    puts on the surface), and the floor ``z >= floor_z + clearance`` at every state point: where ``n`` is
    a coordinate axis (the wall's -x, a floor's +z, a ceiling's -z) the surface is a simple bound on that
    coordinate, like the floor, set from the target at each solve; returned are their indices in w (the
    surface's empty when it is a constraint row, added here with ``surface_constraint``, or off).
    """
    v = model.vehicle
    nx = model.nx
    rate_max = body_rate_max_radps
    accel_max = angular_acceleration_max_radps2
    x_lo = np.full(nx, -np.inf)
    x_hi = np.full(nx, np.inf)
    x_lo[6:10], x_hi[6:10] = -1.5, 1.5  # quaternion components (|q| is kept near 1)
    x_lo[10:13], x_hi[10:13] = -rate_max, rate_max
    if model.motor_states:
        x_lo[13:17], x_hi[13:17] = v.thrust_min_n, v.thrust_max_n
    for name in tr.state_blocks:
        nlp.bound(name, x_lo, x_hi)
    for name in tr.control_blocks:
        nlp.bound(name, *command_bounds_n)

    x_index, z_index = [], []
    coordinate = coordinate_axis(surface_normal)
    for name in tr.state_blocks:
        start, rows, cols = nlp.offsets[name]
        cols_wall = range(cols - 1) if name == KNOTS else range(cols)
        if coordinate is not None:
            x_index += [start + col * rows + coordinate[0] for col in cols_wall]
        elif surface_constraint:
            points = nlp.block(name)[0:3, :][:, list(cols_wall)]
            offset = points - ca.repmat(nlp.target, 1, len(cols_wall))
            nlp.con(along(offset, surface_normal), 0.0, np.inf)
        z_index += [start + col * rows + 2 for col in range(cols)]

    point = point_constraint_functions(model, accel_max)
    n_path = tr.path_states.shape[1]
    nlp.con(point["rate_sq"].map(n_path + 1)(ca.horzcat(tr.path_states, tr.end_state)), -np.inf, rate_max ** 2)
    if accel_max > 0:
        x_acc, u_acc = tr.accel_points
        nlp.con(point["accel_sq"].map(x_acc.shape[1])(x_acc, u_acc), -np.inf, 1.0)
    if heading_constraint:
        pts_h = tr.heading_states
        nlp.con(point["heading"].map(pts_h.shape[1])(pts_h, ca.repmat(nlp.e_y, 1, pts_h.shape[1])), 0, 0)
    return np.array(x_index, int), np.array(z_index, int)


def add_terminal_constraints(nlp: NlpBuilder, tr: Transcription, model: PlanningModel, *, normal_speed_min_mps: float,
                             normal_speed_max_mps: float, tangential_speed_max_mps: float,
                             terminal_body_rate_max_radps: float, terminal_thrust_min_n: float, fixed_yaw: bool,
                             heading_constraint: bool, surface_frame: np.ndarray = np.eye(3)) -> None:
    """The perch at t = T, with R = R(q(T)), b_x, b_z its first and third columns and the surface's frame
    ``R_S = (-n, u, v)`` (:mod:`perchbench.problem.surface`; the identity on the wall)::

        p(T) = perch point
        b_z = n:           u . b_z = v . b_z = 0,  -n . b_z <= -0.5   (wall: R[1, 2] = R[2, 2] = 0, R[0, 2] <= -0.5)
        fixed_yaw:         b_x = v: u . b_x = 0 (unless the heading constraint holds it), v . b_x >= 0.5
        -n . v(T) in [normal_speed_min_mps, normal_speed_max_mps]   (m/s)
        |(u, v) . v(T)|^2 <= tangential_speed_max_mps^2
        |Omega(T)|^2 <= terminal_body_rate_max_radps^2
        sum_i T_i(T) >= terminal_thrust_min_n   (N; motor states, else the end command)
    """
    into, u_axis, v_axis = (np.asarray(surface_frame, float)[:, k] for k in range(3))
    x_end = tr.end_state
    r_end = model.rotation(x_end[6:10])
    b_x, b_z, vel = r_end[:, 0], r_end[:, 2], x_end[3:6]
    nlp.con(x_end[0:3] - nlp.target, 0, 0)
    nlp.con(ca.vertcat(along(b_z, u_axis), along(b_z, v_axis)), 0, 0)  # b_z = n: two components ...
    nlp.con(along(b_z, into), -np.inf, -0.5)  # ... and the sign
    if fixed_yaw:
        if not heading_constraint:  # (else already imposed at the end)
            nlp.con(along(b_x, u_axis), 0, 0)  # b_x . u = 0, so b_x = +-v ...
        nlp.con(along(b_x, v_axis), 0.5, np.inf)  # ... = +v: R_P = [v, u, n]
    nlp.con(along(vel, into), normal_speed_min_mps, normal_speed_max_mps)
    nlp.con(ca.sumsqr(ca.vertcat(along(vel, u_axis), along(vel, v_axis))), -np.inf, tangential_speed_max_mps ** 2)
    nlp.con(ca.sumsqr(x_end[10:13]), -np.inf, terminal_body_rate_max_radps ** 2)
    thr_end = x_end[13:17] if model.motor_states else tr.end_control
    nlp.con(ca.sum1(thr_end), terminal_thrust_min_n, np.inf)


def integrand_function(model: PlanningModel, *, weight_effort: float, weight_body_rate: float, weight_heading: float,
                       heading_constraint: bool) -> ca.Function:
    """The cost's integrand ``l(x, u, e_y)`` of :func:`collocation_cost` at one point (SX)."""
    v = model.vehicle
    span = v.thrust_max_n - v.thrust_min_n
    u_hover = v.hover_thrust_n / 4
    xs = ca.SX.sym("x", model.nx)
    us = ca.SX.sym("u", 4)
    eys = ca.SX.sym("ey", 2)
    thr = xs[13:17] if model.motor_states else us
    integrand = (weight_effort * ca.sumsqr((thr - u_hover) / span)
                 + weight_body_rate * ca.sumsqr(xs[10:13]) / v.body_rate_max_radps ** 2
                 + (0.0 if heading_constraint else weight_heading) * heading_error(model, xs, eys) ** 2)
    if model.motor_states:  # the commands too (they are the decision variables)
        integrand += COMMAND_EFFORT_FACTOR * weight_effort * ca.sumsqr((us - u_hover) / span)
    return ca.Function("ell_1", [xs, us, eys], [integrand])


def collocation_cost(nlp: NlpBuilder, tr: Transcription, model: PlanningModel, t_final: ca.MX, *, weight_effort: float,
                     weight_body_rate: float, weight_heading: float, weight_time: float,
                     heading_constraint: bool) -> ca.MX:
    """The objective (1, 1)::

        int_0^T [w_u sum_i ((T_i - T_h/4) / span)^2 + w_w |Omega|^2 / Omega_veh^2 + w_h (b_x . e_y)^2] dt + w_T T

    T_i the motor thrusts (the motor states, else the commands), T_h the hover thrust, span = T_max -
    T_min, Omega_veh the vehicle's body-rate limit; the heading term only without the heading constraint
    (w_h = 0 with it). With motor states the commands add COMMAND_EFFORT_FACTOR w_u sum_i ((u_i -
    T_h/4) / span)^2. The integral is the transcription's quadrature; the weights are per second.
    """
    ell = integrand_function(model, weight_effort=weight_effort, weight_body_rate=weight_body_rate,
                             weight_heading=weight_heading, heading_constraint=heading_constraint)

    def integrand_map(k):  # l(x, u) on k points, the heading parameter repeated
        ell_k = ell.map(k)
        return lambda x_, u_: ell_k(x_, u_, ca.repmat(nlp.e_y, 1, k))

    return tr.quadrature(integrand_map) + weight_time * t_final


def ipopt_options(config: Mapping[str, Any], extra: Mapping[str, Any]) -> tuple[dict, dict | None, dict | None]:
    """``nlpsol`` options: IPOPT with MUMPS on the expanded (SX) graph, from the ``ipopt_*`` settings of
    ``config`` (print_level, max_iter, tol, constr_viol_tol, compl_inf_tol, acceptable_tol,
    acceptable_iter, mu_strategy, mu_init) and ``extra`` (further IPOPT options, applied last).

    Returns (options, launch warm options, replan warm options). The warm ones put IPOPT in its
    warm-start mode (initial point and multipliers from a previous solution, bound pushes 1e-6, no MUMPS
    scaling): for a launch that starts from the previous launch's solution (None unless ``config`` has
    ``warm_start`` and ``warm_start_multipliers``), and for a replan, which also stops after
    ``replan_ipopt_max_iter`` iterations (None unless ``config`` has ``replan_warm_start``).
    """
    c = config
    opts = {
        "expand": True,
        "print_time": False,
        "ipopt": {
            "linear_solver": "mumps",
            "print_level": int(c["ipopt_print_level"]),
            "sb": "yes",
            "max_iter": int(c["ipopt_max_iter"]),
            "tol": float(c["ipopt_tol"]),
            "constr_viol_tol": float(c["ipopt_constr_viol_tol"]),
            "compl_inf_tol": float(c["ipopt_compl_inf_tol"]),
            "acceptable_tol": float(c["ipopt_acceptable_tol"]),
            "acceptable_iter": int(c["ipopt_acceptable_iter"]),
            "mu_strategy": str(c["ipopt_mu_strategy"]),
            "mu_init": float(c["ipopt_mu_init"]),
        },
    }
    opts["ipopt"].update(extra)

    def warm(max_iter: int) -> dict:
        w = {**opts, "ipopt": {**opts["ipopt"], "warm_start_init_point": "yes",
                               "warm_start_bound_push": 1e-6, "warm_start_mult_bound_push": 1e-6,
                               "warm_start_slack_bound_push": 1e-6,
                               # near the solution MUMPS's own scaling costs more than it saves
                               "mumps_permuting_scaling": 0, "mumps_scaling": 0, "max_iter": max_iter}}
        w["ipopt"].update(extra)
        return w

    launch_warm = warm(int(c["ipopt_max_iter"])) if c["warm_start"] and c["warm_start_multipliers"] else None
    replan_warm = (warm(min(int(c["ipopt_max_iter"]), int(c.get("replan_ipopt_max_iter", c["ipopt_max_iter"]))))
                   if c.get("replan_warm_start", False) else None)
    return opts, launch_warm, replan_warm


def _collocation_coefficients(tau: np.ndarray):
    """Lagrange collocation matrices for the points ``tau`` (tau[0] = 0): C[j, r] = dL_j/dtau at tau_r,
    D[j] = L_j(1), B[j] = int_0^1 L_j (the casadi direct_collocation example)."""
    d = len(tau) - 1
    cmat = np.zeros((d + 1, d + 1))
    dvec = np.zeros(d + 1)
    bvec = np.zeros(d + 1)
    for j in range(d + 1):
        p = np.poly1d([1.0])
        for r in range(d + 1):
            if r != j:
                p *= np.poly1d([1.0, -tau[r]]) / (tau[j] - tau[r])
        dvec[j] = p(1.0)
        dp = np.polyder(p)
        for r in range(d + 1):
            cmat[j, r] = dp(tau[r])
        bvec[j] = np.polyint(p)(1.0)
    return cmat, dvec, bvec
