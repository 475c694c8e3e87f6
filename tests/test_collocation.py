"""The ``collocation`` planner: the CasADi model against the numpy physics, the constraints at the
solution, open-loop replay of the solved thrusts in the plant integrator, the failure path and an
end-to-end run."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from perchbench.cli import main
from perchbench.model import State, step
from perchbench.errors import PlanFailed, UserInputError
from perchbench.feasibility import check_feasibility
from perchbench.problem.launches import load_launch_set
from perchbench.rotations import attitude_error_deg, from_quaternion
from perchbench.problem.vehicle import Vehicle, load_vehicle
from perchbench.planners.collocation import CollocationPlanner

REPLAY_DT_S = 0.001


@pytest.fixture(scope="module")
def solved():
    """The default planner on four paper launches: (planner, [(launch, trajectory, solution)])."""
    vehicle = load_vehicle("default")
    launch_set = load_launch_set("paper")
    planner = CollocationPlanner(vehicle, launch_set.target)
    planner.setup()
    out = []
    for launch in launch_set.generate(4, seed=0):
        traj = planner.plan(launch)
        out.append((launch, traj, planner.last_solution))
    return planner, out


def test_constraints_met_at_the_solution(solved):
    planner, results = solved
    c = planner.config
    v = planner.vehicle
    target = planner.target
    for launch, traj, sol in results:
        assert sol.status in ("Solve_Succeeded", "Solved_To_Acceptable_Level") and sol.max_violation <= 1e-5
        x = sol.states
        assert c["duration_min_s"] <= sol.duration_s <= c["duration_max_s"]
        assert np.allclose(x[0, 0:3], launch.position_m) and np.allclose(x[0, 3:6], launch.velocity_mps)
        # terminal: perch point, b_z = -x, b_x = +z (terminal_yaw = fixed), speeds, body rate
        end = x[-1]
        r_end = from_quaternion(end[6:10])
        assert np.allclose(end[0:3], target.point_m, atol=1e-5)
        assert np.allclose(r_end[:, 2], [-1, 0, 0], atol=1e-5)
        assert np.allclose(r_end[:, 0], [0, 0, 1], atol=1e-5)
        assert c["normal_speed_min_mps"] - 1e-6 <= end[3] <= c["normal_speed_max_mps"] + 1e-6
        assert np.hypot(end[4], end[5]) <= c["tangential_speed_max_mps"] + 1e-6
        assert np.linalg.norm(end[10:13]) <= c["terminal_body_rate_max_radps"] + 1e-6
        # path: before the wall, above the floor, body rates and motor thrusts within the limits
        assert np.all(x[:-1, 0] <= target.point_m[0] + 1e-6)
        assert np.all(x[:, 2] >= target.floor_z_m + c["floor_clearance_m"] - 1e-6)
        rate_max = (1 - c["body_rate_margin"]) * min(c["body_rate_max_radps"], v.body_rate_max_radps)
        assert rate_max == planner.body_rate_limit_radps
        assert np.all(np.linalg.norm(x[:, 10:13], axis=1) <= rate_max + 1e-6)
        u = np.concatenate([sol.knot_controls, sol.mid_controls])
        assert np.all(u >= planner.u_lo - 1e-6) and np.all(u <= planner.u_hi + 1e-6)
        assert np.all(np.abs(np.linalg.norm(x[:, 6:10], axis=1) - 1) < 1e-3)
        # the Trajectory: starts at launch, ends at the perch, passes the harness's feasibility check
        s0, s1 = traj.sample(0.0), traj.sample(traj.duration)
        assert np.allclose(s0.position_m, launch.position_m, atol=1e-9)
        assert np.allclose(s1.position_m, target.point_m, atol=1e-6)
        assert np.allclose(s1.attitude[:, 2], [-1, 0, 0], atol=1e-5)
        assert check_feasibility(traj, v, margin=0.05).feasible
        # its derivatives are those of one curve
        t = np.linspace(0.1, traj.duration - 0.1, 7)
        e = 1e-5
        fd = (traj.sample(t + e).position_m - traj.sample(t - e).position_m) / (2 * e)
        assert np.allclose(fd, traj.sample(t).velocity_mps, atol=1e-6)


def _replay(planner, launch, sol):
    """The solved motor commands in the plant integrator (RK4, no feedback): steps of at most
    REPLAY_DT_S that divide every collocation interval, each holding the control parametrisation's
    value at the step's midpoint. Returns the state at t = T."""
    v = planner.vehicle
    state = State.make(launch.position_m, launch.velocity_mps, launch.rotation[None], launch.body_rate_radps,
                       np.full((1, 4), v.hover_thrust_n / 4))
    per_interval = int(np.ceil(sol.duration_s / sol.intervals / REPLAY_DT_S))
    n_steps = per_interval * sol.intervals
    dt = sol.duration_s / n_steps
    for k in range(n_steps):
        u = sol.control((k + 0.5) * dt)
        state = step(v, state, u, dt, "rk4")
    return state


