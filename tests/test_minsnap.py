"""The minimum-snap planner: against the closed-form KKT solution of the same QP (built here from first
principles, in seconds), boundary conditions, C^6 continuity, the snap cost, feasibility and the perch
attitude of every plan, the shortest duration, real inequality rows, toppra's bound, failures."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from perchbench.errors import PlanFailed, UserInputError
from perchbench.feasibility import check_feasibility
from perchbench.flatness import flat_state
from perchbench.problem.launches import Launch, Target, load_launch_set
from perchbench.problem.vehicle import Vehicle, load_vehicle
from perchbench.planners.minsnap import MinSnapPlanner, snap_cost

G = 9.81


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle("default")


@pytest.fixture(scope="module")
def launch_set():
    return load_launch_set("paper")


@pytest.fixture(scope="module")
def launches(launch_set):
    return launch_set.generate(20, seed=1)


@pytest.fixture(scope="module")
def planner(vehicle, launch_set):
    p = MinSnapPlanner(vehicle, launch_set.target)
    p.setup()
    return p


@pytest.fixture(scope="module")
def planner3(vehicle, launch_set):
    p = MinSnapPlanner(vehicle, launch_set.target, {"segments": 3, "segment_fractions": [0.5, 0.3, 0.2]})
    p.setup()
    return p


@pytest.fixture(scope="module")
def plans(planner, launches):
    out = []
    for la in launches:
        traj = planner.plan(la)
        out.append((la, traj, planner.last_info))
    return out


# ------------------------------------------------------------------------------ reference KKT
def fact(k: int, order: int) -> float:
    return math.perm(k, order) if k >= order else 0.0


def deriv_row(t: float, order: int) -> np.ndarray:
    """d^order/dt^order of [1, t, ..., t^7] at t (seconds)."""
    return np.array([fact(k, order) * t ** (k - order) if k >= order else 0.0 for k in range(8)])


def kkt_reference(start: np.ndarray, end: np.ndarray, breaks: np.ndarray) -> np.ndarray:
    """Coefficients (S, 3, 8), in local seconds, of the equality-constrained min-snap problem solved
    from its KKT system [[P, A^T], [A, 0]] [c; y] = [0; b]; independent of the planner's code."""
    h = np.diff(breaks)
    n_seg = len(h)
    out = np.zeros((n_seg, 3, 8))
    for axis in range(3):
        n = 8 * n_seg
        p = np.zeros((n, n))
        for s in range(n_seg):
            for i in range(4, 8):
                for j in range(4, 8):
                    e = i + j - 7
                    p[8 * s + i, 8 * s + j] = fact(i, 4) * fact(j, 4) * h[s] ** e / e
        rows, rhs = [], []
        for k in range(4):  # p, v, a, j at launch
            r = np.zeros(n)
            r[:8] = deriv_row(0.0, k)
            rows.append(r), rhs.append(start[k, axis])
        for k in range(3):  # p, v, a at the perch
            r = np.zeros(n)
            r[-8:] = deriv_row(h[-1], k)
            rows.append(r), rhs.append(end[k, axis])
        for s in range(n_seg - 1):  # C^6
            for k in range(7):
                r = np.zeros(n)
                r[8 * s:8 * s + 8] = deriv_row(h[s], k)
                r[8 * s + 8:8 * s + 16] = -deriv_row(0.0, k)
                rows.append(r), rhs.append(0.0)
        a = np.array(rows)
        m = len(rows)
        kkt = np.block([[p, a.T], [a, np.zeros((m, m))]])
        sol = np.linalg.solve(kkt, np.concatenate([np.zeros(n), rhs]))
        out[:, axis, :] = sol[:n].reshape(n_seg, 8)
    return out


def perch_boundary(launch: Launch, vn=1.0, ah=G):
    start = np.stack([launch.position_m, launch.velocity_mps,
                      G * launch.rotation[:, 2] - np.array([0, 0, G]), np.zeros(3)])
    end = np.stack([np.zeros(3), np.array([vn, 0, 0]), np.array([-ah, 0, -G])])
    return start, end


def assert_coeffs_close(c, ref, rtol=1e-6):
    scale = np.abs(ref).max(axis=-1, keepdims=True)  # per segment and axis
    err = np.abs(c - ref) / scale
    assert err.max() <= rtol, f"largest relative coefficient error {err.max():.2e}"


# ------------------------------------------------------------------------------ QP vs KKT
def test_plans_match_closed_form_kkt(plans):
    for la, traj, info in plans[:8]:
        assert not info.inequalities_active
        ref = kkt_reference(*perch_boundary(la), traj.breaks_s)
        assert_coeffs_close(traj.coeffs, ref)


