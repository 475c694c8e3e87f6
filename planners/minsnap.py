"""Minimum-snap perching planner (``minsnap``).

Per axis a piecewise polynomial of degree 7 (one segment by default) from the launch state to the
perch, minimising the integral of |snap|^2, solved as a QP with OSQP; the duration is the shortest one
whose plan passes :func:`perchbench.feasibility.check_feasibility` with the configured margin, searched
upward from a toppra time-optimal lower bound. The math and the search are in ``docs/minsnap.md``.

:class:`MinSnapPlanner` reads the parameters and composes the pieces, each in its own module:

* :mod:`perchbench.planners.minsnap_qp`: the QP in normalised time (cost, equality and inequality
  rows, the closed-form KKT map, the OSQP problem built once) and the segment layout;
* :mod:`perchbench.planners.minsnap_feasibility`: the vectorised feasibility slack of many plans;
* :mod:`perchbench.planners.minsnap_duration`: the lower bound (kinematic, toppra) and the search.

The returned plan is the QP's optimum at the chosen duration: the closed form (the equality-constrained
KKT solution) where it meets every inequality row, which it then is exactly, else the optimum of the
``qp_solver`` (DAQP on the null space of the equality rows by default, or OSQP).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perchbench.config import NON_NEGATIVE, POSITIVE, Range, setting
from perchbench.errors import UserInputError
from perchbench.problem.launches import Launch, Target
from perchbench.planners.minsnap_duration import (
    BoundSettings,
    DurationSearch,
    LowerBound,
    PathFunction,
    SearchSettings,
    SearchStats,
)
from perchbench.planners.minsnap_feasibility import FastFeasibility, FeasibilityLimits, evaluate_normalised
from perchbench.planners.minsnap_qp import (
    DEGREE,
    END_ORDERS,
    N_COEFFS,
    START_ORDERS,
    QP_SOLVERS,
    MinSnapQP,
    QPSettings,
    SolveStatus,
    SegmentLayout,
    _Problem,
    derivative_factors,
    derivative_row,
    snap_cost,
    snap_cost_matrix,
)
from perchbench.planning import PlanFailed, Planner
from perchbench.trajectory import PiecewisePolynomialTrajectory
from perchbench.problem.vehicle import Vehicle

__all__ = ["DEGREE", "N_COEFFS", "MinSnapPlanner", "PlanInfo", "derivative_factors", "derivative_row",
           "snap_cost", "snap_cost_matrix"]


# ------------------------------------------------------------------------------------ settings
@dataclass(frozen=True)
class MinSnapSettings:
    """The settings of ``minsnap``: one field per key of ``minsnap.toml`` (defaults, units and meaning
    there), with its type and allowed values. :meth:`MinSnapPlanner._read_config` checks what one field
    cannot say: ``duration_max_s > duration_min_s`` and ``segment_fractions`` (empty, or one positive
    number per segment)."""

    normal_speed_mps: float = setting(POSITIVE)
    horizontal_decel_mps2: float = setting(NON_NEGATIVE)
    overhang_doubling_deg: float = setting(POSITIVE)
    thrust_turn: bool = setting()
    thrust_turn_min_weight: float = setting(Range(0.0, 1.0))
    thrust_turn_start: float = setting(Range(0.0, 1.0, high_open=True))
    thrust_turn_durations_s: list[float] = setting(POSITIVE, any_length=True)
    overhang_segments: int = setting(Range(0, None))
    overhang_body_rate_max_radps: float = setting(POSITIVE)
    terminal_jerk_zero: bool = setting()
    segments: int = setting(Range(1, None))
    segment_fractions: list[float] = setting()
    wall_constraint: bool = setting()
    wall_clearance_m: float = setting(NON_NEGATIVE)
    wall_clearance_ramp: float = setting(Range(0.0, 1.0, low_open=True))
    floor_constraint: bool = setting()
    floor_clearance_m: float = setting(NON_NEGATIVE)
    constraint_samples_per_segment: int = setting(Range(1, None))
    feasibility_margin: float = setting(Range(0.0, 0.5, high_open=True))
    body_rate_max_radps: float = setting(POSITIVE)
    feasibility_dt_s: float = setting(POSITIVE)
    replan_keeps_arrival: bool = setting()
    duration_min_s: float = setting(POSITIVE)
    duration_max_s: float = setting(POSITIVE)
    search_growth: float = setting(Range(1.0, None, low_open=True))
    search_batch: int = setting(Range(1, None))
    refine_points: int = setting(Range(1, None))
    duration_tolerance: float = setting(POSITIVE)
    use_toppra: bool = setting()
    toppra_gridpoints: int = setting(Range(2, None))
    toppra_path: str = setting(choices=("analytic", "spline"))
    toppra_arclength_samples: int = setting(Range(4, None))
    toppra_reference_duration_s: float = setting(NON_NEGATIVE)
    qp_solver: str = setting(choices=QP_SOLVERS)
    osqp_eps_abs: float = setting(POSITIVE)
    osqp_eps_rel: float = setting(POSITIVE)
    osqp_max_iter: int = setting(Range(1, None))
    osqp_polish: bool = setting()
    osqp_check_termination: int = setting(Range(1, None))
    osqp_warm_start: bool = setting()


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
        qp_status, qp_iterations: how the returned plan was solved (``closed form`` and 0 where no
            inequality row is active, else the ``qp_solver``'s status and iterations).
        inequalities_active: the final solution differs from the equality-constrained closed form.
        turn_duration_s: the thrust turn's length (s) of the plan, or 0 (no turn, or one from
            ``thrust_turn_start``).
    """

    duration_s: float
    lower_bound_s: float
    lower_bound_source: str
    reference_duration_s: float
    bracket_s: tuple[float, float] | None
    candidates: int
    passes: int
    qp_status: str
    qp_iterations: int
    inequalities_active: bool
    turn_duration_s: float = 0.0


