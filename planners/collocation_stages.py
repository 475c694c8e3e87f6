"""The collocation NLP ordered stage by stage, for FATROP (``solver = "fatrop"``).

FATROP (CasADi's ``nlpsol("fatrop")``) solves an NLP as an optimal control problem with a Riccati
recursion, which needs the NLP written as N + 1 stages: stage k has states s_k and controls c_k, the
stages are chained by dynamics *explicit in the next state*, ``s_{k+1} = F_k(s_k, c_k)``, and every
other constraint of stage k depends only on (s_k, c_k) (and the parameters). The variables are ordered
``s_0, c_0, s_1, c_1, ..., s_N`` and the constraint rows ``F_0, G_0, F_1, G_1, ..., G_N`` (G_k the
path constraints of stage k).

Hermite-Simpson collocation is implicit in x_{k+1} (the defect holds f(x_{k+1}, u_{k+1})), so the
stage form carries the next knot in the controls and the knot command and interval length in the
states (x = planner state, nx entries; u = motor commands; h = interval length)::

    s_k = (x_k, u_k, h_k)                      (nx + 5)
    c_k = (u_{k+1/2}, [x_{k+1/2}], x+_k, u+_k) (separated form: the midpoint state is a control)
    s_{k+1} = (x+_k, u+_k, h_k)                (the chain: an identity, explicit)
    G_k:  [x_{k+1/2} - (x_k + x+_k)/2 - h_k/8 (f(x_k, u_k) - f(x+_k, u+_k)) = 0]   (separated)
          x+_k - x_k - h_k/6 (f(x_k, u_k) + 4 f(x_{k+1/2}, u_{k+1/2}) + f(x+_k, u+_k)) = 0
          the path constraints at x_k (k >= 1) and x_{k+1/2}; at k = 0 also x_0 = launch state
    G_N:  the path constraints at x_N and the perch (terminal constraints)

with ``h_k`` the free final time carried per stage (T = N h_0). The cost is Simpson's rule per stage,
``h_k (l_k + 4 l_{k+1/2} + l+_k) / 6``, plus ``w_T N h_0``. This is the NLP of
:mod:`perchbench.planners.collocation_nlp` (the same points, constraints, bounds and cost) with the
knots x_1..x_{N-1} and their commands held twice, as ``x+_{k-1}`` and as ``x_k``, equal by the chain.
Legendre collocation (explicit: x_{k+1} = sum_j D_j x_{k,j}) is not written in stage form here.

A :class:`StagedNlp` maps to and from the decision vector of the block-ordered NLP (its ``Grid``), so
the planner builds guesses, sets per-solve bounds and reads solutions in one layout for both solvers,
and re-checks a FATROP solution against the block-ordered constraints.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any, Mapping

import casadi as ca
import numpy as np

from perchbench.planners import collocation_nlp as nlp_parts


@dataclass
class StagedNlp:
    """The stage-ordered NLP and its map to the block-ordered one (``grid``).

    Attributes:
        w: (n_w, 1) decision vector ``s_0, c_0, ..., s_N``; g: (n_g, 1) constraints ``F_0, G_0, ..., G_N``;
        f: (1, 1) cost; p: the block-ordered NLP's parameters.
        lbg, ubg: (n_g,) constraint bounds.
        structure: FATROP's manual structure ``{"N", "nx", "nu", "ng"}`` (lists of length N + 1).
        source: (n_w,) index into the block-ordered w of each staged variable; -1 for the launch state
            x_0 (a variable here, a parameter there).
        launch_slots: (nx,) positions of x_0 in the staged w.
        target: (n_w_grid,) index into the staged w of each block-ordered variable; scale: (n_w_grid,)
            its factor (N for the final time T = N h_0, else 1).
    """

    w: ca.MX
    g: ca.MX
    f: ca.MX
    p: ca.MX
    lbg: np.ndarray
    ubg: np.ndarray
    structure: dict[str, Any]
    source: np.ndarray
    launch_slots: np.ndarray
    target: np.ndarray
    scale: np.ndarray

    def from_grid(self, w_grid: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """Block-ordered w (n_w_grid,) and launch state x0 (nx,) -> staged w (n_w,)."""
        out = np.asarray(w_grid, float)[np.maximum(self.source, 0)]
        out[self.launch_slots] = x0
        return out

    def bounds_from_grid(self, lbw: np.ndarray, ubw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Block-ordered variable bounds -> staged ones (x_0 free: its equality row holds it)."""
        lo = np.asarray(lbw, float)[np.maximum(self.source, 0)]
        hi = np.asarray(ubw, float)[np.maximum(self.source, 0)]
        lo[self.launch_slots], hi[self.launch_slots] = -np.inf, np.inf
        return lo, hi

    def to_grid(self, w: np.ndarray) -> np.ndarray:
        """Staged w (n_w,) -> block-ordered w (n_w_grid,)."""
        return np.asarray(w, float)[self.target] * self.scale