def test_open_loop_replay_reaches_the_perch(solved):
    planner, results = solved
    for launch, _, sol in results:
        final = _replay(planner, launch, sol)
        err_cm = 100 * np.linalg.norm(final.position_m[0] - planner.target.point_m)
        att_deg = float(attitude_error_deg(final.rotation[0]))
        assert err_cm <= 2.0, (launch.index, err_cm)
        assert att_deg <= 3.0, (launch.index, att_deg)


def test_legendre_and_warm_start():
    vehicle = load_vehicle("default")
    launch_set = load_launch_set("paper")
    launches = launch_set.generate(2, seed=3)
    planner = CollocationPlanner(vehicle, launch_set.target, {"method": "legendre", "warm_start": True})
    planner.setup()
    guesses = []
    for launch in launches:
        traj = planner.plan(launch)
        guesses.append(planner.last_solution.guess)
        assert np.allclose(traj.sample(traj.duration).position_m, launch_set.target.point_m, atol=1e-6)
        final = _replay(planner, launch, planner.last_solution)
        assert 100 * np.linalg.norm(final.position_m[0] - launch_set.target.point_m) <= 2.0
        assert attitude_error_deg(final.rotation[0]) <= 3.0
    assert guesses == ["minsnap", "warm"]


def test_motor_lag_vehicle():
    """With motor_time_constant_s > 0 the motor thrusts are states and the controls the commands."""
    vehicle = load_vehicle("default").scaled(motor_time_constant_s=0.02, name="lagged")
    launch_set = load_launch_set("paper")
    launch = launch_set.generate(2, seed=0)[1]
    planner = CollocationPlanner(vehicle, launch_set.target)
    traj = planner.plan(launch)
    sol = planner.last_solution
    assert sol.states.shape[1] == 17
    assert np.allclose(sol.states[0, 13:17], vehicle.hover_thrust_n / 4)
    assert check_feasibility(traj, vehicle, margin=0.05).feasible
    final = _replay(planner, launch, sol)
    assert 100 * np.linalg.norm(final.position_m[0] - launch_set.target.point_m) <= 2.0
    assert attitude_error_deg(final.rotation[0]) <= 3.0


def _angular_acceleration(vehicle, states, thrusts):
    """dOmega/dt (K, 3) by the numpy model: J^-1 (tau - Omega x J Omega), tau from the motor thrusts."""
    omega = states[:, 10:13]
    torque = thrusts @ vehicle.allocation_matrix.T
    j = vehicle.inertia_kgm2
    return (torque[:, 0:3] - np.cross(omega, omega @ j.T)) @ vehicle.inverse_inertia_kgm2.T