def test_segmented_plans_match_closed_form_kkt(planner3, launches):
    for la in launches[:5]:
        traj = planner3.plan(la)
        assert len(traj.breaks_s) == 4
        np.testing.assert_allclose(np.diff(traj.breaks_s) / traj.duration, [0.5, 0.3, 0.2], rtol=1e-12)
        ref = kkt_reference(*perch_boundary(la), traj.breaks_s)
        assert_coeffs_close(traj.coeffs, ref)


@pytest.mark.parametrize("segments", [1, 2])
def test_cold_osqp_converges_to_kkt(vehicle, launch_set, launches, segments):
    """OSQP from a cold start (no warm start at the closed form) reaches the same solution."""
    p = MinSnapPlanner(vehicle, launch_set.target, {"segments": segments, "osqp_check_termination": 25})
    p.setup()
    for la, duration in zip(launches[:3], (1.1, 1.6, 2.0)):
        traj = p.solve_for_duration(la, duration, warm_start=False)
        assert p.last_osqp.info.iter > 1
        assert_coeffs_close(traj.coeffs, kkt_reference(*perch_boundary(la), traj.breaks_s))


# ------------------------------------------------------------------------------ boundary conditions
def test_boundary_conditions(plans):
    for la, traj, _ in plans:
        start, end = perch_boundary(la)
        t0, t1 = 0.0, traj.duration
        for order in range(4):
            np.testing.assert_allclose(traj.derivative(t0, order)[0], start[order], atol=1e-6)
        for order in range(3):
            np.testing.assert_allclose(traj.derivative(t1, order)[0], end[order], atol=1e-6)
        # the launch acceleration is hover thrust along the launch thrust axis
        a0 = traj.derivative(0.0, 2)[0]
        np.testing.assert_allclose(np.linalg.norm(a0 - np.array([0, 0, -G])), G, rtol=1e-6)


def test_segments_reproduce_the_single_polynomial(planner, planner3, launches):
    """With free interior knots and C^6 continuity, the min-snap optimum is one degree-7 polynomial
    (the Euler-Lagrange equation p^(8) = 0 holds across the knots): segments change nothing."""
    for la in launches[:3]:
        traj3 = planner3.plan(la)
        traj1 = planner.solve_for_duration(la, traj3.duration)
        t = np.linspace(0, traj3.duration, 301)
        for order in range(5):
            a, b = traj3.derivative(t, order), traj1.derivative(t, order)
            np.testing.assert_allclose(a, b, atol=1e-6 * max(1.0, np.abs(b).max()))


def test_continuity_at_knots(vehicle, launch_set, launches):
    """Derivatives 0..6 continuous at the knots, also where an active floor row bends the plan (then
    the 7th derivative jumps: the segments are genuinely different polynomials)."""
    p = MinSnapPlanner(vehicle, launch_set.target, {"segments": 3, "floor_clearance_m": 0.6})
    p.setup()
    traj = p.solve_for_duration(launches[0], 3.0)
    h = np.diff(traj.breaks_s)
    for s in range(2):
        for order in range(7):
            left = traj.coeffs[s] @ deriv_row(h[s], order)
            right = traj.coeffs[s + 1] @ deriv_row(0.0, order)
            np.testing.assert_allclose(left, right, atol=1e-6 * max(1.0, np.abs(left).max()))
    jump = np.abs(traj.coeffs[0] @ deriv_row(h[0], 7) - traj.coeffs[1] @ deriv_row(0.0, 7)).max()
    assert jump > 1e-3


# ------------------------------------------------------------------------------ cost
def test_snap_cost_closed_form_matches_quadrature(plans, planner3, launches):
    trajs = [t for _, t, _ in plans[:3]] + [planner3.plan(launches[0])]
    for traj in trajs:
        numeric = 0.0
        for s in range(len(traj.breaks_s) - 1):
            numeric += quad(lambda t: float(np.sum(traj.derivative(t, 4)[0] ** 2)),
                            traj.breaks_s[s], traj.breaks_s[s + 1], epsabs=0, epsrel=1e-11, limit=200)[0]
        assert snap_cost(traj.coeffs, traj.breaks_s) == pytest.approx(numeric, rel=1e-8)