# ------------------------------------------------------------------------------------ planner
class MinSnapPlanner(Planner):
    """Minimum-snap planner; parameters and defaults in ``minsnap.toml``, method in ``docs/minsnap.md``.

    After :meth:`plan`, ``last_info`` (:class:`PlanInfo`) says how the duration was chosen; after
    :meth:`solve_for_duration`, ``last_osqp`` is OSQP's result.
    """

    name = "minsnap"
    config_file = Path(__file__).with_suffix(".toml")
    config_schema = MinSnapSettings

    def __init__(self, vehicle: Vehicle, target: Target, config: dict | None = None):
        super().__init__(vehicle, target, config)
        cap = float(self.config["body_rate_max_radps"])
        if self._thrust_turn:
            cap = float(self.config["overhang_body_rate_max_radps"])
        if cap < vehicle.body_rate_max_radps:
            # plans are checked against the tighter of the vehicle's limit and this cap
            self.vehicle = dataclasses.replace(vehicle, body_rate_max_radps=cap)
        self._read_config()
        self._ready = False
        self.last_info: PlanInfo | None = None

    # ---------------------------------------------------------------- configuration
    def _read_config(self) -> None:
        """The checks across settings (the schema has checked each one) and the segment layout."""
        c = self.config
        where = f"planner '{self.name or 'minsnap'}'"

        def bad(key, rule):
            raise UserInputError(f"{where}: parameter '{key}' must be {rule}, got {c[key]!r}")

        if c["duration_max_s"] <= c["duration_min_s"]:
            bad("duration_max_s", f"> duration_min_s = {c['duration_min_s']}")
        segments = int(c["segments"])
        fractions = c["segment_fractions"]
        if self._thrust_turn and int(c["overhang_segments"]) > 0:  # the layout past the vertical
            segments, fractions = int(c["overhang_segments"]), []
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
        self.layout = SegmentLayout.from_fractions(w)
        turns = [float(t) for t in c["thrust_turn_durations_s"]]  # positive: the schema checked them
        self._turn_durations = turns if self._thrust_turn and turns else [0.0]
        """The turn lengths to try, in order (s); [0.0]: one try, the turn from ``thrust_turn_start`` (or no turn)."""

    # ---------------------------------------------------------------- set-up (once)
    def setup(self) -> None:
        """Build the QP (P, A, bounds), its KKT map, the OSQP problem, the feasibility limits and the
        toppra objects; once."""
        c = self.config
        self._qp = MinSnapQP(self.layout, QPSettings(
            terminal_jerk_zero=bool(c["terminal_jerk_zero"]),
            samples_per_segment=int(c["constraint_samples_per_segment"]),
            wall=bool(c["wall_constraint"]), surface_point_m=np.asarray(self.target.point_m, float),
            surface_normal=self.target.normal,
            floor=bool(c["floor_constraint"]), floor_min_z_m=float(self.target.floor_z_m + c["floor_clearance_m"]),
            eps_abs=float(c["osqp_eps_abs"]), eps_rel=float(c["osqp_eps_rel"]), max_iter=int(c["osqp_max_iter"]),
            polish=bool(c["osqp_polish"]), check_termination=int(c["osqp_check_termination"]),
            solver=str(c["qp_solver"]),
            thrust_turn=self._thrust_turn, incline_rad=math.radians(float(self.target.surface.incline_deg)),
            heading_axis=self._heading_axis(), thrust_turn_min_mps2=self.turn_thrust_min_mps2,
            gravity_mps2=self.vehicle.gravity_mps2, thrust_turn_start=float(c["thrust_turn_start"]),
            wall_clearance_m=float(c["wall_clearance_m"]), wall_clearance_ramp=float(c["wall_clearance_ramp"]),
        ))
        v = self.vehicle
        self._limits = FeasibilityLimits.from_vehicle(v, float(c["feasibility_margin"]), float(c["feasibility_dt_s"]))
        self._feasibility = FastFeasibility(self.layout, self._limits, math.radians(self.target.surface.yaw_deg))
        t_min, t_max = float(c["duration_min_s"]), float(c["duration_max_s"])
        self._bound = LowerBound(BoundSettings(
            use_toppra=bool(c["use_toppra"]), gridpoints=int(c["toppra_gridpoints"]),
            arclength_samples=int(c["toppra_arclength_samples"]), path=str(c["toppra_path"]),
            reference_duration_s=float(c["toppra_reference_duration_s"]), duration_min_s=t_min, duration_max_s=t_max,
        ), 4 * self._limits.motor_hi_n, v.mass_kg, v.gravity_mps2, math.radians(self.target.surface.yaw_deg))
        self._search = DurationSearch(self._qp, self._feasibility.slack, SearchSettings(
            duration_min_s=t_min, duration_max_s=t_max, growth=float(c["search_growth"]),
            batch=int(c["search_batch"]), tolerance=float(c["duration_tolerance"]),
            refine_points=int(c["refine_points"]),
        ))
        self._ready = True

    @property
    def _past_vertical(self) -> bool:
        """Whether the surface's normal points below the horizontal (incline > 90 deg)."""
        return float(self.target.surface.incline_deg) > 90.0

    @property
    def _thrust_turn(self) -> bool:
        """Whether the thrust-turn rows are in the QP: with ``thrust_turn``, past a vertical surface where
        the grown end thrust is beyond the motors (:attr:`perch_thrust_mps2`)."""
        return bool(self.config["thrust_turn"]) and self._past_vertical and self._grown_thrust_mps2() is None

    def _grown_thrust_mps2(self) -> float | None:
        """The end thrust grown past a vertical surface, or None where the motors (less the feasibility
        margin) cannot give it."""
        a_h = float(self.config["horizontal_decel_mps2"])
        grown = a_h * (1.0 + (float(self.target.surface.incline_deg) - 90.0) / float(self.config["overhang_doubling_deg"]))
        margin = float(self.config["feasibility_margin"])
        v = self.vehicle
        most = 4 * (v.thrust_max_n - margin * (v.thrust_max_n - v.thrust_min_n)) / v.mass_kg  # the motors' with margin
        return grown if grown <= most else None

    @property
    def turn_thrust_min_mps2(self) -> float:
        """f_min of the thrust-turn rows (m/s^2): the least collective thrust the feasibility check
        allows (every motor at ``T_min + margin (T_max - T_min)``), per unit mass, plus
        ``thrust_turn_min_weight`` g."""
        v, margin = self.vehicle, float(self.config["feasibility_margin"])
        least = 4 * (v.thrust_min_n + margin * (v.thrust_max_n - v.thrust_min_n)) / v.mass_kg
        return least + float(self.config["thrust_turn_min_weight"]) * v.gravity_mps2

    def _heading_axis(self) -> np.ndarray:
        """h (3,): the horizontal direction the thrust turns through, the normal's heading."""
        h = math.radians(float(self.target.surface.heading_deg))
        return np.array([math.cos(h), math.sin(h), 0.0])

    # ---------------------------------------------------------------- boundary conditions
    def boundary_conditions(self, launch: Launch) -> tuple[np.ndarray, np.ndarray]:
        """Start (4, 3): p, v, a, j at launch; end (3, 3): p, v, a at the perch (SI units).

        a0 = g R e3 - g z (hover thrust along the launch thrust axis); j0 = g R (Omega x e3) (steady
        thrust, the launch body rates turning the thrust axis: zero for the paper's launches).
        End: the perch point, ``-v_n n`` (into the surface), ``a_h n - g z`` (the thrust along the outward
        normal n); on the wall (v_n, 0, 0) and (-a_h, 0, -g). Past a vertical surface (incline i > 90 deg)
        the thrust must turn past the horizontal on the way, and with the wall's a_h the min-snap path
        turns it close to zero thrust (0 of 100 held-out launches plan at 120 deg): there a_h grows to
        ``a_h (1 + (i - 90) / overhang_doubling_deg)`` where the motors (less the feasibility margin) can
        give that thrust, and stays a_h where they cannot (the default vehicle at 150 and 180 deg). There,
        with ``thrust_turn``, the QP's thrust-turn rows (:mod:`~perchbench.planners.minsnap_qp`) keep the
        thrust within 90 deg of a direction turning from up onto the normal over the last tau seconds of
        the plan (the first of ``thrust_turn_durations_s`` that plans; with none, over the last
        ``1 - thrust_turn_start`` of it), on ``overhang_segments`` segments, under the body-rate cap
        ``overhang_body_rate_max_radps``.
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
        n = self.target.normal
        end[1] = self.config["normal_speed_mps"] * (0.0 - n)
        end[2] = self.perch_thrust_mps2 * n
        end[2, 2] -= g
        return start, end

    @property
    def perch_thrust_mps2(self) -> float:
        """The specific thrust a_h at the perch (m/s^2): ``horizontal_decel_mps2``, grown past a vertical
        surface (:meth:`boundary_conditions`)."""
        a_h = float(self.config["horizontal_decel_mps2"])
        if not self._past_vertical:
            return a_h
        grown = self._grown_thrust_mps2()
        return a_h if grown is None else grown

    # ---------------------------------------------------------------- pieces, by launch
    def _problem(self, start: np.ndarray, end: np.ndarray) -> _Problem:
        """The QP data of one launch (start (4, 3), end (3, 3), as from :meth:`boundary_conditions`)."""
        return self._qp.problem(start, end)

    def _closed_form(self, prob: _Problem, durations) -> tuple[np.ndarray, np.ndarray]:
        """Equality-constrained optimum (K, n) at K durations and whether it meets every inequality row."""
        return self._qp.closed_form(prob, durations)

    def _slack(self, coef: np.ndarray, durations) -> np.ndarray:
        """Feasibility slack (K,) of K plans (K, n) at K durations: >= 0 where the plan passes."""
        return self._feasibility.slack(coef, durations)

    def _trajectory(self, coef: np.ndarray, duration: float) -> PiecewisePolynomialTrajectory:
        """Normalised coefficients (n,) -> the plan in seconds."""
        return self.layout.trajectory(coef, duration, math.radians(self.target.surface.yaw_deg))

    def _path_at(self, prob: _Problem):
        """t_ref -> the closed-form min-snap path of duration t_ref, as ``path(u, order)``: d^order p /
        du^order (K, 3) at normalised times u (K,)."""

        def path_at(t_ref: float) -> PathFunction:
            coef = self._qp.closed_form(prob, [t_ref])[0][0]

            def path(u, order):
                return evaluate_normalised(coef, u, order, self.layout)

            return path

        return path_at

    # ---------------------------------------------------------------- lower bound
    def toppra_duration(self, prob: _Problem, start: np.ndarray, end: np.ndarray, t_ref: float) -> float:
        """Time-optimal traversal (s) of the min-snap path of duration ``t_ref`` under the collective
        thrust limit (:meth:`LowerBound.toppra_duration
        <perchbench.planners.minsnap_duration.LowerBound.toppra_duration>`)."""
        return self._bound.toppra_duration(self._path_at(prob)(t_ref), start, end)

    def lower_bound(self, prob: _Problem, start: np.ndarray, end: np.ndarray) -> tuple[float, str, float]:
        """(bound, source, reference duration): the toppra time (at least the kinematic bound), or the
        kinematic bound alone when toppra is off or fails."""
        return self._bound(self._path_at(prob), start, end)

    # ---------------------------------------------------------------- plan
    def _check_endpoints(self, start: np.ndarray, end: np.ndarray) -> None:
        """Fail fast where no duration can work: the thrust at launch or at the perch outside the
        collective limits, a launch or perch below the floor clearance, a launch not before the wall."""
        m, g = self.vehicle.mass_kg, self.vehicle.gravity_mps2
        lo, hi = 4 * self._limits.motor_lo_n, 4 * self._limits.motor_hi_n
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
        distance = float(self.target.distance_m(start[0]))
        if distance <= 0.0:
            raise PlanFailed(f"launch at {distance:.3g} m along the normal is not in front of the surface")

    def plan(self, launch: Launch) -> PiecewisePolynomialTrajectory:
        """The min-snap plan of the shortest feasible duration (see ``docs/minsnap.md``)."""
        if not self._ready:
            self.setup()
        return self._plan_between(*self.boundary_conditions(launch))

    def replan(self, state: np.ndarray, t_s: float, previous) -> PiecewisePolynomialTrajectory:
        """The min-snap plan from ``state`` during a flight: position and velocity from ``state``,
        acceleration and jerk from the plan in effect at ``t_s`` (the state holds no acceleration; the
        attitude of a measured state lags the tracker's command, so the acceleration it implies would
        move the tracker's attitude reference onto the attitude flown).

        With ``replan_keeps_arrival`` (default) the plan keeps the arrival time of ``previous`` (the QP
        at the remaining duration) and must pass the feasibility check, else the replan fails and the
        flight keeps its plan; with ``false`` the shortest feasible duration is searched as for a launch.
        With less than ``duration_min_s`` to go there is no replan (PlanFailed)."""
        if not self._ready:
            self.setup()
        start, end = self.boundary_conditions(Launch.from_state(-1, state))
        ref = previous.sample(t_s)
        start[2] = ref.acceleration_mps2
        start[3] = ref.jerk_mps3
        remaining = previous.duration - t_s
        if remaining < float(self.config["duration_min_s"]):
            raise PlanFailed(f"{remaining:.3g} s to go, under duration_min_s = {self.config['duration_min_s']:g} s")
        if not self.config["replan_keeps_arrival"]:
            return self._plan_between(start, end)
        self._check_endpoints(start, end)
        prob = self._problem(start, end)
        closed, _ = self._closed_form(prob, [remaining])
        failure = None
        for turn in self._turn_durations:  # the gentlest turn that keeps the arrival and passes the check
            self._qp.turn_duration_s = turn
            coef, _, _ = self._qp.solve(prob, remaining, closed[0] if self.config["osqp_warm_start"] else None)
            if coef is None:
                failure = failure or f"QP infeasible at the remaining {remaining:.4g} s (wall/floor constraints)"
            elif self._slack(coef[None], [remaining])[0] < 0:
                failure = f"the plan that keeps the arrival ({remaining:.4g} s to go) fails the feasibility check"
            else:
                return self._trajectory(coef, remaining)
        raise PlanFailed(failure)

    def _plan_between(self, start: np.ndarray, end: np.ndarray) -> PiecewisePolynomialTrajectory:
        """The shortest feasible min-snap plan between boundary conditions start (4, 3), end (3, 3)."""
        self._check_endpoints(start, end)
        prob = self._problem(start, end)
        t_lb, source, t_ref = self.lower_bound(prob, start, end)
        stats = SearchStats()
        for turn in self._turn_durations:  # past the vertical: the gentlest turn that plans
            self._qp.turn_duration_s = turn
            feasible, infeasible = self._search.search(prob, t_lb, stats)
            if feasible is not None:
                break
        if feasible is None:
            t_max = float(self.config["duration_max_s"])
            turns = "" if len(self._turn_durations) == 1 else f" with each thrust turn of {self._turn_durations} s"
            raise PlanFailed(
                f"no feasible duration in [{infeasible:.3g}, {t_max:.3g}] s with feasibility margin "
                f"{self.config['feasibility_margin']:g}{turns} ({stats.candidates} durations tried, "
                f"{stats.qp_infeasible} QP-infeasible or unsolved); at {t_max:.3g} s: {self._report(prob, t_max)}")
        # the returned plan: the closed form where it meets every inequality row (it is then the QP's
        # optimum, exactly), else the QP solver's optimum at the chosen duration
        closed, inactive = self._closed_form(prob, [feasible])
        x, status, iterations = self._qp.solve(prob, feasible, closed[0] if self.config["osqp_warm_start"] else None)
        if x is None:  # pragma: no cover - the search only accepts QP-feasible durations
            raise PlanFailed(f"QP infeasible at the chosen duration {feasible:.4g} s")
        self.last_info = PlanInfo(
            duration_s=feasible, lower_bound_s=t_lb, lower_bound_source=source, reference_duration_s=t_ref,
            bracket_s=None if infeasible is None else (infeasible, feasible),
            candidates=stats.candidates, passes=stats.passes, qp_status=status.value,
            qp_iterations=iterations, inequalities_active=not bool(inactive[0]),
            turn_duration_s=self._qp.turn_duration_s,
        )
        return self._trajectory(x, feasible)

    def solve_for_duration(self, launch: Launch, duration_s: float, warm_start: bool | None = None):
        """The min-snap plan of a given duration, solved by OSQP (no search, no feasibility check): with
        the thrust-turn rows, the first turn of ``thrust_turn_durations_s`` whose QP is feasible, else the
        turn from ``thrust_turn_start`` (a path to start from, as collocation's guess, wherever one exists).

        Raises PlanFailed when the wall/floor rows make the QP infeasible."""
        if not self._ready:
            self.setup()
        prob = self._problem(*self.boundary_conditions(launch))
        warm = self.config["osqp_warm_start"] if warm_start is None else warm_start
        closed, _ = self._closed_form(prob, [duration_s])
        turns = self._turn_durations + ([0.0] if self._turn_durations[-1] > 0 else [])
        for turn in turns:
            self._qp.turn_duration_s = turn
            x, res = self._qp.osqp_solve(prob, float(duration_s), closed[0] if warm else None)
            if x is not None:
                self.last_osqp = res
                return self._trajectory(x, float(duration_s))
        raise PlanFailed(f"QP infeasible at duration {duration_s:.4g} s (wall/floor constraints)")

    def _report(self, prob: _Problem, duration: float) -> str:
        """check_feasibility's verdict at one duration (for failure messages)."""
        from perchbench.feasibility import check_feasibility

        coef, inactive = self._closed_form(prob, [duration])
        if not inactive[0]:
            try:
                x, _, _ = self._qp.solve(prob, duration)
            except PlanFailed as err:
                return str(err)
            if x is None:
                return "QP infeasible (wall/floor constraints)"
            coef = x[None]
        rep = check_feasibility(self._trajectory(coef[0], duration), self.vehicle,
                                float(self.config["feasibility_margin"]), float(self.config["feasibility_dt_s"]))
        return rep.detail