def dual_infeasibility(solver, w: np.ndarray, p: np.ndarray, lam_x: np.ndarray, lam_g: np.ndarray) -> float:
    """The dual infeasibility of a FATROP iterate, as IPOPT's ``inf_du`` measures it (FATROP's stats do not
    carry it): ``max |grad f + J_g^T lam_g + lam_x| / s_d``, ``s_d = max(100, (|lam_g|_1 + |lam_x|_1) /
    (n_g + n_w)) / 100`` (IPOPT's scaling of the multipliers; its gradient-based NLP scaling left out).
    ``solver``: the ``nlpsol`` whose functions evaluate the gradient and the Jacobian; all vectors staged."""
    grad = np.asarray(solver.get_function("nlp_grad_f")(x=w, p=p)["grad_f_x"], float).ravel()
    jac = solver.get_function("nlp_jac_g")(x=w, p=p)["jac_g_x"]
    lam_x, lam_g = np.asarray(lam_x, float).ravel(), np.asarray(lam_g, float).ravel()
    residual = grad + np.asarray(jac.T @ lam_g, float).ravel() + lam_x
    s_d = max(100.0, (np.abs(lam_g).sum() + np.abs(lam_x).sum()) / max(len(lam_g) + len(lam_x), 1)) / 100.0
    return float(np.max(np.abs(residual), initial=0.0) / s_d)


class _StageRows:
    """The rows of one stage, with :class:`~perchbench.planners.collocation_nlp.NlpBuilder`'s ``con``
    and parameter attributes, so the terminal constraints of that module are added here unchanged."""

    def __init__(self, params: nlp_parts.NlpBuilder):
        self.x0, self.target, self.floor, self.e_y = params.x0, params.target, params.floor, params.e_y
        self.g: list[ca.MX] = []
        self.lbg: list[np.ndarray] = []
        self.ubg: list[np.ndarray] = []

    def con(self, expr, lo, hi) -> None:
        expr = ca.vec(expr)
        self.g.append(expr)
        self.lbg.append(np.broadcast_to(np.asarray(lo, float), (expr.shape[0],)).copy())
        self.ubg.append(np.broadcast_to(np.asarray(hi, float), (expr.shape[0],)).copy())

    @property
    def size(self) -> int:
        return int(sum(e.shape[0] for e in self.g))