def test_plan_minimises_snap_over_the_constraint_set(plans):
    """Adding any polynomial that keeps every boundary condition (t^4 (t - T)^3) raises the cost."""
    for _, traj, _ in plans[:5]:
        T = traj.duration
        base = snap_cost(traj.coeffs, traj.breaks_s)
        bump = np.polynomial.polynomial.polyfromroots([0, 0, 0, 0, T, T, T])  # 8 coefficients
        for axis in range(3):
            for eps in (1e-3, -1e-3):
                c = traj.coeffs.copy()
                c[0, axis] += eps * bump / np.abs(bump).max() * np.abs(c[0, axis]).max()
                assert snap_cost(c, traj.breaks_s) > base


# ------------------------------------------------------------------------------ the plans
def test_every_plan_is_feasible_and_perches(plans, vehicle, planner, launch_set):
    margin = planner.config["feasibility_margin"]
    floor = launch_set.target.floor_z_m + planner.config["floor_clearance_m"]
    for la, traj, info in plans:
        rep = check_feasibility(traj, planner.vehicle, margin)
        assert rep.feasible, (la.index, rep.detail)
        # the planner's body-rate cap is honoured (it is tighter than the vehicle's own limit)
        cap = min(vehicle.body_rate_max_radps, planner.config["body_rate_max_radps"])
        assert planner.vehicle.body_rate_max_radps == cap < vehicle.body_rate_max_radps
        assert rep.max_body_rate_radps <= (1 - margin) * cap + 1e-9
        assert check_feasibility(traj, vehicle, margin).feasible
        assert info.lower_bound_source == "toppra"
        end = traj.sample(traj.duration)
        np.testing.assert_allclose(end.position_m, launch_set.target.point_m, atol=1e-6)
        fs = flat_state(vehicle, traj.sample(np.array([traj.duration])))
        np.testing.assert_allclose(fs.attitude[0][:, 2], [-1.0, 0.0, 0.0], atol=1e-6)
        t = np.linspace(0.0, traj.duration, 4001)[:-1]
        p = traj.sample(t).position_m
        assert p[:, 0].max() <= 1e-9, la.index
        assert p[:, 2].min() >= floor - 1e-6, la.index


def test_duration_is_the_shortest_feasible(plans, planner, vehicle):
    tol = planner.config["duration_tolerance"]
    margin = planner.config["feasibility_margin"]
    for la, traj, info in plans:
        T = traj.duration
        assert info.bracket_s is not None and info.bracket_s[1] == T
        assert info.bracket_s[1] / info.bracket_s[0] <= 1 + tol + 1e-12
        shorter = planner.solve_for_duration(la, T * (1 - tol))
        assert not check_feasibility(shorter, planner.vehicle, margin).feasible, la.index


def test_slack_agrees_with_check_feasibility(planner, launches, vehicle):
    """The vectorised feasibility of the search is check_feasibility's verdict, with its extremes."""
    vehicle = planner.vehicle  # the planning vehicle (with the body-rate cap)
    margin = planner.config["feasibility_margin"]
    lo = vehicle.thrust_min_n + margin * (vehicle.thrust_max_n - vehicle.thrust_min_n)
    hi = vehicle.thrust_max_n - margin * (vehicle.thrust_max_n - vehicle.thrust_min_n)
    span = vehicle.thrust_max_n - vehicle.thrust_min_n
    durations = np.linspace(0.6, 2.8, 12)
    verdicts = []
    for la in launches[:6]:
        prob = planner._problem(*planner.boundary_conditions(la))
        coef, _ = planner._closed_form(prob, durations)
        slack = planner._slack(coef, durations)
        for c, T, s in zip(coef, durations, slack):
            traj = planner._trajectory(c, T)
            rep = check_feasibility(traj, vehicle, margin)
            if abs(s) > 1e-5:  # the planner accepts slack >= 1e-5 only
                assert rep.feasible == (s >= 0)
            fs = flat_state(vehicle, traj.sample(np.linspace(0, T, max(3, int(np.ceil(T / 0.01)) + 1))))
            ref = min((fs.motor_thrust_n.min() - lo) / span, (hi - fs.motor_thrust_n.max()) / span,
                      (fs.thrust_n.min() - 4 * lo) / (4 * span), (4 * hi - fs.thrust_n.max()) / (4 * span),
                      ((1 - margin) * vehicle.body_rate_max_radps
                       - np.linalg.norm(fs.body_rate_radps, axis=1).max()) / vehicle.body_rate_max_radps)
            # dOmega/dt here is exact, perchbench.flatness's a central difference: ~1e-6 apart
            assert s == pytest.approx(ref, abs=1e-6, rel=1e-5)
            verdicts.append(rep.feasible)
    assert any(verdicts) and not all(verdicts)


def test_plans_are_deterministic(planner, launches):
    a = planner.plan(launches[3]).coeffs
    planner.plan(launches[4])
    b = planner.plan(launches[3]).coeffs
    np.testing.assert_array_equal(a, b)


