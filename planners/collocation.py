"""Direct-collocation perching planner (``collocation``): full rigid-body optimal control to the perch.

The optimal control problem (the paper's eq. constrained_optimization) over the rigid-body model of
:mod:`perchbench.model` (in CasADi: :mod:`perchbench.model.casadi_backend`), the four motor thrusts as
controls, free final time T, to the target's surface (outward normal n, in-plane axes u and v:
:mod:`perchbench.problem.surface`; on the wall n = -x, u = y, v = z)::

    min  int_0^T [w_u sum_i ((T_i - T_h/4)/span)^2 + w_w |Omega|^2/Omega_max^2] dt + w_T T
    s.t. dx/dt = f(x, u),  x(0) = launch state,  b_x . e_y(psi0) = 0  (heading of the launch kept)
         p(T) = perch point,  b_z(T) = n  (b_x(T) = v with terminal_yaw = "fixed")
         -n . v(T) in [v_min, v_max],  |(u, v) . v(T)| <= v_t,  |Omega(T)| <= Omega_T,  T_coll(T) >= T_c
         n . (p(t) - p*) >= 0 (before the end),  z(t) >= floor_z + clearance,  |Omega(t)| <= (1 - m_w) Omega_max
         T_i(t) in [T_min + m span, T_max - m span],  T in [T_lo, T_hi]

transcribed by Hermite-Simpson collocation (default; separated form, states and controls at knots and
midpoints, controls quadratic on each interval) or Legendre collocation (casadi collocation points,
controls constant on each interval) on N intervals of length T/N. The NLP is built once in
:meth:`CollocationPlanner.setup` (its parts: :mod:`perchbench.planners.collocation_nlp`) with the launch
state and the target as NLP parameters; ``plan`` only calls IPOPT (MUMPS, ``expand=True``). The initial
guess is the ``minsnap`` plan mapped through differential flatness (attitude, body rates, motor thrusts)
or, with ``warm_start``, the previous solution. Details and measured figures: ``docs/collocation.md``.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import casadi as ca
import numpy as np

from perchbench.config import FRACTION, NON_NEGATIVE, POSITIVE, Range, setting
from perchbench.model import State, step
from perchbench.errors import UserInputError
from perchbench.flatness import flat_state
from perchbench.problem.launches import Launch, Target
from perchbench.planning import PlanFailed, Planner
from perchbench.rotations import from_quaternion, to_quaternion
from perchbench.trajectory import KnotReferences, PiecewisePolynomialTrajectory, hermite_matrix
from perchbench.problem.vehicle import Vehicle
from perchbench.planners import collocation_nlp as nlp_parts
from perchbench.planners import collocation_stages as stages
from perchbench.model import casadi_backend as casadi_model

METHODS = ("hermite-simpson", "legendre")


@dataclass(frozen=True)
class CollocationSettings:
    """The settings of ``collocation``: one field per key of ``collocation.toml`` (defaults, units and
    meaning there), with its type and allowed values. :class:`CollocationPlanner` checks what one field
    cannot say: ``duration_min_s < duration_max_s`` and ``launch_duration_min_s < duration_max_s``."""

    # transcription
    method: str = setting(choices=METHODS)
    hermite_simpson_form: str = setting(choices=("compressed", "separated"))
    intervals: int = setting(Range(2, 2000))
    legendre_degree: int = setting(Range(1, 9))
    duration_min_s: float = setting(POSITIVE)
    duration_max_s: float = setting(POSITIVE)
    launch_duration_min_s: float = setting(NON_NEGATIVE)
    # terminal constraints
    normal_speed_min_mps: float = setting(NON_NEGATIVE)
    normal_speed_max_mps: float = setting(POSITIVE)
    tangential_speed_max_mps: float = setting(NON_NEGATIVE)
    terminal_yaw: str = setting(choices=("fixed", "free"))
    terminal_body_rate_max_radps: float = setting(NON_NEGATIVE)
    terminal_thrust_min_weight: float = setting(NON_NEGATIVE)
    # path constraints
    wall_constraint: bool = setting()
    floor_clearance_m: float = setting(NON_NEGATIVE)
    thrust_margin: float = setting(Range(0.0, 0.5, high_open=True))
    body_rate_margin: float = setting(FRACTION)
    body_rate_max_radps: float = setting(POSITIVE)
    angular_acceleration_max_radps2: float = setting(NON_NEGATIVE)
    # planning model
    model_motor_time_constant_s: float = setting(NON_NEGATIVE)
    # cost
    weight_effort: float = setting(NON_NEGATIVE)
    weight_time: float = setting(NON_NEGATIVE)
    weight_body_rate: float = setting(NON_NEGATIVE)
    weight_heading: float = setting(NON_NEGATIVE)
    # heading
    heading_constraint: bool = setting()
    # the returned Trajectory
    trajectory_points_per_interval: int = setting(Range(1, 100))
    # initial guess
    warm_start: bool = setting()
    warm_start_fallback: bool = setting()
    guess_fixed_duration_fallback: bool = setting()
    warm_start_multipliers: bool = setting()
    replan_warm_start: bool = setting()
    replan_keeps_arrival: bool = setting()
    replan_ipopt_max_iter: int = setting(Range(1, 1_000_000))
    replan_intervals: int = setting(Range(0, 2000))
    replan_first_ipopt_max_iter: int = setting(Range(1, 1_000_000))
    replan_fix_first_command: bool = setting()
    replan_accept_feasible: bool = setting()
    replan_solution_tolerance: float = setting(POSITIVE)
    replan_dual_tolerance: float = setting(NON_NEGATIVE)
    replan_stop_time_s: float = setting(Range(0.0, 1e3))
    guess_terminal_jerk_zero: bool = setting()
    guess_segments: int = setting(Range(1, 50))
    guess_normal_speed_mps: float = setting(POSITIVE)
    guess_feasibility_margin: float = setting(Range(0.0, 0.5, high_open=True))  # minsnap's feasibility_margin
    guess_duration_scale: float = setting(POSITIVE)
    # NLP solver
    solver: str = setting(choices=("fatrop", "ipopt"))
    fatrop_max_iter: int = setting(Range(1, 1_000_000))
    fatrop_tol: float = setting(POSITIVE)
    fatrop_acceptable_tol: float = setting(POSITIVE)
    fatrop_acceptable_iter: int = setting(Range(0, 1_000_000))
    fatrop_constr_viol_tol: float = setting(POSITIVE)
    fatrop_mu_init: float = setting(POSITIVE)
    fatrop_print_level: int = setting(Range(0, 12))
    # IPOPT
    ipopt_max_iter: int = setting(Range(1, 1_000_000))
    ipopt_tol: float = setting(POSITIVE)
    ipopt_constr_viol_tol: float = setting(POSITIVE)
    ipopt_compl_inf_tol: float = setting(POSITIVE)
    ipopt_acceptable_tol: float = setting(POSITIVE)
    ipopt_acceptable_iter: int = setting(Range(0, 1_000_000))
    ipopt_mu_strategy: str = setting(choices=("monotone", "adaptive"))
    ipopt_mu_init: float = setting(POSITIVE)
    ipopt_print_level: int = setting(Range(0, 12))
    accept_acceptable: bool = setting()
    solution_tolerance: float = setting(POSITIVE)


@dataclass
class Solution:
    """The last solve (``CollocationPlanner.last_solution``).

    Attributes:
        duration_s: final time T.
        t_s: (K,) times of the state points (knots and collocation points / midpoints, increasing).
        states: (K, nx) states there (``casadi_model`` layout: p, v, q, Omega[, T_motors]).
        controls: (K, 4) motor commands there (the control parametrisation, right limits at knots).
        status: IPOPT return_status; iterations: IPOPT iterations; solve_time_s: wall time of the IPOPT call.
        cost: objective value; max_violation: largest constraint violation (own re-check).
        guess: "minsnap", "minsnap (fixed duration)", "warm", "warm (from the launch grid)" (a replan's
            first solve on the replans' grid), "minsnap (warm start: ...)" (fallback) or "minsnap (fixed
            duration) (minsnap plan: ...)" (``guess_fixed_duration_fallback``).
    """

    duration_s: float
    t_s: np.ndarray
    states: np.ndarray
    controls: np.ndarray
    status: str
    iterations: int
    solve_time_s: float
    cost: float
    max_violation: float
    guess: str
    method: str
    intervals: int
    knot_controls: np.ndarray  # HS: (N+1, 4) at knots; Legendre: (N, 4) per interval
    mid_controls: np.ndarray | None  # HS: (N, 4) at midpoints; Legendre: None
    heading_rad: float = 0.0  # psi0 kept along the plan (CollocationPlanner.launch_heading)

    def interval(self, t_s, side: str = "right") -> tuple[np.ndarray, np.ndarray]:
        """Interval index k (K,) and local s in [0, 1] of times (K,); at a knot, ``side`` picks the
        interval after it ("right") or before it ("left") (clipped to the first / last interval)."""
        t = np.atleast_1d(np.asarray(t_s, float))
        n = self.intervals
        h = self.duration_s / n
        x = t / h
        near = np.round(x)
        on_knot = np.abs(x - near) < 1e-9
        k = np.where(on_knot, near - (1 if side == "left" else 0), np.floor(x)).astype(int)
        k = np.clip(k, 0, n - 1)
        return k, np.clip(x - k, 0.0, 1.0)

    def control(self, t_s, side: str = "right") -> np.ndarray:
        """Motor commands (K, 4) at times (K,) from the collocation control parametrisation:
        Hermite-Simpson - the quadratic through knot, midpoint and knot of each interval; Legendre -
        constant per interval. ``side``: which interval a knot belongs to (see :meth:`interval`)."""
        k, s = self.interval(t_s, side)
        s = s[:, None]
        if self.method == "legendre":
            return self.knot_controls[k]
        u0, um, u1 = self.knot_controls[k], self.mid_controls[k], self.knot_controls[k + 1]
        return (2 * (s - 0.5) * (s - 1)) * u0 + (-4 * s * (s - 1)) * um + (2 * s * (s - 0.5)) * u1

    def control_derivatives(self, t_s, side: str = "right") -> tuple[np.ndarray, np.ndarray]:
        """First and second time derivatives (K, 4) of :meth:`control`."""
        k, s = self.interval(t_s, side)
        if self.method == "legendre":
            return np.zeros((len(k), 4)), np.zeros((len(k), 4))
        h = self.duration_s / self.intervals
        s = s[:, None]
        uk, um, u1 = self.knot_controls[k], self.mid_controls[k], self.knot_controls[k + 1]
        d1 = ((4 * s - 3) * uk + (4 - 8 * s) * um + (4 * s - 1) * u1) / h
        d2 = np.broadcast_to(4 * (uk - 2 * um + u1) / h ** 2, d1.shape).copy()
        return d1, d2


class CollocationPlanner(Planner):
    """Direct collocation + IPOPT; parameters in ``collocation.toml`` (see the module docstring)."""

    name: ClassVar[str] = "collocation"
    config_file: ClassVar[Path | None] = Path(__file__).with_name("collocation.toml")
    config_schema: ClassVar[type | None] = CollocationSettings
    extra_ipopt_options: ClassVar[dict] = {}
    """Further IPOPT options (experiments, e.g. ``{"print_timing_statistics": "yes"}``)."""

    def __init__(self, vehicle: Vehicle, target: Target, config: dict[str, Any] | None = None):
        super().__init__(vehicle, target, config)
        c = self.config
        where = f"planner '{self.name}'"
        if not float(c["duration_min_s"]) < float(c["duration_max_s"]):
            raise UserInputError(f"{where}: parameter 'duration_max_s' must be > duration_min_s = "
                                 f"{c['duration_min_s']}, got {c['duration_max_s']!r}")
        if not float(c["launch_duration_min_s"]) < float(c["duration_max_s"]):
            raise UserInputError(f"{where}: parameter 'launch_duration_min_s' must be < duration_max_s = "
                                 f"{c['duration_max_s']} (0 leaves only duration_min_s), got {c['launch_duration_min_s']!r}")
        if c["solver"] == "fatrop" and c["method"] != "hermite-simpson":
            raise UserInputError(f"{where}: solver = 'fatrop' needs method = 'hermite-simpson' (its stage form), "
                                 f"got method = {c['method']!r}")
        if int(c["replan_intervals"]) == 1:
            raise UserInputError(f"{where}: parameter 'replan_intervals' must be 0 (as intervals) or 2 .. 2000, got 1")
        self.model_vehicle = planning_model_vehicle(vehicle, float(c["model_motor_time_constant_s"]))
        self._ready = False
        self.last_solution: Solution | None = None
        self._previous: dict | None = None  # the last launch plan's solution (warm_start between launches)
        self._solver_name = "IPOPT"  # of the last solve
        self._dual_infeasibility = None  # () -> the last FATROP iterate's dual infeasibility

    # ------------------------------------------------------------------ build
    def setup(self) -> None:
        """Build the NLP and its IPOPT solvers once (launch state and target are NLP parameters): the
        launch grid on ``intervals`` and, when ``replan_intervals`` differs, the replans' grid beside it
        (:meth:`build_grid`)."""
        c = self.config
        v = self.model_vehicle
        self.method = str(c["method"])
        self.n = int(c["intervals"])
        self.nx = casadi_model.state_size(v)
        self.lag = v.motor_time_constant_s > 0
        self._outputs = casadi_model.outputs(v)
        self._outputs_maps = {}
        self._compressed = self.method == "hermite-simpson" and c["hermite_simpson_form"] == "compressed"
        self.u_lo, self.u_hi = nlp_parts.motor_command_bounds(v, float(c["thrust_margin"]))
        self.grid = self.build_grid(self.n, launches=True)
        n_replan = int(c["replan_intervals"]) or self.n
        self.replan_grid = self.grid if n_replan == self.n else self.build_grid(n_replan, launches=False)
        self.n_variables = self.grid.n_variables
        self.n_constraints = self.grid.n_constraints
        self._guess_planner = None
        self._previous = None
        self._ready = True
        self._make_guess_planner()  # its setup (toppra import, OSQP build) belongs to the build time

    def build_grid(self, n: int, launches: bool) -> nlp_parts.Grid:
        """The NLP on ``n`` intervals and its solvers: the free final time, the transcription of
        ``method``, path and terminal constraints, the cost and the solver options, each a function of
        :mod:`perchbench.planners.collocation_nlp`; the launches' warm-start solver only with
        ``launches``, the replans' one (iteration cap) on every grid, and on a replans' grid the solver
        of a flight's first replan there (normal mode, ``replan_first_ipopt_max_iter``)."""
        c = self.config
        v = self.model_vehicle
        model = nlp_parts.PlanningModel(
            vehicle=v, nx=self.nx, motor_states=self.lag, rhs=casadi_model.quaternion_rhs(v),
            rotation=casadi_model.rotation_from_quaternion,
            angular_acceleration=functools.partial(casadi_model.angular_acceleration, v))
        builder = nlp_parts.NlpBuilder(self.nx)
        t_final, hvec = nlp_parts.add_free_final_time(builder, n, float(c["duration_min_s"]),
                                                      float(c["duration_max_s"]))
        if self.method == "hermite-simpson":
            tr = nlp_parts.hermite_simpson(builder, model, hvec, compressed=self._compressed)
        else:
            tr = nlp_parts.legendre(builder, model, hvec, degree=int(c["legendre_degree"]))
        path = dict(body_rate_max_radps=self.body_rate_limit_radps,
                    angular_acceleration_max_radps2=float(c["angular_acceleration_max_radps2"]),
                    heading_constraint=bool(c["heading_constraint"]), surface_normal=self.target.normal,
                    surface_constraint=bool(c["wall_constraint"]))
        terminal = dict(
            normal_speed_min_mps=float(c["normal_speed_min_mps"]), normal_speed_max_mps=float(c["normal_speed_max_mps"]),
            tangential_speed_max_mps=float(c["tangential_speed_max_mps"]),
            terminal_body_rate_max_radps=float(c["terminal_body_rate_max_radps"]),
            terminal_thrust_min_n=float(c["terminal_thrust_min_weight"]) * v.mass_kg * v.gravity_mps2,
            fixed_yaw=c["terminal_yaw"] == "fixed", heading_constraint=bool(c["heading_constraint"]),
            surface_frame=self.target.surface.frame)
        weights = dict(weight_effort=float(c["weight_effort"]), weight_body_rate=float(c["weight_body_rate"]),
                       weight_heading=float(c["weight_heading"]), weight_time=float(c["weight_time"]),
                       heading_constraint=bool(c["heading_constraint"]))
        x_index, z_index = nlp_parts.add_path_constraints(builder, tr, model, command_bounds_n=(self.u_lo, self.u_hi), **path)
        nlp_parts.add_terminal_constraints(builder, tr, model, **terminal)
        cost = nlp_parts.collocation_cost(builder, tr, model, t_final, **weights)
        nlp = builder.finish()
        opts, launch_warm, replan_warm = nlp_parts.ipopt_options(c, self.extra_ipopt_options)
        problem = {"x": nlp.w, "f": cost, "g": nlp.g, "p": nlp.p}
        tag = f"collocation_{n}"
        staged = fatrop = fatrop_replan = fatrop_next = None
        if c["solver"] == "fatrop":  # the same NLP in stage order, FATROP's Riccati recursion
            staged = stages.hermite_simpson_stages(nlp, n, model, builder, compressed=self._compressed,
                                                   terminal=terminal, cost=weights, **path)
            staged_problem = {"x": staged.w, "f": staged.f, "g": staged.g, "p": staged.p}
            fatrop = ca.nlpsol(tag + "_fatrop", "fatrop", staged_problem, stages.fatrop_options(c, staged.structure))
            if c["replan_warm_start"]:  # the replans' caps, as IPOPT's: a flight's first replan on a replans' grid, the next
                cap = int(c["replan_ipopt_max_iter"] if launches else c["replan_first_ipopt_max_iter"])
                fatrop_replan = ca.nlpsol(tag + "_fatrop_replan", "fatrop", staged_problem, stages.fatrop_options(
                    c, staged.structure, max_iter=min(int(c["fatrop_max_iter"]), cap), warm=True))
                if not launches:
                    fatrop_next = ca.nlpsol(tag + "_fatrop_next_replan", "fatrop", staged_problem, stages.fatrop_options(
                        c, staged.structure, max_iter=min(int(c["fatrop_max_iter"]), int(c["replan_ipopt_max_iter"])),
                        warm=True))
        # IPOPT's warm-start mode, for the solves that start from a previous solution: a launch from the
        # previous launch's, a replan (with its iteration cap) from the flight's plan
        return nlp_parts.Grid(
            n=n, method=self.method, tau=tr.tau, nx=self.nx, nlp=nlp, x_index=x_index, z_index=z_index,
            solver=ca.nlpsol(tag, "ipopt", problem, opts),
            warm_solver=(None if launch_warm is None or not launches
                         else ca.nlpsol(tag + "_warm", "ipopt", problem, launch_warm)),
            replan_solver=None if replan_warm is None else ca.nlpsol(tag + "_replan", "ipopt", problem, replan_warm),
            first_replan_solver=(None if launches else ca.nlpsol(tag + "_first_replan", "ipopt", problem, {
                **opts, "ipopt": {**opts["ipopt"], "max_iter": min(int(c["ipopt_max_iter"]),
                                                                    int(c["replan_first_ipopt_max_iter"]))}})),
            staged=staged, fatrop_solver=fatrop, fatrop_replan_solver=fatrop_next or fatrop_replan,
            fatrop_first_replan_solver=fatrop_replan if fatrop_next is not None else None,
            g_fun=ca.Function("g", [nlp.w, nlp.p], [nlp.g]),
            mid_fun=ca.Function("xm", [nlp.w, nlp.p], [tr.mid_states]))

    # ------------------------------------------------------------------ helpers
    @property
    def launch_duration_min_s(self) -> float:
        """Lower bound on a launch plan's final time (s): the larger of ``duration_min_s`` and
        ``launch_duration_min_s``; replans keep ``duration_min_s``."""
        return max(float(self.config["duration_min_s"]), float(self.config["launch_duration_min_s"]))

    @property
    def body_rate_limit_radps(self) -> float:
        """The plan's body-rate bound (1 - body_rate_margin) min(body_rate_max_radps, vehicle's) (rad/s)."""
        c = self.config
        return (1 - float(c["body_rate_margin"])) * min(float(c["body_rate_max_radps"]),
                                                        self.vehicle.body_rate_max_radps)

    @staticmethod
    def launch_heading(launch: Launch) -> float:
        """Heading psi0 of the launch attitude in the paper's construction: e_y = (-sin psi, cos psi, 0) is
        horizontal and perpendicular to b_x, so psi0 = atan2(b_x . y, b_x . x). The plan keeps it (the
        heading constraint), and its Trajectory reports it as yaw_rad."""
        b_x = np.asarray(launch.rotation, float)[:, 0]
        return float(np.arctan2(b_x[1], b_x[0]))

    def launch_state(self, launch: Launch) -> np.ndarray:
        """The planner state at launch: p, v, q (w >= 0), Omega[, motors at hover thrust as the plant]."""
        x0 = np.concatenate([launch.position_m, launch.velocity_mps, to_quaternion(launch.rotation),
                             launch.body_rate_radps])
        if self.lag:
            x0 = np.concatenate([x0, np.full(4, self.model_vehicle.hover_thrust_n / 4)])
        return x0

    # ------------------------------------------------------------------ initial guess
    def _make_guess_planner(self) -> None:
        from perchbench.planners.minsnap import MinSnapPlanner

        if self._guess_planner is None:
            c = self.config
            self._guess_planner = MinSnapPlanner(self.vehicle, self.target, {
                "terminal_jerk_zero": bool(c["guess_terminal_jerk_zero"]),
                "segments": int(c["guess_segments"]),
                "normal_speed_mps": float(c["guess_normal_speed_mps"]),
                "feasibility_margin": float(c["guess_feasibility_margin"]),
            })
            self._guess_planner.setup()

    def _minsnap_plan(self, launch: Launch, fixed_duration: bool = False):
        """(plan, source): minsnap's plan for ``launch``, or its QP at a fixed duration where it plans none
        (a path to map) or where ``fixed_duration`` asks for it."""
        self._make_guess_planner()
        planned = None
        if not fixed_duration:
            try:
                planned = self._guess_planner.plan(launch)
            except PlanFailed:
                planned = None
        if planned is not None:
            return planned, "minsnap"
        t_guess = min(max(1.5, float(self.config["duration_min_s"])), float(self.config["duration_max_s"]))
        return self._guess_planner.solve_for_duration(launch, t_guess), "minsnap (fixed duration)"

    def flatness_guess(self, launch: Launch, grid: nlp_parts.Grid | None = None,
                       fixed_duration: bool = False) -> tuple[np.ndarray, str]:
        """The decision vector of ``grid`` (None: the launch grid) from the minsnap plan mapped through
        differential flatness (``fixed_duration``: from its QP at a fixed duration even where it plans)."""
        grid = self.grid if grid is None else grid
        plan, source = self._minsnap_plan(launch, fixed_duration)
        c = self.config
        t_plan = plan.duration
        duration = min(max(t_plan * float(c["guess_duration_scale"]), self.launch_duration_min_s),
                       float(c["duration_max_s"]))
        times = grid.point_times(duration)
        x0 = self.launch_state(launch)
        blocks = {"T": np.array([[duration]]), "H": np.full((1, grid.n), duration / grid.n)}
        # one flatness pass over every time any block needs, sorted (the quaternion sign is made
        # continuous along it, from the launch)
        scale = t_plan / duration
        t_all = np.unique(np.concatenate([[0.0]] + [times[k] for k in times]))
        smp = plan.sample(t_all * scale)
        fs = flat_state(self.vehicle, smp)
        q = to_quaternion(fs.attitude)
        dots = np.einsum("ij,ij->i", q[1:], q[:-1])
        sign = np.cumprod(np.concatenate([[1.0 if q[0] @ x0[6:10] >= 0 else -1.0], np.where(dots < 0, -1.0, 1.0)]))
        q = q * sign[:, None]
        motors = np.clip(fs.motor_thrust_n, self.u_lo, self.u_hi)
        states = np.concatenate([smp.position_m, smp.velocity_mps * scale, q, fs.body_rate_radps * scale], axis=1)
        if self.lag:
            states = np.concatenate([states, motors], axis=1)
        for k in times:
            if k not in grid.blocks:
                continue
            idx = np.clip(np.searchsorted(t_all, times[k] - 1e-12), 0, len(t_all) - 1)
            blocks[k] = (states[idx] if k.startswith("X") else motors[idx]).T
        return grid.pack(blocks), source

    # ------------------------------------------------------------------ plan
    def plan(self, launch: Launch) -> "CollocationTrajectory":
        """Solve the NLP for ``launch`` (IPOPT only; the NLP is built once) and return the plan as a
        :class:`CollocationTrajectory`; raise PlanFailed with the IPOPT status when it does not solve."""
        if not self._ready:
            self.setup()
        x0 = self.launch_state(launch)
        warm = None
        if self.config["warm_start"] and self._previous is not None:
            multipliers = ((self._previous["lam_x"], self._previous["lam_g"])
                           if self.config["warm_start_multipliers"] and self._previous["lam_x"] is not None else None)
            warm = (self._shifted_previous(x0), multipliers)
        traj = self._solve_from(launch, x0, warm)
        self._previous = traj.warm_start
        return traj

    def replan(self, state: np.ndarray, t_s: float, previous) -> "CollocationTrajectory":
        """The NLP from ``state`` during a flight. With ``replan_fix_first_command`` the first command is
        fixed to the previous plan's command at ``t_s`` (the state's motor entries when ``previous`` is
        not this planner's), so that the plan's acceleration does not jump where it takes over; off by
        default: from a state off the plan the NLP then rarely converges, and the trackers' switch offset
        keeps the command continuous anyway. With ``replan_keeps_arrival`` (default) the final time
        is fixed to the arrival time of ``previous`` (the free-final-time problem is flat in T, so a free
        replan drifts in its arrival); when no plan keeps it, the replan fails and the flight keeps its
        plan. A warm replan stops after ``replan_ipopt_max_iter`` iterations; with
        ``replan_accept_feasible`` (default) its iterate there is the new plan when it meets every
        constraint to ``replan_solution_tolerance`` (a feasible plan that is not yet optimal: the next replan
        continues from it, as in a real-time iteration scheme), else the replan fails (no cold retry:
        the flight has a plan). With
        ``replan_warm_start`` (default) and a previous plan of this planner, IPOPT starts from that plan's solution shifted in time: the plan's states and
        commands at ``t - t_s`` later (interpolated), its remaining duration, the difference between
        ``state`` and the shifted start faded out along the plan, and its multipliers, in IPOPT's
        warm-start mode. Without one it solves from the minsnap guess, as for a launch. Replans leave the
        launch-to-launch warm start (``warm_start``) alone.

        Replans solve the NLP on ``replan_intervals`` intervals (default 20; 0: the launch NLP's), built in
        :meth:`setup` beside the launch NLP: a replan's horizon is shorter than a launch's, and the KKT
        system of each IPOPT iteration about half the size. A flight's first replan there starts from
        the launch plan, whose multipliers belong to the other grid, so it runs IPOPT's normal mode from
        the shifted plan, within ``replan_first_ipopt_max_iter`` iterations; the next ones warm-start
        with their multipliers."""
        if not self._ready:
            self.setup()
        launch = Launch.from_state(-1, state)
        x0 = self.launch_state(launch)
        if self.lag:
            x0[13:17] = np.clip(state[18:22], self.u_lo, self.u_hi)  # the motors start at the thrusts commanded
        own = getattr(getattr(previous, "plan", previous), "warm_start", None)
        warm = None
        remaining = previous.duration - t_s
        grid = self.replan_grid
        if self.config["replan_warm_start"] and own is not None:
            shift = t_s - float(getattr(previous, "start_s", 0.0))
            # from a plan on this grid with its multipliers (warm-start mode, the replans' cap); from one on
            # the launch grid (the flight's first replan) the multipliers do not carry over: IPOPT's normal
            # mode from the shifted plan, up to replan_first_ipopt_max_iter iterations
            same_grid = own.get("grid", self.n) == grid.n
            warm = (self._time_shifted(own, shift, x0, grid),
                    (own["lam_x"], own["lam_g"]) if same_grid and own["lam_x"] is not None else None)
        c = self.config
        first = None
        if c["replan_fix_first_command"]:
            if own is not None:  # the previous plan's own commands there: its acceleration carries on
                first = own["solution"].control(np.array([t_s - float(getattr(previous, "start_s", 0.0))]))[0]
            else:
                first = np.asarray(state[18:22], float)
            first = np.clip(first, self.u_lo, self.u_hi)
        duration = remaining if c["replan_keeps_arrival"] else None
        if duration is not None and not float(c["duration_min_s"]) <= remaining <= float(c["duration_max_s"]):
            raise PlanFailed(f"{remaining:.3g} s to the previous arrival, outside [duration_min_s, duration_max_s]")
        # a replan that fails leaves the flight on its plan: no second, cold solve
        return self._solve_from(launch, x0, warm, duration_s=duration, first_command=first, fallback=False,
                                accept_feasible=bool(c["replan_accept_feasible"]),
                                tolerance=float(c["replan_solution_tolerance"]), grid=grid, replanning=True,
                                first_on_grid=own is not None and own.get("grid", self.n) != grid.n)

    def _solve_from(self, launch: Launch, x0: np.ndarray, warm, duration_s: float | None = None,
                    first_command: np.ndarray | None = None, fallback: bool = True,
                    accept_feasible: bool = False, tolerance: float | None = None,
                    grid: nlp_parts.Grid | None = None, replanning: bool = False,
                    first_on_grid: bool = False) -> "CollocationTrajectory":
        """Solve from launch state ``x0``; ``warm`` = (initial point, multipliers (lam_x, lam_g) or None),
        or None for the minsnap guess; ``duration_s``: the final time fixed (None: free);
        ``first_command``: (4,) the commands at t = 0 fixed (None: free); ``fallback``: a failed warm
        solve is repeated from the minsnap guess (with ``warm_start_fallback``), and a failed solve from the
        minsnap plan from its QP at a fixed duration (with ``guess_fixed_duration_fallback``); ``accept_feasible``: a
        solve stopped at its iteration cap returns its iterate when that meets every constraint to
        the tolerance (the Solution's status says so); ``tolerance``: the largest constraint violation
        accepted on re-evaluation (None: ``solution_tolerance``); ``grid``: the NLP to solve (None: the
        launch grid); ``replanning``: a warm start uses the replans' solver (its iteration cap);
        ``first_on_grid``: a replan from a plan of another grid (a flight's first replan there). The
        trajectory carries its solution (``warm_start``)."""
        grid = self.grid if grid is None else grid
        if float(self.target.distance_m(launch.position_m)) <= 0.0:
            raise PlanFailed(f"launch at {float(self.target.distance_m(launch.position_m)):.3g} m along the normal is "
                             "not in front of the surface")
        psi0 = self.launch_heading(launch)
        params = np.concatenate([x0, self.target.point_m, [self.target.floor_z_m], [-np.sin(psi0), np.cos(psi0)]])
        nlp = grid.nlp
        lbw, ubw = nlp.lbw.copy(), nlp.ubw.copy()
        lbw[grid.z_index] = self.target.floor_z_m + float(self.config["floor_clearance_m"])
        coordinate = nlp_parts.coordinate_axis(self.target.normal)
        if self.config["wall_constraint"] and coordinate is not None:  # n = sign e_k: a bound on coordinate k
            k, sign = coordinate
            if sign < 0:
                ubw[grid.x_index] = np.minimum(ubw[grid.x_index], self.target.point_m[k])
            else:
                lbw[grid.x_index] = np.maximum(lbw[grid.x_index], self.target.point_m[k])
        t_at, h_at = nlp.offsets["T"][0], nlp.offsets["H"][0]
        if duration_s is not None:
            lbw[t_at] = ubw[t_at] = duration_s
            lbw[h_at:h_at + grid.n] = ubw[h_at:h_at + grid.n] = duration_s / grid.n
        elif not replanning:
            lbw[t_at] = self.launch_duration_min_s
            lbw[h_at:h_at + grid.n] = self.launch_duration_min_s / grid.n
        if first_command is not None:
            u_at = nlp.offsets["Uk" if self.method == "hermite-simpson" else "U"][0]  # column 0: t = 0
            lbw[u_at:u_at + 4] = ubw[u_at:u_at + 4] = first_command
        args = {"p": params, "lbx": lbw, "ubx": ubw, "lbg": nlp.lbg, "ubg": nlp.ubg}
        solver = grid.solver
        if warm is not None:
            args["x0"] = warm[0]
            warm_solver = grid.replan_solver if replanning else grid.warm_solver
            if warm[1] is not None and warm_solver is not None:
                args.update(lam_x0=warm[1][0], lam_g0=warm[1][1])
                solver = warm_solver
            source = "warm"
            if warm[1] is None and replanning and grid.first_replan_solver is not None:
                solver, source = grid.first_replan_solver, "warm (from the launch grid)"
        else:
            args["x0"], source = self.flatness_guess(launch, grid)
        if grid.staged is not None:  # FATROP; IPOPT from the same point where it fails
            fatrop = grid.fatrop_solver
            if replanning and warm is not None:  # a flight's first replan on a replans' grid: its own cap
                first = first_on_grid and grid.fatrop_first_replan_solver is not None
                fatrop = (grid.fatrop_first_replan_solver if first else grid.fatrop_replan_solver) or fatrop
            sol, status, iters, ok = self._solve_staged(grid, fatrop, args, x0)
            if not ok and not (accept_feasible and status == "Maximum_Iterations_Exceeded"):
                spent = self._solve_time_s
                source = f"{source} (FATROP: {status} after {iters} iterations)"
                sol, status, iters, ok = self._solve(solver, args)
                self._solve_time_s += spent
        else:
            sol, status, iters, ok = self._solve(solver, args)
        if not ok and source == "warm" and fallback and self.config["warm_start_fallback"]:
            first = f"{status} after {iters} iterations"
            args = {k: a for k, a in args.items() if k not in ("lam_x0", "lam_g0")}
            args["x0"], source = self.flatness_guess(launch, grid)
            source = f"{source} (warm start: {first})"
            sol, status, iters, ok = self._solve(grid.solver, args)
        if not ok and source == "minsnap" and self.config["guess_fixed_duration_fallback"]:
            # from a minsnap plan that flips late and fast (a ceiling's) IPOPT may stall; its QP at a
            # fixed duration turns the thrust over a longer stretch
            first = f"{status} after {iters} iterations"
            args["x0"], source = self.flatness_guess(launch, grid, fixed_duration=True)
            source = f"{source} (minsnap plan: {first})"
            sol, status, iters, ok = self._solve(grid.solver, args)
        at_cap = accept_feasible and status == "Maximum_Iterations_Exceeded"
        if not ok and not at_cap:
            raise PlanFailed(f"{self._solver_name} {status} after {iters} iterations (guess: {source})")
        if at_cap and not ok:
            dual = self._last_dual_infeasibility()
            limit = float(self.config["replan_dual_tolerance"])
            if limit > 0 and not dual <= limit:
                raise PlanFailed(f"{self._solver_name} {status} after {iters} iterations with dual infeasibility {dual:.3g} > {limit:g}")
        w = np.asarray(sol["x"], float).ravel()
        g = np.asarray(grid.g_fun(w, params), float).ravel()
        viol = float(max(np.max(np.maximum(nlp.lbg - g, 0.0), initial=0.0),
                         np.max(np.maximum(g - nlp.ubg, 0.0), initial=0.0),
                         np.max(np.maximum(lbw - w, 0.0), initial=0.0),
                         np.max(np.maximum(w - ubw, 0.0), initial=0.0)))
        tol = float(self.config["solution_tolerance"] if tolerance is None else tolerance)
        if not np.isfinite(viol) or viol > tol:
            raise PlanFailed(f"{self._solver_name} {status} after {iters} iterations but constraint violation {viol:.3g} > {tol:g}")
        if not ok:  # stopped at the cap on a feasible iterate
            status = f"{status} (feasible iterate)"
        blocks = grid.unpack(w)
        if self._compressed:
            blocks["Xm"] = np.asarray(grid.mid_fun(w, params), float)
        duration = float(blocks["T"][0, 0])
        times = grid.point_times(duration)
        names = [k for k in times if k.startswith("X")]
        t_pts = np.concatenate([[0.0]] + [times[k] for k in names])
        x_pts = np.concatenate([x0[None]] + [blocks[k].T for k in names])
        if self.method == "hermite-simpson":
            knot_u, mid_u = blocks["Uk"].T, blocks["Um"].T
        else:
            knot_u, mid_u = blocks["U"].T, None
        self.last_solution = Solution(
            duration_s=duration, t_s=t_pts, states=x_pts, controls=np.zeros((len(t_pts), 4)), status=status,
            iterations=iters, solve_time_s=self._solve_time_s,
            cost=float(sol["f"]), max_violation=viol, guess=source, method=self.method, intervals=grid.n,
            knot_controls=knot_u, mid_controls=mid_u, heading_rad=psi0)
        order = np.argsort(t_pts, kind="stable")
        self.last_solution.t_s = t_pts[order]
        self.last_solution.states = x_pts[order]
        self.last_solution.controls = self.last_solution.control(self.last_solution.t_s)
        traj = self._trajectory(self.last_solution)
        multipliers = [None if sol[k] is None else np.asarray(sol[k], float).ravel() for k in ("lam_x", "lam_g")]
        traj.warm_start = {"grid": grid.n, "x": w, "x0": x0, "lam_x": multipliers[0], "lam_g": multipliers[1],
                           "solution": self.last_solution}
        return traj

    def _time_shifted(self, own: dict, shift_s: float, x0: np.ndarray, grid: nlp_parts.Grid) -> np.ndarray:
        """A solution ``own`` (a trajectory's ``warm_start``) moved ``shift_s`` later in time, on ``grid``: its
        remaining duration (within the duration bounds), every block's states and commands interpolated
        at ``shift_s`` plus the new point times (quaternions re-normalised), and the difference between
        ``x0`` and the shifted start (positions, velocities) faded out linearly along the plan."""
        sol: Solution = own["solution"]
        c = self.config
        duration = float(np.clip(sol.duration_s - shift_s, float(c["duration_min_s"]), float(c["duration_max_s"])))
        times = grid.point_times(duration)
        t_src = sol.t_s

        def at(values: np.ndarray, t: np.ndarray) -> np.ndarray:
            t = np.clip(t, t_src[0], t_src[-1])
            return np.stack([np.interp(t, t_src, values[:, j]) for j in range(values.shape[1])], axis=1)

        start = at(sol.states, np.array([shift_s]))[0]
        dx = x0[0:6] - start[0:6]
        blocks = {"T": np.array([[duration]]), "H": np.full((1, grid.n), duration / grid.n)}
        for name in grid.blocks:
            if name in blocks:
                continue
            if name.startswith("X"):
                x = at(sol.states, shift_s + times[name])
                x[:, 6:10] /= np.linalg.norm(x[:, 6:10], axis=1, keepdims=True)
                x[:, 0:6] += (1.0 - times[name] / duration)[:, None] * dx[None, :]
                blocks[name] = x.T
            else:
                blocks[name] = at(sol.controls, shift_s + times[name]).T
        return grid.pack(blocks)

    def _shifted_previous(self, x0: np.ndarray) -> np.ndarray:
        """The previous solution, its positions and velocities shifted by the difference of the launch
        states, faded out linearly in time (full at t = 0, none at the end): it then starts at this launch
        and still ends at the perch."""
        w = self._previous["x"].copy()
        dx = x0[0:6] - self._previous["x0"][0:6]
        duration = float(w[0])
        times = self.grid.point_times(duration)
        for name, (start, rows, cols) in self.grid.nlp.offsets.items():
            if name.startswith("X"):
                fade = 1.0 - times[name] / duration
                idx = start + np.arange(cols)[:, None] * rows + np.arange(6)[None, :]
                w[idx] += fade[:, None] * dx[None, :]
        return w

    def _last_dual_infeasibility(self) -> float:
        """The (scaled) dual infeasibility at the last iterate of the last solve (inf if unknown): IPOPT's,
        or FATROP's as IPOPT measures it (:func:`~perchbench.planners.collocation_stages.dual_infeasibility`)."""
        if self._dual_infeasibility is not None:
            return self._dual_infeasibility()
        values = (self.last_stats.get("iterations") or {}).get("inf_du") or []
        return float(values[-1]) if len(values) else float("inf")

    def _solve_staged(self, grid: nlp_parts.Grid, solver, args: dict, x0: np.ndarray):
        """One FATROP call on the stage-ordered NLP of ``grid`` from the block-ordered arguments ``args``
        (initial point, bounds, parameters): (solution in the block order, status, iterations, success).
        The solution carries no multipliers (IPOPT's warm-start mode does not take FATROP's)."""
        staged = grid.staged
        lbx, ubx = staged.bounds_from_grid(args["lbx"], args["ubx"])
        t0 = time.perf_counter()
        out = solver(x0=staged.from_grid(args["x0"], x0), p=args["p"], lbx=lbx, ubx=ubx, lbg=staged.lbg, ubg=staged.ubg)
        self._solve_time_s = time.perf_counter() - t0
        self._solver_name = "FATROP"
        stats = solver.stats()
        self.last_stats = stats
        iters = int(stats.get("iter_count", -1))
        ok = bool(stats.get("success", False))
        flag = int(stats.get("fatrop", {}).get("return_flag", -1))
        status = {0: "Solve_Succeeded", 1: "Maximum_Iterations_Exceeded"}.get(flag, f"FATROP return flag {flag}")
        w_staged = np.asarray(out["x"], float).ravel()
        self._dual_infeasibility = lambda: stages.dual_infeasibility(solver, w_staged, args["p"], out["lam_x"], out["lam_g"])
        return {"x": staged.to_grid(w_staged), "f": out["f"], "lam_x": None, "lam_g": None}, status, iters, ok

    def _solve(self, solver, args):
        """One IPOPT call: (solution, return_status, iterations, success)."""
        t0 = time.perf_counter()
        sol = solver(**args)
        self._solve_time_s = time.perf_counter() - t0
        self._dual_infeasibility = None
        self._solver_name = "IPOPT"
        stats = solver.stats()
        self.last_stats = stats
        status = str(stats.get("return_status", "unknown"))
        iters = int(stats.get("iter_count", -1))
        ok = bool(stats.get("success", False))
        if status == "Solved_To_Acceptable_Level" and not self.config["accept_acceptable"]:
            ok = False
        return sol, status, iters, ok

    # ------------------------------------------------------------------ trajectory
    def _trajectory(self, sol: Solution) -> "CollocationTrajectory":
        """The plan as a :class:`CollocationTrajectory`, with a, jerk and snap from the model
        (``casadi_model.outputs``) and the attitude, body-rate and thrust references at its points.

        Points: the solved knots, plus ``trajectory_points_per_interval - 1`` points inside every
        interval whose states come from integrating the model (RK4, the collocation control
        parametrisation) from the solved knot state; on 40 intervals the collocation points alone are too
        sparse for the flatness map to recover the plan's own motor thrusts between them. With Legendre
        collocation the controls jump at interior knots, so those are left out. The thrust derivatives
        come from the control parametrisation (Hermite-Simpson: the quadratic of each interval, the mean
        of both sides at a knot; Legendre: 0 inside an interval) or, with motor lag, from
        dT_i/dt = (u_i - T_i)/tau_m."""
        t, x = self._dense_points(sol)
        sides = {}
        for side in ("right", "left"):
            u = sol.control(t, side)
            u_dot, u_ddot = sol.control_derivatives(t, side)
            if self.lag:
                tau = self.model_vehicle.motor_time_constant_s
                m_dot = (u - x[:, 13:17]) / tau
                m_ddot = (u_dot - m_dot) / tau
            else:
                m_dot, m_ddot = u_dot, u_ddot
            if len(t) not in self._outputs_maps:  # mapped once per length (constant for a planner)
                self._outputs_maps[len(t)] = self._outputs.map(len(t))
            outs = self._outputs_maps[len(t)](x.T, u.T, m_dot.sum(axis=1)[None], m_ddot.sum(axis=1)[None])
            sides[side] = [np.asarray(o, float) for o in outs]
        right, left = sides["right"], sides["left"]
        r = right[0].reshape(3, len(t), 3).transpose(1, 0, 2)
        thrust = right[2].ravel()
        return CollocationTrajectory(t, x[:, 0:3], x[:, 3:6], (left[1].T, right[1].T), (left[3].T, right[3].T),
                                     (left[4].T, right[4].T), attitude=r, body_rate_radps=x[:, 10:13],
                                     thrust_n=thrust, yaw_rad=sol.heading_rad)

    def _dense_points(self, sol: Solution) -> tuple[np.ndarray, np.ndarray]:
        """Times (M,) and planner states (M, nx) of the trajectory's points (see ``_trajectory``)."""
        n, h = sol.intervals, sol.duration_s / sol.intervals
        sub = max(1, int(self.config["trajectory_points_per_interval"]))
        steps = 2  # RK4 steps per sub-segment
        knot_t = np.arange(n + 1) * h
        is_knot = np.abs(sol.t_s / h - np.round(sol.t_s / h)) < 1e-9
        knot_x = sol.states[is_knot]
        if sub == 1:
            ts, xs = sol.t_s, sol.states
        else:
            v = self.model_vehicle
            r = from_quaternion(knot_x[:-1, 6:10])
            motors = knot_x[:-1, 13:17] if self.lag else None
            state = State.make(knot_x[:-1, 0:3], knot_x[:-1, 3:6], r, knot_x[:-1, 10:13], motors)
            dt = h / (sub * steps)
            inner_t, inner_x = [], []
            for jj in range(1, sub):
                for kk in range(steps):
                    tau = ((jj - 1) * steps + kk + 0.5) * dt
                    u = sol.control(knot_t[:-1] + tau)
                    state = step(v, state, u, dt, "rk4")
                a = state.array
                xq = [a[:, 0:3], a[:, 3:6], to_quaternion(state.rotation), a[:, 15:18]]
                if self.lag:
                    xq.append(a[:, 18:22])
                inner_t.append(knot_t[:-1] + jj * sub ** -1 * h)
                inner_x.append(np.concatenate(xq, axis=1))
            ts = np.concatenate([knot_t] + inner_t)
            xs = np.concatenate([knot_x] + inner_x)
        order = np.argsort(ts, kind="stable")
        return ts[order], xs[order]