def hermite_simpson_stages(nlp: nlp_parts.Nlp, n: int, model: nlp_parts.PlanningModel, params: nlp_parts.NlpBuilder, *,
                           compressed: bool, body_rate_max_radps: float, angular_acceleration_max_radps2: float,
                           heading_constraint: bool, surface_normal: np.ndarray, surface_constraint: bool,
                           terminal: Mapping[str, Any], cost: Mapping[str, Any]) -> StagedNlp:
    """The stage form (module docstring) of the block-ordered Hermite-Simpson NLP ``nlp`` on ``n``
    intervals, built over the same parameters (``params``, the NlpBuilder of ``nlp``) with the same path constraints (the arguments of
    :func:`~perchbench.planners.collocation_nlp.add_path_constraints`), terminal constraints
    (``terminal``: the keyword arguments of ``add_terminal_constraints``) and cost (``cost``: those of
    ``collocation_cost`` but ``t_final``). Variable bounds come from ``nlp``'s through
    :meth:`StagedNlp.bounds_from_grid`."""
    nx = model.nx
    offsets = nlp.offsets
    f = model.rhs
    point = nlp_parts.point_constraint_functions(model, angular_acceleration_max_radps2)
    ell = nlp_parts.integrand_function(model, **{k: cost[k] for k in (
        "weight_effort", "weight_body_rate", "weight_heading", "heading_constraint")})
    coordinate = nlp_parts.coordinate_axis(surface_normal)

    def index(name: str, col: int, rows: int) -> np.ndarray:
        start, r, _ = offsets[name]
        return start + col * r + np.arange(rows)

    w_parts: list[ca.MX] = []
    source: list[np.ndarray] = []
    stages: list[_StageRows] = []
    chains: list[ca.MX] = []
    nxs, nus = [], []
    cost_terms = []
    h_index = offsets["H"][0]

    def path_point(rows: _StageRows, x, u, with_rate: bool, with_surface: bool) -> None:
        """The path constraints at one state point (x, its command u)."""
        if with_rate:
            rows.con(point["rate_sq"](x), -np.inf, body_rate_max_radps ** 2)
        if angular_acceleration_max_radps2 > 0:
            rows.con(point["accel_sq"](x, u), -np.inf, 1.0)
        if heading_constraint and with_rate:
            rows.con(point["heading"](x, params.e_y), 0, 0)
        if with_surface and coordinate is None and surface_constraint:
            rows.con(nlp_parts.along(x[0:3] - params.target, surface_normal), 0.0, np.inf)

    state = None  # (x_k, u_k, h_k) of the stage being built
    for k in range(n + 1):
        x_k = ca.MX.sym(f"x{k}", nx)
        u_k = ca.MX.sym(f"u{k}", 4)
        h_k = ca.MX.sym(f"h{k}")
        s_k = ca.vertcat(x_k, u_k, h_k)
        if state is not None:
            chains.append(s_k - state)  # s_k = (x+_{k-1}, u+_{k-1}, h_{k-1})
        w_parts.append(s_k)
        source += [np.full(nx, -1) if k == 0 else index(nlp_parts.KNOTS, k - 1, nx),
                   index("Uk", k, 4), np.array([h_index + min(k, n - 1)])]
        nxs.append(nx + 5)
        rows = _StageRows(params)
        if k == 0:
            rows.con(x_k - params.x0, 0, 0)
        if k == n:  # the end knot: its path constraints (no surface bound there) and the perch
            path_point(rows, x_k, u_k, with_rate=True, with_surface=False)
            nlp_parts.add_terminal_constraints(rows, SimpleNamespace(end_state=x_k, end_control=u_k), model, **terminal)
            nus.append(0)
            stages.append(rows)
            break
        u_m = ca.MX.sym(f"um{k}", 4)
        x_n = ca.MX.sym(f"xn{k}", nx)
        u_n = ca.MX.sym(f"un{k}", 4)
        f_k, f_n = f(x_k, u_k), f(x_n, u_n)
        x_interp = 0.5 * (x_k + x_n) + (h_k / 8) * (f_k - f_n)
        if compressed:
            x_m, controls = x_interp, [u_m, x_n, u_n]
            source += [index("Um", k, 4), index(nlp_parts.KNOTS, k, nx), index("Uk", k + 1, 4)]
        else:
            x_m = ca.MX.sym(f"xm{k}", nx)
            controls = [u_m, x_m, x_n, u_n]
            source += [index("Um", k, 4), index("Xm", k, nx), index(nlp_parts.KNOTS, k, nx), index("Uk", k + 1, 4)]
            rows.con(x_m - x_interp, 0, 0)
        w_parts += controls
        nus.append(int(sum(c.shape[0] for c in controls)))
        rows.con(x_n - x_k - (h_k / 6) * (f_k + 4 * f(x_m, u_m) + f_n), 0, 0)
        if k == 0:  # the launch: only the angular-acceleration bound
            if angular_acceleration_max_radps2 > 0:
                rows.con(point["accel_sq"](x_k, u_k), -np.inf, 1.0)
        else:
            path_point(rows, x_k, u_k, with_rate=True, with_surface=True)
        path_point(rows, x_m, u_m, with_rate=True, with_surface=not compressed)  # (as the block form: variables only)
        cost_terms.append(h_k * (ell(x_k, u_k, params.e_y) + 4 * ell(x_m, u_m, params.e_y)
                                 + ell(x_n, u_n, params.e_y)) / 6)
        stages.append(rows)
        state = ca.vertcat(x_n, u_n, h_k)
    h_0 = w_parts[0][nx + 4]
    total_cost = ca.sum1(ca.vertcat(*cost_terms)) + float(cost["weight_time"]) * n * h_0

    g_parts, lbg, ubg, ngs = [], [], [], []
    for k, rows in enumerate(stages):  # F_k (the chain to stage k + 1) before G_k
        if k < n:
            g_parts.append(chains[k])
            lbg.append(np.zeros(nx + 5))
            ubg.append(np.zeros(nx + 5))
        g_parts += rows.g
        lbg += rows.lbg
        ubg += rows.ubg
        ngs.append(rows.size)
    source_all = np.concatenate(source).astype(int)
    # back to the block order: the first staged copy of every block variable; T = N h_0
    n_grid = int(nlp.w.shape[0])
    target = np.full(n_grid, -1)
    for staged, original in reversed(list(enumerate(source_all))):
        if original >= 0:
            target[original] = staged
    scale = np.ones(n_grid)
    t_at = offsets["T"][0]
    target[t_at], scale[t_at] = int(np.flatnonzero(source_all == h_index)[0]), float(n)
    if np.any(target < 0):
        raise AssertionError("the stage form misses variables of the block-ordered NLP")
    return StagedNlp(
        w=ca.vertcat(*w_parts), g=ca.vertcat(*g_parts), f=total_cost, p=params.params,
        lbg=np.concatenate(lbg), ubg=np.concatenate(ubg),
        structure={"N": n, "nx": nxs, "nu": nus, "ng": ngs}, source=source_all,
        launch_slots=np.arange(nx), target=target, scale=scale)