def test_osqp_problem_is_built_once(vehicle, launch_set, launches, monkeypatch):
    import osqp

    calls = {"setup": 0, "update": 0}
    real_setup, real_update = osqp.OSQP.setup, osqp.OSQP.update

    def setup(self, *a, **k):
        calls["setup"] += 1
        return real_setup(self, *a, **k)

    def update(self, **k):
        assert set(k) <= {"l", "u", "q"}  # P and A never change
        calls["update"] += 1
        return real_update(self, **k)

    monkeypatch.setattr(osqp.OSQP, "setup", setup)
    monkeypatch.setattr(osqp.OSQP, "update", update)
    p = MinSnapPlanner(vehicle, launch_set.target)
    p.setup()
    for la in launches[:4]:
        p.plan(la)  # the closed form where no row is active: no solve
        p.solve_for_duration(la, 1.5)  # always a solve
    assert calls["setup"] == 1
    assert calls["update"] >= 4


# ------------------------------------------------------------------------------ inequality rows
def test_floor_rows_are_real_qp_inequalities(vehicle, launch_set, launches):
    """At a long duration the closed form dips below floor + clearance; OSQP's solution obeys the
    rows, costs more, and still meets every boundary condition."""
    p = MinSnapPlanner(vehicle, launch_set.target, {"floor_clearance_m": 0.6})
    p.setup()
    floor = launch_set.target.floor_z_m + 0.6
    la = launches[0]
    T = 3.0
    prob = p._problem(*p.boundary_conditions(la))
    closed, inactive = p._closed_form(prob, [T])
    assert not inactive[0]
    free = p._trajectory(closed[0], T)
    traj = p.solve_for_duration(la, T)
    ns = p.config["constraint_samples_per_segment"]
    t = T * np.arange(1, ns) / ns
    assert free.sample(t).position_m[:, 2].min() < floor - 1e-3
    assert traj.sample(t).position_m[:, 2].min() >= floor - 1e-6
    assert snap_cost(traj.coeffs, traj.breaks_s) > snap_cost(free.coeffs, free.breaks_s)
    start, end = perch_boundary(la)
    for order in range(4):
        np.testing.assert_allclose(traj.derivative(0.0, order)[0], start[order], atol=1e-6)
    for order in range(3):
        np.testing.assert_allclose(traj.derivative(T, order)[0], end[order], atol=1e-6)


def test_an_osqp_solve_does_not_depend_on_the_solves_before_it(vehicle, launch_set, launches):
    """With active floor rows OSQP iterates and adapts its step size; a solve after others on the same
    planner takes the same iterations to the same bits as on a fresh one (a replan's result must not
    depend on which flights its worker planned before)."""
    config = {"floor_clearance_m": 0.6}

    def solve(planner, launch, duration):
        prob = planner._problem(*planner.boundary_conditions(launch))
        closed, inactive = planner._closed_form(prob, [duration])
        assert not inactive[0]
        x, res = planner._qp.osqp_solve(prob, duration, closed[0])
        return x, res.info.iter

    fresh = MinSnapPlanner(vehicle, launch_set.target, config)
    fresh.setup()
    x_fresh, iters_fresh = solve(fresh, launches[0], 3.0)
    used = MinSnapPlanner(vehicle, launch_set.target, config)
    used.setup()
    for la, duration in ((launches[1], 3.4), (launches[2], 2.8), (launches[3], 3.2)):
        solve(used, la, duration)
    x_used, iters_used = solve(used, launches[0], 3.0)
    assert iters_fresh > 1
    assert iters_used == iters_fresh
    np.testing.assert_array_equal(x_used, x_fresh)


def test_without_inequalities_the_plan_is_the_closed_form(vehicle, launch_set, launches):
    p = MinSnapPlanner(vehicle, launch_set.target, {"wall_constraint": False, "floor_constraint": False})
    p.setup()
    traj = p.plan(launches[2])
    assert_coeffs_close(traj.coeffs, kkt_reference(*perch_boundary(launches[2]), traj.breaks_s))


# ------------------------------------------------------------------------------ toppra bound
def test_toppra_time_is_below_the_min_snap_traversal(vehicle, launch_set, plans):
    """On the path of the chosen plan, the time-optimal traversal under the thrust limit is not
    longer than the plan itself (which is one admissible traversal of that path)."""
    for la, traj, _ in plans[:5]:
        p = MinSnapPlanner(vehicle, launch_set.target,
                           {"toppra_reference_duration_s": traj.duration, "toppra_gridpoints": 60})
        p.setup()
        start, end = p.boundary_conditions(la)
        prob = p._problem(start, end)
        t_topp = p.toppra_duration(prob, start, end, traj.duration)
        assert 0.2 * traj.duration < t_topp < traj.duration