def planning_model_vehicle(vehicle: Vehicle, motor_time_constant_s: float) -> Vehicle:
    """The vehicle the OCP is written for: ``vehicle`` itself, or with ``motor_time_constant_s > 0`` a
    copy whose motors follow a first-order lag with that time constant (motor thrusts become states,
    the decision variables their commands)."""
    if motor_time_constant_s <= 0:
        return vehicle
    return vehicle.scaled(motor_time_constant_s=motor_time_constant_s)


class CollocationTrajectory(KnotReferences, PiecewisePolynomialTrajectory):
    """A plan through points t_0 = 0 < ... < t_M = T whose derivatives are those of the model.

    ``warm_start`` (set by the planner): the NLP solution it came from (decision vector, multipliers,
    :class:`Solution`), from which a replan of the same flight starts.

    Given at every point the model's acceleration, jerk and snap (each an array, or a pair of left and
    right limits where the controls have a kink or a jump), the acceleration on each segment is the
    quintic Hermite polynomial matching (a, j, s) from the right at its start and from the left at its
    end; velocity and position are its integrals from the launch (p_0, v_0). So v, a, jerk and snap are
    exact derivatives of one piecewise polynomial of degree 7, C1 in position and velocity at least,
    with the model's values at the points. A global quintic correction ``delta(t)`` with
    ``delta = delta' = delta'' = 0`` at t = 0, ``delta''(T) = 0`` and ``delta(T), delta'(T)`` equal to the
    solved end position and velocity minus the integrated ones (the transcription error, ~1e-5 m) makes
    the plan end exactly at the solved end state.

    (Interpolating the solved p, v together with the model's a, j by Hermite polynomials on intervals of
    ~10 ms would turn the O(h^4) inconsistency between them into a snap error of order delta_p / h^4,
    i.e. meaningless motor thrusts in the flatness map.)

    Attitude, body-rate and thrust references at the points are interpolated linearly (the attitude
    re-projected onto SO(3)), as in :class:`perchbench.trajectory.SampledTrajectory`.
    """

    warm_start: dict | None = None

    def __init__(self, t_s, position_m, velocity_mps, acceleration_mps2, jerk_mps3, snap_mps4=None,
                 attitude=None, body_rate_radps=None, thrust_n=None, yaw_rad: float = 0.0):
        t = np.asarray(t_s, float)
        p, v = np.asarray(position_m, float), np.asarray(velocity_mps, float)

        def sides(d):  # (left limits, right limits) at the points
            if isinstance(d, tuple):
                return np.asarray(d[0], float), np.asarray(d[1], float)
            d = np.asarray(d, float)
            return d, d

        derivs = [sides(acceleration_mps2), sides(jerk_mps3)]
        if snap_mps4 is not None:
            derivs.append(sides(snap_mps4))
        nd = len(derivs)
        h = np.diff(t)
        # acceleration: Hermite polynomial of degree 2 nd - 1 per segment, in tau = t - t_i, from the
        # right limits at its start and the left limits at its end
        scale = h[:, None, None] ** np.arange(nd)[None, None, :]
        ends = np.concatenate([np.stack([d[1][:-1] for d in derivs], -1) * scale,
                               np.stack([d[0][1:] for d in derivs], -1) * scale], axis=-1)  # (S, 3, 2 nd)
        c_a = (ends @ hermite_matrix(nd).T) / h[:, None, None] ** np.arange(2 * nd)[None, None, :]
        k = np.arange(2 * nd)
        c_v = c_a / (k + 1)  # velocity increment coefficients of tau^(k+1)
        c_p = c_a / ((k + 1) * (k + 2))  # position coefficients of tau^(k+2)
        hp = h[:, None, None] ** k[None, None, :]
        dv = np.sum(c_v * hp * h[:, None, None], axis=-1)
        v_knots = v[0] + np.concatenate([np.zeros((1, 3)), np.cumsum(dv, axis=0)])
        dp = v_knots[:-1] * h[:, None] + np.sum(c_p * hp * h[:, None, None] ** 2, axis=-1)
        p_knots = p[0] + np.concatenate([np.zeros((1, 3)), np.cumsum(dp, axis=0)])
        degree = 2 * nd + 1
        coeffs = np.zeros((len(h), 3, degree + 1))
        coeffs[:, :, 0] = p_knots[:-1]
        coeffs[:, :, 1] = v_knots[:-1]
        coeffs[:, :, 2:] = c_p
        # global correction delta(t) = sum_k d_k t^k (quintic), re-expanded about each segment start
        duration = float(t[-1])
        self.end_correction_m = p[-1] - p_knots[-1]
        self.end_correction_mps = v[-1] - v_knots[-1]
        rhs = np.stack([np.zeros(3), np.zeros(3), np.zeros(3), self.end_correction_m,
                        self.end_correction_mps * duration, np.zeros(3)])
        d_t = (hermite_matrix(3) @ rhs) / duration ** np.arange(6)[:, None]  # (6, 3), in t
        start = t[:-1]
        for kk in range(6):
            for jj in range(kk + 1):
                coeffs[:, :, jj] += math.comb(kk, jj) * start[:, None] ** (kk - jj) * d_t[kk][None, :]
        super().__init__(t, coeffs, np.full((len(h), 1), float(yaw_rad)))
        self.knot_t_s = t
        self.knot_attitude = None if attitude is None else np.asarray(attitude, float)
        self.knot_body_rate = None if body_rate_radps is None else np.asarray(body_rate_radps, float)
        self.knot_thrust = None if thrust_n is None else np.asarray(thrust_n, float)