def fatrop_options(config: Mapping[str, Any], structure: Mapping[str, Any], max_iter: int | None = None,
                   warm: bool = False) -> dict:
    """``nlpsol("fatrop")`` options: the manual stage structure, the expanded (SX) graph, and FATROP's
    tolerances from the ``fatrop_*`` settings of ``config`` (``max_iter`` overrides the iteration cap);
    ``warm``: from a previous solution (bound push and fraction 1e-6: the point is kept where it is)."""
    c = config
    inner = {
        "print_level": int(c["fatrop_print_level"]),
        "max_iter": int(c["fatrop_max_iter"] if max_iter is None else max_iter),
        "tol": float(c["fatrop_tol"]),
        "tol_acceptable": float(c["fatrop_acceptable_tol"]),
        "constr_viol_tol": float(c["fatrop_constr_viol_tol"]),
        "acceptable_iter": int(c["fatrop_acceptable_iter"]),
        "mu_init": float(c["fatrop_mu_init"]),
    }
    if warm:  # the initial point is kept near its bounds
        inner.update(bound_push=1e-6, bound_frac=1e-6)
    return {"expand": True, "print_time": False, "structure_detection": "manual",
            "N": int(structure["N"]), "nx": list(structure["nx"]), "nu": list(structure["nu"]),
            "ng": list(structure["ng"]), "fatrop": inner}