def test_toppra_spline_path_gives_a_similar_bound(vehicle, launch_set, launches):
    a = MinSnapPlanner(vehicle, launch_set.target, {"toppra_gridpoints": 40})
    b = MinSnapPlanner(vehicle, launch_set.target, {"toppra_gridpoints": 40, "toppra_path": "spline",
                                                     "toppra_arclength_samples": 64})
    a.setup(), b.setup()
    for la in launches[:4]:
        s, e = a.boundary_conditions(la)
        ta, src_a, _ = a.lower_bound(a._problem(s, e), s, e)
        tb, src_b, _ = b.lower_bound(b._problem(s, e), s, e)
        assert src_a == src_b == "toppra"
        assert tb == pytest.approx(ta, rel=0.1)


def test_without_toppra_the_kinematic_bound_starts_the_search(vehicle, launch_set, launches, planner):
    p = MinSnapPlanner(vehicle, launch_set.target, {"use_toppra": False})
    p.setup()
    traj = p.plan(launches[5])
    assert p.last_info.lower_bound_source.startswith("kinematic")
    assert p.last_info.lower_bound_s < traj.duration
    assert check_feasibility(traj, vehicle, p.config["feasibility_margin"]).feasible


# ------------------------------------------------------------------------------ failures
def weak_vehicle() -> Vehicle:
    """Can hover (4 x 2.6 N > 9.81 N) but not with a 0.2 margin: no duration is feasible."""
    return Vehicle(name="weak", mass_kg=1.0, inertia_kgm2=np.array([0.0023, 0.0023, 0.004]), arm_length_m=0.17,
                   torque_coefficient_m=0.016, thrust_min_n=0.0, thrust_max_n=2.6)


def test_impossible_vehicle_gives_plan_failed(launch_set, launches):
    p = MinSnapPlanner(weak_vehicle(), launch_set.target)
    with pytest.raises(PlanFailed, match="collective"):
        p.plan(launches[0])


def test_no_feasible_duration_gives_plan_failed(launch_set, launches):
    slow = Vehicle(name="slow", mass_kg=1.0, inertia_kgm2=np.array([0.0023, 0.0023, 0.004]), arm_length_m=0.17,
                   torque_coefficient_m=0.016, thrust_min_n=0.0, thrust_max_n=6.5, body_rate_max_radps=1.0)
    p = MinSnapPlanner(slow, launch_set.target, {"duration_max_s": 4.0})
    with pytest.raises(PlanFailed, match="no feasible duration.*body rate"):
        p.plan(launches[0])


def test_impossible_target_gives_plan_failed(vehicle):
    """A floor just below the launch, the launch sinking towards it: no duration keeps the clearance."""
    target = Target(np.zeros(3), -0.6)
    p = MinSnapPlanner(vehicle, target, {"duration_max_s": 4.0})
    launch = Launch(0, np.array([-1.0, 0.0, -0.28]), np.array([0.0, 0.0, -0.5]), np.eye(3), np.zeros(3))
    with pytest.raises(PlanFailed, match="QP-infeasible"):
        p.plan(launch)
    below = Launch(1, np.array([-1.0, 0.0, -0.5]), np.zeros(3), np.eye(3), np.zeros(3))
    with pytest.raises(PlanFailed, match="below floor"):
        p.plan(below)


@pytest.mark.parametrize("override, word", [
    ({"segments": 0}, "segments"),
    ({"segments": 2, "segment_fractions": [1.0]}, "segment_fractions"),
    ({"feasibility_margin": 0.6}, "feasibility_margin"),
    ({"toppra_path": "bezier"}, "toppra_path"),
    ({"duration_max_s": 0.1}, "duration_max_s"),
    ({"thrust_turn_durations_s": [0.5, -0.2]}, "thrust_turn_durations_s"),
    ({"thrust_turn_durations_s": ["half"]}, "thrust_turn_durations_s"),
])
def test_bad_parameters_are_user_errors(vehicle, launch_set, override, word):
    with pytest.raises(UserInputError, match=word):
        MinSnapPlanner(vehicle, launch_set.target, override)