@pytest.mark.parametrize("lag_s", [0.0, 0.03], ids=["ideal-motors", "motor-model"])
def test_planning_margins_hold_on_re_evaluation(lag_s):
    """Body-rate cap, angular-acceleration limit and thrust margin hold at every collocation point to 1e-6,
    re-evaluated with the numpy model; with model_motor_time_constant_s the OCP carries motor states that
    start at hover and the solved commands replay to the perch on a plant with that lag."""
    vehicle = load_vehicle("default")
    launch_set = load_launch_set("paper")
    limits = {"body_rate_max_radps": 8.0, "body_rate_margin": 0.0, "angular_acceleration_max_radps2": 80.0,
              "thrust_margin": 0.2, "model_motor_time_constant_s": lag_s}
    planner = CollocationPlanner(vehicle, launch_set.target, limits)
    planner.setup()
    span = vehicle.thrust_max_n - vehicle.thrust_min_n
    for launch in launch_set.generate(2, seed=5):
        planner.plan(launch)
        sol = planner.last_solution
        x = sol.states
        assert x.shape[1] == (17 if lag_s else 13)
        assert np.all(np.linalg.norm(x[1:, 10:13], axis=1) <= 8.0 + 1e-6)
        controls = sol.control(sol.t_s, "right")
        thrusts = x[:, 13:17] if lag_s else controls
        accel = np.linalg.norm(_angular_acceleration(vehicle, x, thrusts), axis=1)
        assert np.all(accel[1:] <= 80.0 * (1 + 1e-6)), accel.max()
        u = np.concatenate([sol.knot_controls, sol.mid_controls])
        assert np.all(u >= vehicle.thrust_min_n + 0.2 * span - 1e-6)
        assert np.all(u <= vehicle.thrust_max_n - 0.2 * span + 1e-6)
        if lag_s:
            assert np.allclose(x[0, 13:17], vehicle.hover_thrust_n / 4)
            assert planner.model_vehicle.motor_time_constant_s == lag_s
            replay_planner = CollocationPlanner(planner.model_vehicle, launch_set.target)
            final = _replay(replay_planner, launch, sol)
            assert 100 * np.linalg.norm(final.position_m[0] - launch_set.target.point_m) <= 2.0
            assert attitude_error_deg(final.rotation[0]) <= 3.0
    # the unconstrained default reaches far beyond these limits on the same launches
    free = CollocationPlanner(vehicle, launch_set.target, {"weight_time": 0.2})
    free.plan(launch_set.generate(2, seed=5)[0])
    sol = free.last_solution
    accel = np.linalg.norm(_angular_acceleration(vehicle, sol.states, sol.control(sol.t_s, "right")), axis=1)
    assert accel.max() > 100.0


def test_a_launch_duration_bound_leaves_the_fast_local_optimum_and_spares_the_replans():
    """Launch 498 of 1000 (seed 101), 0.25 m below the perch and 1.4 m out: IPOPT from the minsnap guess
    converges to a pitch-up of 1.1 s, a local optimum beside the 3.5-s plans of most launches. With
    ``launch_duration_min_s = 2`` the same solve lands on a plan of that other kind, not on the bound;
    a replan 1 s before its arrival (a horizon under the launch bound) still solves, since replans keep
    ``duration_min_s``."""
    from perchbench.replanning import reference_state
    from perchbench.trajectory import ShiftedTrajectory

    vehicle = load_vehicle("default")
    launch_set = load_launch_set("paper")
    launch = launch_set.generate(1000, seed=101)[498]
    free = CollocationPlanner(vehicle, launch_set.target, {"launch_duration_min_s": 0.0})
    assert free.launch_duration_min_s == free.config["duration_min_s"]
    assert free.plan(launch).duration < 1.5
    bounded = CollocationPlanner(vehicle, launch_set.target)  # the default bound, 2 s
    assert bounded.launch_duration_min_s == 2.0
    plan = ShiftedTrajectory(bounded.plan(launch), 0.0)
    assert plan.duration > 2.0 + 0.5  # the slower optimum, not the bound
    assert bounded.last_solution.max_violation <= 1e-5
    t0 = round(plan.duration - 1.0, 2)
    replan = bounded.replan(reference_state(vehicle, plan, t0), t0, plan)
    assert replan.duration == pytest.approx(1.0, abs=0.01)
    with pytest.raises(UserInputError, match=r"'launch_duration_min_s' must be < duration_max_s"):
        CollocationPlanner(vehicle, launch_set.target, {"launch_duration_min_s": 4.0})


@pytest.mark.parametrize("key, value, needle", [
    ("launch_duration_min_s", -1.0, r"'launch_duration_min_s' must be in \[0, inf\)"),
    ("angular_acceleration_max_radps2", -1.0, r"'angular_acceleration_max_radps2' must be in \[0, inf\)"),
    ("body_rate_max_radps", 0.0, r"'body_rate_max_radps' must be in \(0, inf\)"),
    ("model_motor_time_constant_s", -0.01, r"'model_motor_time_constant_s' must be in \[0, inf\)"),
    ("guess_feasibility_margin", 0.6, r"'guess_feasibility_margin' must be in \[0, 0.5\)"),  # minsnap's range
])
def test_planning_margin_settings_are_checked(key, value, needle):
    launch_set = load_launch_set("paper")
    with pytest.raises(UserInputError, match=needle):
        CollocationPlanner(load_vehicle("default"), launch_set.target, {key: value})