def test_closed_form_plans_are_the_qp_optimum_on_1000_launches(vehicle, launch_set):
    """Where no inequality row is active the plan is the closed form, no solver run: OSQP at the same
    duration (warm-started) finds the same optimum, its cost within 1e-9 (relative) and the boundary rows
    as exact; where a row is active the plan is OSQP's."""
    from perchbench.planners.minsnap_qp import snap_cost

    p = MinSnapPlanner(vehicle, launch_set.target)
    p.setup()
    closed = active = 0
    for la in launch_set.generate(1000, 17):
        try:
            traj = p.plan(la)
        except PlanFailed:
            continue
        info = p.last_info
        if info.inequalities_active:
            assert info.qp_status == "solved"
            active += 1
            continue
        assert info.qp_status == "closed form" and info.qp_iterations == 0
        closed += 1
        qp = p.solve_for_duration(la, traj.duration)
        c_plan, c_qp = snap_cost(traj.coeffs, traj.breaks_s), snap_cost(qp.coeffs, qp.breaks_s)
        assert abs(c_plan - c_qp) <= 1e-9 * c_qp
        s_plan, s_qp = traj.sample(traj.duration), qp.sample(traj.duration)
        for name in ("position_m", "velocity_mps", "acceleration_mps2"):
            np.testing.assert_allclose(getattr(s_plan, name), getattr(s_qp, name), atol=1e-9)
    assert closed >= 900


@pytest.mark.parametrize("surface", ["overhang-120", "incline-30"])
def test_daqp_and_osqp_give_the_same_plans_where_rows_are_active(vehicle, surface):
    """The default QP solver (DAQP on the null space of the equality rows) against OSQP on the full QP:
    the same optimum at the same duration (cost to 1e-9, relative), and the same plans."""
    from perchbench.planners.minsnap_qp import SolveStatus
    from perchbench.problem.surface import load_surface

    ls = load_launch_set("paper").on_surface(load_surface(surface))
    daqp_p = MinSnapPlanner(vehicle, ls.target)
    osqp_p = MinSnapPlanner(vehicle, ls.target, {"qp_solver": "osqp"})
    daqp_p.setup(), osqp_p.setup()
    active = 0
    for la in ls.generate(15, 3):
        try:
            a = daqp_p.plan(la)
        except PlanFailed:
            continue
        prob = daqp_p._problem(*daqp_p.boundary_conditions(la))
        x, status, _ = daqp_p._qp.solve(prob, a.duration)
        if status is SolveStatus.CLOSED_FORM:
            continue
        active += 1
        assert status is SolveStatus.SOLVED and daqp_p.last_info.qp_status == "solved"
        closed, _ = osqp_p._qp.closed_form(prob, [a.duration])
        y, _ = osqp_p._qp.osqp_solve(prob, a.duration, closed[0])
        cost = lambda c: c @ daqp_p._qp.P @ c  # noqa: E731
        assert abs(cost(x) - cost(y)) <= 1e-9 * cost(y)
        assert np.all(daqp_p._qp.G @ x <= daqp_p._qp.g_hi + 1e-9) and np.all(daqp_p._qp.G @ x >= daqp_p._qp.g_lo - 1e-9)
        b = osqp_p.plan(la)
        assert abs(a.duration - b.duration) <= 1e-9 * b.duration
    if surface == "overhang-120":
        assert active >= 10


def test_daqp_solves_what_osqp_calls_infeasible_and_detects_infeasibility(vehicle, launch_set):
    """The launch of test_impossible_target_gives_plan_failed (sinking 2 cm above the floor clearance):
    where OSQP stops at its iteration cap or reports the QP primal infeasible, DAQP finds coefficients
    that meet every row (to 1e-12) and the boundary rows; a QP whose rows contradict each other (one
    sample asked to lie both above 5 m and below 4 m) DAQP calls infeasible."""
    from perchbench.planners.minsnap_qp import SolveStatus

    launch = Launch(0, np.array([-1.0, 0.0, -0.28]), np.array([0.0, 0.0, -0.5]), np.eye(3), np.zeros(3))
    p = MinSnapPlanner(vehicle, Target(np.zeros(3), -0.6))
    p.setup()
    qp = p._qp
    prob = p._problem(*p.boundary_conditions(launch))
    solved = 0
    for duration in np.geomspace(0.2, 4.0, 12):
        x, status, _ = qp.solve(prob, duration)
        assert status in (SolveStatus.CLOSED_FORM, SolveStatus.SOLVED)
        assert np.all(qp.G @ x <= qp.g_hi + 1e-12) and np.all(qp.G @ x >= qp.g_lo - 1e-12)
        b = qp.A_eq @ qp.closed_form(prob, [duration])[0][0]
        assert np.abs(qp.A_eq @ x - b).max() <= 1e-9 * max(1.0, np.abs(b).max())
        solved += status is SolveStatus.SOLVED
    assert solved >= 8

    p = MinSnapPlanner(vehicle, launch_set.target)
    p.setup()
    prob = p._problem(*p.boundary_conditions(launch_set.generate(1, 0)[0]))
    floor_row = int(np.flatnonzero(p._qp.g_lo > -1e29)[0])
    p._qp.g_lo, p._qp.g_hi = p._qp.g_lo.copy(), p._qp.g_hi.copy()
    p._qp.g_lo[floor_row], p._qp.g_hi[floor_row] = 5.0, 4.0
    x, status, _ = p._qp.solve(prob, 2.0)
    assert x is None and status is SolveStatus.INFEASIBLE


def _overhang(incline: float):
    from perchbench.problem.surface import Surface
    return load_launch_set("paper").on_surface(Surface(f"overhang-{incline:g}", incline, 180.0, floor_below_perch_m=2.5))


@pytest.mark.parametrize("incline", [150.0, 180.0])
def test_past_the_vertical_the_thrust_turn_rows_hold_on_every_plan_and_its_end_is_the_perch(incline):
    """At 150 deg and on the ceiling the grown end thrust is beyond the default vehicle's motors, so the
    QP carries the thrust-turn rows: the turn lasts the first of ``thrust_turn_durations_s`` that plans
    and ends with the plan (t_0 = T - tau), and at every constraint sample the thrust lies f_min or more
    (the feasibility check's least collective thrust plus a share of g) along the turning direction
    w(t), on three segments; the plan ends at the perch with its thrust on the normal and passes the
    feasibility check."""
    v = load_vehicle("default")
    ls = _overhang(incline)
    planner = MinSnapPlanner(v, ls.target)
    assert planner._thrust_turn and planner.layout.segments == 3
    assert planner.vehicle.body_rate_max_radps == v.body_rate_max_radps  # the cap is the vehicle's own
    assert not MinSnapPlanner(v, _overhang(120.0).target)._thrust_turn  # 120 deg: the grown end thrust
    c = planner.config
    f_min = 4 * c["feasibility_margin"] * v.thrust_max_n / v.mass_kg + c["thrust_turn_min_weight"] * v.gravity_mps2
    assert v.thrust_min_n == 0.0 and planner.turn_thrust_min_mps2 == pytest.approx(f_min, rel=1e-12)
    n, h = ls.target.normal, np.array([-1.0, 0.0, 0.0])
    turns = set()
    for launch in ls.generate(4, 13):
        plan = planner.plan(launch)
        tau = planner.last_info.turn_duration_s
        assert tau in c["thrust_turn_durations_s"]
        turns.add(tau)
        samples = c["constraint_samples_per_segment"] * planner.layout.segments
        t = np.arange(1, samples) / samples * plan.duration
        angle = math.radians(incline) * np.clip((t - (plan.duration - tau)) / tau, 0, 1)
        w = np.cos(angle)[:, None] * [0.0, 0.0, 1.0] + np.sin(angle)[:, None] * h
        f = plan.sample(t).acceleration_mps2 + [0.0, 0.0, v.gravity_mps2]
        assert np.all(np.einsum("ki,ki->k", f, w) >= f_min - 1e-6)
        end = plan.sample(np.array([plan.duration]))
        assert np.allclose(end.position_m[0], ls.target.point_m, atol=1e-6)
        thrust = end.acceleration_mps2[0] + [0.0, 0.0, v.gravity_mps2]
        assert np.allclose(thrust / np.linalg.norm(thrust), n, atol=1e-6)
        assert check_feasibility(plan, planner.vehicle, c["feasibility_margin"]).feasible
    if incline == 150.0:
        assert turns == {c["thrust_turn_durations_s"][0]}  # the gentlest turn plans every launch there