def test_failure_gives_plan_failed_with_the_ipopt_status():
    vehicle = load_vehicle("default")
    launch_set = load_launch_set("paper")
    launch = launch_set.generate(1, seed=0)[0]
    planner = CollocationPlanner(vehicle, launch_set.target, {"ipopt_max_iter": 2})
    with pytest.raises(PlanFailed, match="IPOPT Maximum_Iterations_Exceeded"):
        planner.plan(launch)
    # a target out of reach within the time bounds: 1 m away in at most 0.35 s with these motors
    weak = Vehicle(name="weak", mass_kg=1.0, inertia_kgm2=[0.0023, 0.0023, 0.004], arm_length_m=0.17,
                   torque_coefficient_m=0.016, thrust_min_n=0.0, thrust_max_n=3.0)
    planner = CollocationPlanner(weak, launch_set.target, {"duration_max_s": 0.35, "launch_duration_min_s": 0.0,
                                                             "ipopt_max_iter": 100})
    with pytest.raises(PlanFailed, match="IPOPT (Infeasible_Problem_Detected|Restoration_Failed|"
                                         "Maximum_Iterations_Exceeded|Local_Infeasibility)"):
        planner.plan(launch)


def _rows(path: Path) -> list[dict]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def test_run_end_to_end(tmp_path: Path):
    out = tmp_path / "colloc"
    assert main(["run", "--planner", "collocation", "--n", "3", "--out", str(out), "--quiet"]) == 0
    rows = _rows(out / "results.csv")
    assert len(rows) == 3 and all(r["planner"] == "collocation" for r in rows)
    for r in rows:
        assert r["reason"] == "perched", r
        assert abs(float(r["contact_y_cm"])) < 1 and abs(float(r["contact_z_cm"])) < 1
        assert abs(float(r["pitch_deg"]) - 90) < 3
        assert r["feasible"] == "True"


def test_plan_failed_rows_through_the_harness(tmp_path: Path):
    out = tmp_path / "fail"
    assert main(["run", "--planner", "collocation", "--n", "2", "--out", str(out), "--quiet",
                 "--set", "collocation.ipopt_max_iter=1"]) == 0
    rows = _rows(out / "results.csv")
    assert len(rows) == 2
    for r in rows:
        assert r["reason"] == "plan_failed" and r["success"] == "False"
        assert "IPOPT Maximum_Iterations_Exceeded" in r["detail"]


def test_a_launch_ipopt_does_not_solve_from_the_minsnap_plan_is_solved_from_its_fixed_duration_qp():
    """On the ceiling minsnap's plans flip in their last 0.5-0.7 s; from launch 9 of ``generate(1000, 21)``
    IPOPT stalls there (local infeasibility) and, with ``guess_fixed_duration_fallback``, solves from
    minsnap's QP at a fixed 1.5 s instead, whose turn is longer; the plan meets its terminal constraint
    (thrust axis on the normal) and passes the feasibility check. Without the fallback it is plan_failed.
    Where minsnap plans none, its fixed-duration QP takes the first turn whose QP is feasible (launch 52)."""
    from perchbench.planners.minsnap import MinSnapPlanner
    from perchbench.problem.surface import load_surface

    vehicle = load_vehicle("default")
    ls = load_launch_set("paper").on_surface(load_surface("ceiling"))
    launches = ls.generate(1000, 21)
    off = CollocationPlanner(vehicle, ls.target, {"guess_fixed_duration_fallback": False})
    with pytest.raises(PlanFailed, match="guess: minsnap"):
        off.plan(launches[9])
    on = CollocationPlanner(vehicle, ls.target)
    traj = on.plan(launches[9])
    assert on.last_solution.guess.startswith("minsnap (fixed duration) (minsnap plan:")
    end = on.last_solution.states[-1]
    thrust_axis = from_quaternion(end[6:10])[:, 2]
    assert np.degrees(np.arccos(np.clip(thrust_axis @ ls.target.normal, -1, 1))) < 0.5
    assert check_feasibility(traj, vehicle, 0.05).feasible
    guess = MinSnapPlanner(vehicle, ls.target)
    with pytest.raises(PlanFailed):
        guess.plan(launches[52])
    path = guess.solve_for_duration(launches[52], 1.5)
    assert path.duration == 1.5 and guess._qp.turn_duration_s in guess.config["thrust_turn_durations_s"]