@pytest.mark.parametrize("incline", [150.0, 180.0])
def test_the_thrust_turn_qp_has_one_optimum_with_daqp_and_osqp(incline):
    """The rows of a turn of fixed length change with T (and their bounds grow as T^2): both solvers form
    them at the solve's duration and agree, and a turn's rows at a duration are the rows
    ``w(u) . w_s^-2 d^2p/dv^2`` written out directly."""
    from perchbench.planners.minsnap_qp import derivative_row

    v = load_vehicle("default")
    ls = _overhang(incline)
    daqp_p = MinSnapPlanner(v, ls.target, {"qp_solver": "daqp"})
    osqp_p = MinSnapPlanner(v, ls.target, {"qp_solver": "osqp", "osqp_eps_abs": 1e-7, "osqp_eps_rel": 1e-7,
                                           "osqp_max_iter": 400000})
    daqp_p.setup(), osqp_p.setup()
    for launch in ls.generate(3, 13):
        plan = daqp_p.plan(launch)
        osqp_p._qp.turn_duration_s = daqp_p._qp.turn_duration_s
        prob = daqp_p._problem(*daqp_p.boundary_conditions(launch))
        x_d, status, _ = daqp_p._qp.solve(prob, plan.duration)
        x_o, _ = osqp_p._qp.osqp_solve(osqp_p._problem(*osqp_p.boundary_conditions(launch)), plan.duration, None)
        cost = lambda x: float(x @ daqp_p._qp.P @ x)  # noqa: E731
        assert status.value == "solved" and cost(x_o) == pytest.approx(cost(x_d), rel=1e-4)
        qp = daqp_p._qp
        rows, lower, _ = qp.turn_rows(plan.duration)

        def worst(x):  # the largest violation of a row, turn and floor/surface rows alike
            return max(float((lower - rows @ x).max()), float((qp.G @ x - qp.g_hi).max()),
                       float((qp.g_lo - qp.G @ x).max()))

        assert worst(x_d) <= 1e-9 and worst(x_o) <= 1e-5  # OSQP: to its tolerance
        if worst(x_o) <= 1e-9:
            assert cost(x_d) <= cost(x_o) * (1 + 1e-9)  # DAQP's exact optimum is the lower
    qp, tau, T = daqp_p._qp, daqp_p._qp.turn_duration_s, 2.0
    rows, lower, _ = qp.turn_rows(T)
    layout = daqp_p.layout
    for k in (0, len(qp.turn_u) // 2, len(qp.turn_u) - 1):
        u = qp.turn_u[k]
        s = min(int(np.searchsorted(layout.knots, u, side="right")) - 1, layout.segments - 1)
        frac = layout.fractions[s]
        angle = math.radians(incline) * min(max((u - (1 - tau / T)) / (tau / T), 0.0), 1.0)
        direct = np.zeros(qp.n)
        d2 = derivative_row((u - layout.knots[s]) / frac, 2) * frac ** -2
        direct[(s * 3 + 0) * 8:(s * 3 + 1) * 8] = -math.sin(angle) * d2
        direct[(s * 3 + 2) * 8:(s * 3 + 3) * 8] = math.cos(angle) * d2
        assert np.allclose(rows[k], direct, atol=1e-12)
        f_min = daqp_p.turn_thrust_min_mps2
        assert lower[k] == pytest.approx(T * T * (f_min - v.gravity_mps2 * math.cos(angle)), rel=1e-12)


def test_the_wall_clearance_keeps_a_plan_rushing_at_the_surface_off_it_until_the_ramp(vehicle, launch_set):
    """A launch moving at 2 m/s towards the wall (as a wall coming at it sees it): without a clearance its
    plan grazes the wall plane long before its end; with one, every constraint sample keeps
    ``n . (p - p*) >= c(u)``, and the end is still the perch."""
    base = launch_set.generate(1, seed=1)[0]
    rushing = Launch(0, base.position_m, np.array([2.0, 0.54, -0.1]), base.rotation, base.body_rate_radps)
    target = launch_set.target
    plans = {}
    for clearance in (0.0, 0.05):
        planner = MinSnapPlanner(vehicle, target, {"wall_clearance_m": clearance})
        planner.setup()
        plans[clearance] = planner.plan(rushing)
    ramp = 0.3
    for clearance, plan in plans.items():
        u = np.arange(1, 20) / 20
        distance = target.distance_m(plan.sample(u * plan.duration).position_m)
        needed = clearance * np.minimum((1 - u) / ramp, 1.0)
        if clearance:
            assert np.all(distance >= needed - 1e-7)
        else:
            assert distance[u < 1 - ramp].min() < 0.01  # the row allows the graze the clearance removes
        end = plan.sample(np.array([plan.duration])).position_m[0]
        assert np.allclose(end, target.point_m, atol=1e-9)


def test_the_default_wall_clearance_leaves_the_paper_launches_plans_as_they_were(vehicle, launch_set, launches):
    without = MinSnapPlanner(vehicle, launch_set.target, {"wall_clearance_m": 0.0})
    without.setup()
    default = MinSnapPlanner(vehicle, launch_set.target)
    default.setup()
    assert default.config["wall_clearance_m"] > 0
    for la in launches:
        a, b = without.plan(la), default.plan(la)
        t = np.linspace(0.0, a.duration, 40)
        assert a.duration == b.duration and np.array_equal(a.sample(t).position_m, b.sample(t).position_m)
