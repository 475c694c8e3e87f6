"""The shipped RL policy through the ``rl`` planner and the ``policy`` tracker, and ``perchbench train``."""

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from perchbench.cli import main
from perchbench.config import load_settings_file
from perchbench.errors import PlanFailed, UserInputError
from perchbench.problem.launches import load_launch_set
from perchbench.learning.policy_file import load_policy, save_policy
from perchbench.rotations import pitch_deg
from perchbench.trajectory import SampledTrajectory
from perchbench.problem.vehicle import load_vehicle
from perchbench.learning.policy_file import SHIPPED_POLICY
from perchbench.planners.rl import RLPlanner


SETTINGS = Path(__file__).resolve().parents[1] / "benchmarks" / "settings"
NOMINAL = load_settings_file(SETTINGS / "rl_nominal.toml")["rl"]
"""The nominal policy at its own margins: the planner's mechanics (re-aim, braking, trim) are tested on it."""


def _planner(**cfg):
    """The rl planner with the nominal policy's settings (``NOMINAL``) and ``cfg`` over them."""
    ls = load_launch_set("paper")
    return RLPlanner(load_vehicle("default"), ls.target, {**NOMINAL, **cfg}), ls


def test_policies_are_named_by_packaged_name_or_path():
    """``"randomized"`` (the planner's default) and ``"nominal"`` (also ``""``) name the two packaged
    policy files; anything else is a path, and a missing one is a one-line error naming it."""
    from perchbench.learning.policy_file import RANDOMIZED_POLICY, resolve_policy

    vehicle = load_vehicle("default")
    assert resolve_policy("randomized", vehicle)[1] == RANDOMIZED_POLICY
    assert resolve_policy("nominal", vehicle)[1] == resolve_policy("", vehicle)[1] == SHIPPED_POLICY
    assert resolve_policy(str(RANDOMISED_POLICY), vehicle)[0].metadata == resolve_policy("randomized", vehicle)[0].metadata
    assert RLPlanner(vehicle, load_launch_set("paper").target, None).config["policy"] == "randomized"
    with pytest.raises(UserInputError, match="nominl"):
        resolve_policy("nominl", vehicle)


def test_shipped_policy_has_its_metadata():
    pol = load_policy(SHIPPED_POLICY)
    meta = pol.metadata
    for key in ("train_config", "command", "seed", "vehicle", "env", "log_summary"):
        assert key in meta
    assert meta["vehicle"]["name"] == "default"
    assert "perchbench train" in meta["command"]


def test_rl_plan_is_a_model_consistent_sampled_trajectory():
    planner, ls = _planner()
    vehicle = planner.vehicle
    traj = planner.plan(ls.generate(1, 11)[0])
    assert isinstance(traj, SampledTrajectory)
    end = traj.sample(traj.duration)
    assert abs(end.position_m[0]) < 1e-9  # ends on the wall
    assert np.hypot(*end.position_m[1:]) < 0.05 and abs(pitch_deg(end.attitude) - 90) < 10
    # acceleration from the model at the knots: a = R e3 T / m + g (not differentiated positions)
    k = traj.knot_t_s
    s = traj.sample(k)
    a_model = s.attitude[:, :, 2] * (s.thrust_n / vehicle.mass_kg)[:, None] + vehicle.gravity_vector
    np.testing.assert_allclose(s.acceleration_mps2[:-1], a_model[:-1], atol=1e-9)
    # and the velocity the rollout flew is consistent with it (RK4 steps of 10 ms)
    dv = np.diff(s.velocity_mps, axis=0)[:-1] / np.diff(k)[:-1, None]
    a_mid = 0.5 * (s.acceleration_mps2[:-2] + s.acceleration_mps2[1:-1])
    assert np.median(np.abs(dv - a_mid)) < 0.5


def test_rl_rollout_that_does_not_perch_is_plan_failed(tmp_path):
    pol = load_policy(SHIPPED_POLICY)
    zero = [(np.zeros_like(w), np.zeros_like(b)) for w, b in pol.weights]  # 3.25 N per motor: climbs away
    path = save_policy(tmp_path / "climb.npz", zero, pol.log_std, {k: v for k, v in pol.metadata.items()
                                                                    if k not in ("format", "version", "obs_size", "act_size")})
    planner, ls = _planner(policy=str(path))
    with pytest.raises(PlanFailed, match="before reaching the wall"):
        planner.plan(ls.generate(1, 0)[0])


MARGINS = {"thrust_margin": 0.05, "body_rate_max_radps": 15.0, "angular_acceleration_max_radps2": 300.0}


@pytest.mark.parametrize("margins", [{}, MARGINS], ids=["as-trained", "planning-margins"])
def test_the_rollout_replays_on_the_model(margins):
    """Every step of the compiled rollout is the model's step (numpy backend, SVD projection) under the
    policy's command (numpy forward pass, held to the margins by limit_commands), to 1e-10."""
    from perchbench.model import numpy_backend
    from perchbench.planners import rl_rollout
    from perchbench.command_limits import limit_commands

    compiled, ls = _planner(**margins)
    compiled.setup()
    veh, pol = compiled.model_vehicle, compiled.policy
    dt, integ = float(pol.env["dt_s"]), pol.env["integrator"]
    aim = np.asarray(compiled.target.point_m, dtype=float)
    for launch in ls.generate(6, 77):
        states, commands, outcome, k, _ = compiled._compiled.run(launch.state(veh), aim, compiled.target.floor_z_m, 3.0)
        replay = numpy_backend.step(veh.model_parameters, states[:-1], commands, dt, integ)
        np.testing.assert_allclose(replay, states[1:], atol=1e-10)
        u = pol.numpy_policy().thrust(states[:-1], aim, veh.thrust_min_n, veh.thrust_max_n)
        if compiled.limits.active:
            u = limit_commands(veh, states[:-1], u, dt, compiled.limits)
        np.testing.assert_allclose(u, commands, atol=1e-9)
    # a policy that commands nothing falls to the floor
    zero = [(np.zeros_like(w), np.full_like(b, -20.0 if i == 2 else 0.0)) for i, (w, b) in enumerate(pol.weights)]
    drop = rl_rollout.CompiledRollout(zero, compiled.model_vehicle, pol.env)
    x0 = np.zeros(22)
    x0[0], x0[6:15] = -1.0, np.eye(3).reshape(9)
    _, _, outcome, k, _ = drop.run(x0, np.zeros(3), -1.5, 3.0)
    assert outcome == "floor" and abs((k + 1) * 0.01 - np.sqrt(2 * 1.5 / 9.81)) < 0.02


def test_limit_commands_keeps_the_margins():
    """limit_commands: the identity with the margins off; else the thrust margin exactly, the angular
    acceleration bound where no motor saturates, and the one-step body-rate prediction on the bound; the
    collective thrust is kept."""
    from perchbench.command_limits import PlanningLimits, limit_commands

    vehicle = load_vehicle("default")
    rng = np.random.default_rng(4)
    n = 400
    x = np.zeros((n, 22))
    x[:, 15:18] = rng.normal(scale=8.0, size=(n, 3))
    u = rng.uniform(vehicle.thrust_min_n, vehicle.thrust_max_n, size=(n, 4))
    assert np.array_equal(limit_commands(vehicle, x, u, 0.01, PlanningLimits()), u)
    limits = PlanningLimits(thrust_margin=0.1, body_rate_max_radps=10.0, angular_acceleration_max_radps2=200.0)
    v = limit_commands(vehicle, x, u, 0.01, limits)
    span = vehicle.thrust_max_n - vehicle.thrust_min_n
    assert v.min() >= vehicle.thrust_min_n + 0.1 * span - 1e-12 and v.max() <= vehicle.thrust_max_n - 0.1 * span + 1e-12
    inside = np.all((v > vehicle.thrust_min_n + 0.1 * span + 1e-9) & (v < vehicle.thrust_max_n - 0.1 * span - 1e-9), axis=1)
    assert inside.sum() > 50
    omega = x[:, 15:18]
    j = vehicle.inertia_kgm2
    wrench = v @ vehicle.allocation_matrix.T
    accel = (wrench[:, 0:3] - np.cross(omega, omega @ j.T)) @ vehicle.inverse_inertia_kgm2.T
    assert np.all(np.linalg.norm(accel[inside], axis=1) <= 200.0 * (1 + 1e-9))
    np.testing.assert_allclose(wrench[inside, 3], u[inside].sum(axis=1), rtol=1e-12)
    ahead = np.linalg.norm(omega + 0.01 * accel, axis=1)
    slow = np.linalg.norm(omega, axis=1) < 10.0 - 2.0  # the bound is reachable within the acceleration bound
    assert np.all(ahead[inside & slow] <= 10.0 + 1e-9)


def test_planning_margins_shape_the_rl_plan():
    """With the margins the rollout's commands stay inside the thrust margin and its body rates under the
    bound (to the one-step prediction's error); the settings are checked with one-line errors."""
    planner, ls = _planner(thrust_margin=0.05, body_rate_max_radps=15.0)
    planner.setup()
    vehicle = planner.model_vehicle
    span = vehicle.thrust_max_n - vehicle.thrust_min_n
    planned = 0
    for launch in ls.generate(6, 3):
        try:
            traj = planner.plan(launch)
        except PlanFailed:
            continue
        planned += 1
        assert np.max(np.linalg.norm(traj.knot_body_rate, axis=1)) <= 15.0 * 1.02
        assert np.all(traj.knot_thrust >= 4 * (vehicle.thrust_min_n + 0.05 * span) - 1e-9)
        assert np.all(traj.knot_thrust <= 4 * (vehicle.thrust_max_n - 0.05 * span) + 1e-9)
    assert planned >= 3
    for key, value, needle in (("thrust_margin", 0.6, "thrust_margin must be in"),
                               ("body_rate_max_radps", 0.0, "body_rate_max_radps must be a positive"),
                               ("angular_acceleration_max_radps2", -1.0, "angular_acceleration_max_radps2 must be"),
                               ("model_motor_time_constant_s", -1.0, "model_motor_time_constant_s must be")):
        with pytest.raises(UserInputError, match=needle):
            _planner(**{key: value})


def test_a_policy_trained_under_action_limits_plans_and_flies_under_them(tmp_path):
    """The planner's margins are at least the trained ones; the policy tracker applies them too."""
    pol = load_policy(SHIPPED_POLICY)
    meta = {k: v for k, v in pol.metadata.items() if k not in ("format", "version", "obs_size", "act_size")}
    meta["env"] = {**meta["env"], "action_thrust_margin": 0.1, "action_body_rate_max_radps": 9.0}
    path = save_policy(tmp_path / "limited.npz", pol.weights, pol.log_std, meta)
    planner, ls = _planner(policy=str(path), body_rate_max_radps=12.0, angular_acceleration_max_radps2=80.0)
    planner.setup()
    assert planner.limits.as_tuple() == (0.1, 9.0, 80.0)
    from perchbench.trackers.policy import PolicyTracker
    tracker = PolicyTracker(planner.vehicle, ls.target, {"policy": str(path)})
    tracker.reset([None], ls.generate(1, 0), 1.0)
    from perchbench.model import State
    x = ls.generate(1, 0)[0].state(planner.model_vehicle)[None]
    x[:, 15:18] = [0.0, 30.0, 0.0]  # far above the bound: the command must turn the rate back
    u = tracker.command(0.0, State(x))
    span = planner.vehicle.thrust_max_n - planner.vehicle.thrust_min_n
    assert u.min() >= planner.vehicle.thrust_min_n + 0.1 * span - 1e-12
    torque = (u @ planner.vehicle.allocation_matrix.T)[0, 1]
    assert torque < 0


def test_rollout_with_a_motor_model():
    """model_motor_time_constant_s: the rollout's model vehicle has that lag, its motor states start at hover
    and follow the commands with it."""
    planner, ls = _planner(model_motor_time_constant_s=0.03)
    planner.setup()
    assert planner.model_vehicle.motor_time_constant_s == 0.03
    x0 = ls.generate(1, 0)[0].state(planner.model_vehicle)
    states, commands, outcome, k, _ = planner._compiled.run(x0, planner.target.point_m, planner.target.floor_z_m, 3.0)
    assert np.allclose(states[0, 18:22], planner.model_vehicle.hover_thrust_n / 4)
    # first-order lag under a held command, one RK4 step: the gap shrinks by the RK4 polynomial of
    # exp(-h), h = dt / tau
    h = 0.01 / 0.03
    gap = commands[0] - states[0, 18:22]
    kept = 1 - h + h ** 2 / 2 - h ** 3 / 6 + h ** 4 / 24
    np.testing.assert_allclose(commands[0] - states[1, 18:22], gap * kept, rtol=1e-10, atol=1e-12)


def test_rollout_vehicle_run_plans_on_the_flown_vehicle_and_policy_on_the_policys_own():
    """The default (``"run"``) rolls the policy out on the run's vehicle: a crazyflie plan's thrust is the
    crazyflie's (within its motor range, its median near its hover thrust m g), against the 1-kg vehicle's with
    ``"policy"``, which warns that the plans are made for another vehicle. On the policy's own vehicle
    both modes make the same plan to the bit."""
    import warnings
    ls = load_launch_set("paper")
    launch = ls.generate(1, 11)[0]
    small = load_vehicle("crazyflie")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        run = RLPlanner(small, ls.target, NOMINAL)
        run.setup()
    assert run.model_vehicle == small
    plan = run.plan(launch)
    thrust = plan.sample(plan.knot_t_s).thrust_n
    assert np.all(thrust <= 4 * small.thrust_max_n + 1e-9)
    assert 0.5 < np.median(thrust) / small.hover_thrust_n < 2.0
    own = RLPlanner(small, ls.target, {**NOMINAL, "rollout_vehicle": "policy"})
    with pytest.warns(UserWarning, match="rollouts on its own vehicle 'default', flown on 'crazyflie'"):
        own.setup()
    assert own.model_vehicle.name == "default"
    plan = own.plan(launch)
    big = plan.sample(plan.knot_t_s).thrust_n
    assert 0.5 < np.median(big) / own.model_vehicle.hover_thrust_n < 2.0
    assert np.median(big) > 10 * np.median(thrust)
    a = RLPlanner(load_vehicle("default"), ls.target, {**NOMINAL, "rollout_vehicle": "run"}).plan(launch)
    b = RLPlanner(load_vehicle("default"), ls.target, {**NOMINAL, "rollout_vehicle": "policy"}).plan(launch)
    np.testing.assert_array_equal(a.sample(a.knot_t_s).position_m, b.sample(b.knot_t_s).position_m)


def test_aim_correction_shrinks_the_contact_miss():
    """``aim_corrections = 1``: the second rollout, told to perch at (perch point - first miss), misses by
    far less (measured on 200 launches: SD 1.2 -> 0.1 cm); the plan records the aim it used."""
    plain, ls = _planner(aim_corrections=0)
    aimed, _ = _planner()
    launches = ls.generate(10, 4242)
    miss = {}
    for name, planner in (("plain", plain), ("aimed", aimed)):
        ends = [(lambda t: t.sample(np.array([t.duration])).position_m[0])(planner.plan(la)) for la in launches]
        miss[name] = np.hypot(*np.array(ends)[:, 1:3].T)
    assert np.mean(miss["aimed"]) < 0.3 * np.mean(miss["plain"]), miss
    assert np.all(miss["aimed"] <= miss["plain"] + 1e-12)  # never worse: the better rollout is kept
    traj = aimed.plan(launches[0])
    assert traj.aim_point_m[0] == 0.0 and np.hypot(*traj.aim_point_m[1:]) > 0


def test_a_rollout_told_of_a_nearer_wall_runs_on_to_the_real_one():
    """``run(..., wall_x)``: the policy observes its position relative to the aim point, the rollout ends
    when it crosses ``x = wall_x``; its steps replay on the numpy model and policy to 1e-10. Told that the
    wall is 2 cm nearer, the policy reaches the real wall more slowly (told 10 cm, the 1-kg vehicle stops short
    of it: the planner re-aims that far only rollouts that arrive too fast)."""
    from perchbench.command_limits import limit_commands
    from perchbench.model import numpy_backend

    planner, ls = _planner()
    planner.setup()
    veh, pol = planner.model_vehicle, planner.policy
    dt, integ = float(pol.env["dt_s"]), pol.env["integrator"]
    wall = float(planner.target.point_m[0])
    shift = np.array([0.02, 0.0, 0.0])
    aim = np.asarray(planner.target.point_m, dtype=float) - shift
    speeds = []
    for launch in ls.generate(4, 77):
        x0 = launch.state(veh)
        states, commands, outcome, _, _ = planner._compiled.run(x0, aim, planner.target.floor_z_m, 3.0, wall)
        assert outcome == "contact" and states[-2, 0] < wall <= states[-1, 0]
        np.testing.assert_allclose(numpy_backend.step(veh.model_parameters, states[:-1], commands, dt, integ),
                                   states[1:], atol=1e-10)
        u = pol.numpy_policy().thrust(states[:-1], aim, veh.thrust_min_n, veh.thrust_max_n)
        if planner.limits.active:
            u = limit_commands(veh, states[:-1], u, dt, planner.limits)
        np.testing.assert_allclose(u, commands, atol=1e-9)
        plain = planner._compiled.run(x0, aim + shift, planner.target.floor_z_m, 3.0)[0]
        speeds.append((states[-1, 3], plain[-1, 3]))
    assert all(near < far for near, far in speeds), speeds


def test_a_rollout_too_fast_for_the_wall_is_re_aimed_nearer():
    """``brake_corrections``: on the crazyflie, a launch whose rollout hits the wall at more than
    ``normal_speed_max_mps`` (plan_failed without braking) is rolled out again told that the wall is
    ``brake_step_m`` nearer, until it arrives at most ``brake_above_mps``; the plan still ends on the real
    wall, within the contact criteria, and records the aim it used. On the policy's own vehicle no launch
    of a set arrives that fast, and the plans are those without braking, to the bit. (Without braking the
    launch is not left to ``policy_vehicle_fallback``, which would plan it on the policy's vehicle.)"""
    import warnings

    ls = load_launch_set("paper")
    launch = ls.generate(200, 101)[32]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plain = RLPlanner(load_vehicle("crazyflie"), ls.target,
                          {**NOMINAL, "brake_corrections": 0, "policy_vehicle_fallback": False})
        braking = RLPlanner(load_vehicle("crazyflie"), ls.target, NOMINAL)
        plain.setup()
        braking.setup()
    with pytest.raises(PlanFailed, match="hits the wall at"):
        plain.plan(launch)
    plan = braking.plan(launch)
    end = plan.sample(np.array([plan.duration]))
    wall = float(ls.target.point_m[0])
    assert end.position_m[0, 0] == pytest.approx(wall, abs=1e-9)
    assert end.velocity_mps[0, 0] <= braking.config["normal_speed_max_mps"]
    assert 100 * np.hypot(*(end.position_m[0, 1:] - ls.target.point_m[1:])) <= braking.config["contact_error_max_cm"]
    steps = (wall - plan.aim_point_m[0]) / braking.config["brake_step_m"]
    assert 1 <= round(steps) <= braking.config["brake_corrections"] and abs(steps - round(steps)) < 1e-9
    a, _ = _planner()
    b, _ = _planner(brake_corrections=0)
    for la in ls.generate(10, 4242):
        pa, pb = a.plan(la), b.plan(la)
        np.testing.assert_array_equal(pa.sample(pa.knot_t_s).position_m, pb.sample(pb.knot_t_s).position_m)
        assert pa.aim_point_m[0] == wall


def test_default_margins_make_plans_that_pass_the_feasibility_check():
    """The default planning margins (thrust 0.06 of the span, 18 rad/s) sit just inside the harness's
    feasibility check (5 % of each range): the plans pass it, where the rollouts without margins fly the
    motors to their limits and fail it."""
    from perchbench.feasibility import check_feasibility
    from perchbench.run_spec import FEASIBILITY_MARGIN

    margins, ls = _planner()
    free, _ = _planner(thrust_margin=0.0, body_rate_max_radps=20.0)
    launches = ls.generate(10, 4242)
    passed = {name: sum(check_feasibility(p.plan(la), p.vehicle, FEASIBILITY_MARGIN).feasible for la in launches)
              for name, p in (("margins", margins), ("free", free))}
    assert passed["margins"] == 10 and passed["free"] <= 2, passed


def test_a_launch_the_margins_keep_from_the_wall_is_planned_without_them():
    """``margins_fallback``: on the low-margin vehicle a rollout held to the margins misses the perch
    point by more than the contact criterion (plan_failed without the fallback); planned again as the
    policy was trained, it meets the criteria, and its plan then fails the feasibility check. (Without the
    margins fallback the launch is not left to ``policy_vehicle_fallback`` either.)"""
    import warnings
    from pathlib import Path
    from perchbench.feasibility import check_feasibility

    ls = load_launch_set("paper")
    launch = ls.generate(200, 101)[13]
    vehicle = load_vehicle(str(Path(__file__).parents[1] / "benchmarks" / "vehicles" / "default_low_margin.toml"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        strict = RLPlanner(vehicle, ls.target, {**NOMINAL, "margins_fallback": False, "policy_vehicle_fallback": False})
        planner = RLPlanner(vehicle, ls.target, NOMINAL)
        strict.setup()
        planner.setup()
    with pytest.raises(PlanFailed, match="misses the perch point"):
        strict.plan(launch)
    plan = planner.plan(launch)
    end = plan.sample(np.array([plan.duration])).position_m[0]
    assert 100 * np.hypot(*(end[1:] - ls.target.point_m[1:])) <= planner.config["contact_error_max_cm"]
    assert not check_feasibility(plan, vehicle, 0.05).feasible


def _policy_tracker_on_one_plan():
    """(planner, launch set, launch, plan, policy tracker reset on that plan) for one launch of seed 4242."""
    from perchbench.registry import tracker_class

    planner, ls = _planner()
    planner.setup()
    launch = ls.generate(1, 4242)[0]
    plan = planner.plan(launch)
    tracker = tracker_class("policy")(planner.vehicle, ls.target, None)
    tracker.reset([plan], [launch], plan.duration)
    return planner, ls, launch, plan, tracker


def _preflight_miss_cm(tracker, x0: np.ndarray, aim) -> float:
    """How far (cm, in y, z) the tracker's pre-flight rollout from x0 told ``aim`` lands from the perch point."""
    _, hit, _ = tracker.preflight_planner()._rollout_one(x0, np.asarray(aim, dtype=float))
    return 100 * float(np.hypot(*(hit[1:3] - tracker.target.point_m[1:])))


def test_the_policy_tracker_aims_the_policy_by_its_own_rollout_at_its_own_rate():
    """The ``policy`` tracker flies the policy without the planner's margins, every 1 / rate_hz seconds, so
    before the flight it rolls the policy out that way (``policy_aim``): rolled out again, told that aim,
    the policy lands within the aim tolerance; told the perch point, it misses by more. The plan's own aim
    (made under margins, at the policy's period) is another point."""
    from perchbench.registry import tracker_class

    planner, ls, launch, plan, tracker = _policy_tracker_on_one_plan()
    pre = tracker.preflight_planner()
    assert pre._compiled.dt == pytest.approx(1e-3) and pre._as_trained is None
    aim = tracker._aims[0]
    assert not np.allclose(aim, plan.aim_point_m)
    x0 = launch.state(planner.vehicle)
    miss = {name: _preflight_miss_cm(tracker, x0, point) for name, point in (("aimed", aim), ("perch", ls.target.point_m))}
    assert miss["aimed"] <= 0.1 < miss["perch"], miss
    off = tracker_class("policy")(planner.vehicle, ls.target, {"preflight_aim": False, "preflight_trim": False})
    off.reset([plan], [launch], plan.duration)
    np.testing.assert_array_equal(off._aims[0], ls.target.point_m)
    assert off._preflight is None and not off._trims.any()


def test_a_replan_re_aims_the_policy_from_the_new_plans_state():
    """``switch_plan`` rolls the policy out again from the new plan's first state, first aimed where it is
    aimed now: from the launch state itself that rollout lands where the first one did (within the aim
    tolerance, so the aim is kept); from a state 2 cm lower the new aim lands it within 0.1 cm."""
    from perchbench.trajectory import ShiftedTrajectory

    planner, ls, launch, plan, tracker = _policy_tracker_on_one_plan()
    aim = tracker._aims[0].copy()
    tracker.switch_plan(0, plan, 0.0, plan.duration)
    np.testing.assert_array_equal(tracker._aims[0], aim)
    x0 = launch.state(planner.vehicle)
    x0[2] -= 0.02
    lower = planner._plan_from(x0, np.asarray(plan.aim_point_m))
    tracker.switch_plan(0, ShiftedTrajectory(lower, 0.0), 0.0, lower.duration)
    assert not np.array_equal(tracker._aims[0], aim)
    miss = {name: _preflight_miss_cm(tracker, x0, point) for name, point in (("new", tracker._aims[0]), ("old", aim))}
    assert miss["new"] <= 0.1 < miss["old"], miss


def test_a_replan_without_the_plans_attitude_re_aims_from_flatness():
    """A plan with no attitude of its own (a retimed one may have none) is re-aimed from the state flatness
    gives it, as ``replanning.reference_state`` does for every replan: a finite aim within 1 cm of the one
    found from the launch state."""
    from perchbench.trajectory import SampledTrajectory

    planner, ls, launch, plan, tracker = _policy_tracker_on_one_plan()
    s = plan.sample(np.asarray(plan.knot_t_s))
    bare = SampledTrajectory(plan.knot_t_s, s.position_m, s.velocity_mps, s.acceleration_mps2, s.jerk_mps3,
                             yaw_rad=s.yaw_rad)
    aim = tracker._aims[0].copy()
    tracker.switch_plan(0, bare, 0.0, bare.duration)
    assert np.all(np.isfinite(tracker._aims[0]))
    assert 100 * np.hypot(*(tracker._aims[0][1:] - aim[1:])) < 1.0


def test_a_rollout_period_holds_each_command_that_long():
    """``rollout_period_s``: the plan's knots (one per held command) are that far apart, and the plan still
    reaches the perch point; out of its range the setting is refused."""
    planner, ls = _planner(rollout_period_s=0.002)
    planner.setup()
    plan = planner.plan(ls.generate(1, 3)[0])
    steps = np.diff(plan.knot_t_s)
    assert np.allclose(steps[:-2], 0.002)
    end = plan.sample(np.array([plan.duration])).position_m[0]
    assert 100 * np.hypot(*(end[1:] - ls.target.point_m[1:])) <= 0.5
    with pytest.raises(UserInputError, match="rollout_period_s"):
        _planner(rollout_period_s=-1.0)


def test_the_pitch_trim_replays_on_the_model_and_brings_the_plans_upright():
    """``trim = (alpha, d)``: within d of the wall the policy's commands get the angular acceleration alpha
    about world -y, ``u' = A^-1 (A u + [J R^T (-e_y) alpha; 0])`` (then the margins); the steps replay on
    the numpy model to 1e-10 and a positive alpha raises the pitch at the wall. The planner finds alpha by
    secant steps: its plans reach the wall within ``pitch_tolerance_deg`` of 90 deg, where without the trim
    they spread by about a degree, and their contact point stays where it was (to 0.2 cm)."""
    from perchbench.command_limits import limit_commands
    from perchbench.model import numpy_backend

    planner, ls = _planner()
    planner.setup()
    veh, pol = planner.model_vehicle, planner.policy
    dt, integ = float(pol.env["dt_s"]), pol.env["integrator"]
    aim = np.asarray(planner.target.point_m, dtype=float)
    wall, floor = float(aim[0]), planner.target.floor_z_m
    a, a_inv, inertia = veh.allocation_matrix, veh.inverse_allocation_matrix, np.asarray(veh.inertia_kgm2)
    x0 = ls.generate(1, 77)[0].state(veh)
    pitches = []
    for alpha in (0.0, 20.0):
        states, commands, outcome, k, _ = planner._compiled.run(x0, aim, floor, 3.0, wall, (alpha, 0.08))
        assert outcome == "contact"
        u = pol.numpy_policy().thrust(states[:-1], aim, veh.thrust_min_n, veh.thrust_max_n)
        near = wall - states[:-1, 0] < 0.08
        assert alpha == 0 or 3 <= near.sum() <= 20
        for i in np.flatnonzero(near):
            r = states[i, 6:15].reshape(3, 3)
            w = a @ u[i]
            w[:3] += inertia @ (r.T @ np.array([0.0, -1.0, 0.0])) * alpha
            u[i] = a_inv @ w
        u = limit_commands(veh, states[:-1], u, dt, planner.limits)
        np.testing.assert_allclose(u, commands, atol=1e-9)
        np.testing.assert_allclose(numpy_backend.step(veh.model_parameters, states[:-1], commands, dt, integ),
                                   states[1:], atol=1e-10)
        pitches.append(pitch_deg(states[-1, 6:15].reshape(3, 3)))
    assert pitches[1] > pitches[0] + 0.5, pitches
    untrimmed, _ = _planner(pitch_trim_distance_m=0.0)
    ends = {"trim": [], "none": []}
    for la in ls.generate(10, 4242):
        for name, p in (("trim", planner), ("none", untrimmed)):
            plan = p.plan(la)
            ends[name].append((float(pitch_deg(plan.knot_attitude[-1])), *plan.knot_values[0][-1, 1:3]))
    trim, none = np.array(ends["trim"]), np.array(ends["none"])
    assert np.all(np.abs(trim[:, 0] - 90) <= planner.config["pitch_tolerance_deg"] + 1e-9), trim[:, 0]
    assert np.std(none[:, 0]) > 0.5, none[:, 0]
    assert np.max(np.abs(trim[:, 1:] - none[:, 1:])) < 0.002


def test_off_a_vertical_surface_a_trim_that_moves_the_landing_is_aimed_again():
    """On the 150 deg overhang the pitch trim moves the landing point by centimetres. Launches 9 and 28 of
    ``generate(30, 3)`` miss the perch point by more than the criterion once trimmed
    (``trim_aim_corrections = 0`` and no shorter trims, ``trim_distance_fractions = []``: plan_failed);
    aimed at the trimmed miss's correction and trimmed again
    (the default), they plan, land within ``contact_error_max_cm`` and stay trimmed upright. Launch 1 of
    ``generate(100, 3)`` no trim brings within the criterion (5.3 cm at best): its plan is the untrimmed
    rollout, which meets it. On the wall the setting changes nothing: its plans are the wall policies' as
    they were."""
    from perchbench.problem.surface import load_surface

    vehicle = load_vehicle("default")
    ls = load_launch_set("paper").on_surface(load_surface("overhang-150"))
    launches = ls.generate(30, 3)
    once = RLPlanner(vehicle, ls.target, {"trim_aim_corrections": 0, "trim_distance_fractions": []})
    again = RLPlanner(vehicle, ls.target, {"trim_distance_fractions": []})
    for launch in (launches[9], launches[28], ls.generate(100, 3)[1]):
        with pytest.raises(PlanFailed, match="misses the perch point"):
            once.plan(launch)
        plan = again.plan(launch)
        end = plan.sample(np.array([plan.duration])).position_m[0]
        assert 100 * np.linalg.norm(end - ls.target.point_m) <= again.config["contact_error_max_cm"]
        thrust_axis = np.asarray(plan.knot_attitude[-1])[:, 2]
        assert np.degrees(np.arccos(thrust_axis @ ls.target.normal)) <= again.config["pitch_error_max_deg"]
    wall = load_launch_set("paper")
    a, b = RLPlanner(vehicle, wall.target, {"trim_aim_corrections": 0}), RLPlanner(vehicle, wall.target)
    for launch in wall.generate(5, 3):
        assert np.array_equal(a.plan(launch).knot_values[0], b.plan(launch).knot_values[0])


def test_off_a_vertical_surface_a_trim_that_moves_the_landing_is_tried_shorter():
    """``trim_distance_fractions``: on the 150 deg overhang, launches 9 and 109 of ``generate(200, 3)``
    land 2.2 and 3.1 cm from the perch point once trimmed over the full ``pitch_trim_distance_m`` (their
    untrimmed rollouts land within 1 mm, 6 deg short of upright); trimmed over half or a quarter of it, a
    larger angular acceleration over a shorter stretch, they land closer, still upright within the
    criterion (the trim of another distance is the same kernel: its replay is tested above). On the wall
    the setting changes nothing, and a fraction outside (0, 1] is a one-line error."""
    from perchbench.problem.surface import load_surface

    vehicle = load_vehicle("default")
    ls = load_launch_set("paper").on_surface(load_surface("overhang-150"))
    launches = ls.generate(200, 3)
    full = RLPlanner(vehicle, ls.target, {"trim_distance_fractions": []})
    shorter = RLPlanner(vehicle, ls.target)
    assert shorter.config["trim_distance_fractions"] == [0.5, 0.25]

    def miss_cm(plan):
        return 100 * np.linalg.norm(plan.sample(np.array([plan.duration])).position_m[0] - ls.target.point_m)

    for index in (9, 109):
        before, after = full.plan(launches[index]), shorter.plan(launches[index])
        assert miss_cm(before) > 2.0
        assert miss_cm(after) < 0.5 * miss_cm(before), (index, miss_cm(before), miss_cm(after))
        b = np.asarray(after.knot_attitude[-1])[:, 2]  # the thrust axis's pitch onto the normal, in the (v, n) plane
        pitch = np.degrees(np.arctan2(b @ ls.target.normal, b @ ls.target.surface.frame[:, 2]))
        assert abs(pitch - 90.0) <= shorter.config["pitch_error_max_deg"]
    wall = load_launch_set("paper")
    a, b = RLPlanner(vehicle, wall.target, {"trim_distance_fractions": []}), RLPlanner(vehicle, wall.target)
    for launch in wall.generate(5, 3):
        assert np.array_equal(a.plan(launch).knot_values[0], b.plan(launch).knot_values[0])
    with pytest.raises(UserInputError, match="trim_distance_fractions"):
        RLPlanner(vehicle, ls.target, {"trim_distance_fractions": [0.5, 1.5]})


def test_a_rollout_within_the_aim_tolerance_is_not_re_aimed():
    """A replan from a state on its plan, first aimed where the plan was aimed, lands within
    ``aim_tolerance_cm`` of the perch point and takes one rollout; with a zero tolerance it is re-aimed (a
    second rollout). A launch plan, whose first rollout misses by about a centimetre, is re-aimed either way.
    (Without planning margins: this launch's plan lands 0.08 cm from the perch point then, 0.16 cm with them.)"""
    from perchbench.replanning import reference_state
    from perchbench.trajectory import ShiftedTrajectory

    calls = {}
    for tol in (0.1, 0.0):
        planner, ls = _planner(aim_tolerance_cm=tol, thrust_margin=0.0, body_rate_max_radps=20.0)
        planner.setup()
        rollout = planner._rollout_one
        count = [0]

        def counted(x0, aim, compiled=None, rollout=rollout, count=count, planner=planner):
            count[0] += compiled in (None, planner._compiled)  # the plan's own rollouts, under the margins
            return rollout(x0, aim, compiled)

        planner._rollout_one = counted
        launch = ls.generate(1, 4242)[0]
        plan = ShiftedTrajectory(planner.plan(launch), 0.0)
        at_launch = count[0]
        t0 = 0.2  # a knot of the 10 ms rollout
        new = planner.replan(reference_state(planner.vehicle, plan, t0), t0, plan)
        end = new.sample(np.array([new.duration])).position_m[0]
        calls[tol] = (at_launch, count[0] - at_launch, 100 * np.hypot(*end[1:3]))
    assert calls[0.1][0] == calls[0.0][0] == 2, calls
    assert calls[0.1][1] == 1 and calls[0.1][2] <= 0.1, calls
    assert calls[0.0][1] == 2, calls


def test_planning_imports_no_torch():
    code = ("import sys; from perchbench.problem.launches import load_launch_set; from perchbench.problem.vehicle import load_vehicle;"
            "from perchbench.planners.rl import RLPlanner; import perchbench.trackers.policy; ls = load_launch_set('paper');"
            "p = RLPlanner(load_vehicle('default'), ls.target); p.setup(); p.plan(ls.generate(1, 3)[0]);"
            "assert 'torch' not in sys.modules, 'torch imported'")
    subprocess.run([sys.executable, "-c", code], check=True)


def _rows(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def _perched(tmp_path, tracker):
    out = tmp_path / tracker
    assert main(["run", "--planner", "rl", "--tracker", tracker, "--n", "20", "--seed", "4242", "--out", str(out),
                 "--quiet"]) == 0
    rows = _rows(out / "results.csv")
    assert len(rows) == 20
    return sum(r["reason"] == "perched" for r in rows)


def test_shipped_policy_perches_19_of_20(tmp_path):
    """The policy flying the plant itself (``--tracker policy``): measured 20/20 here, 200/200 on seed 2026."""
    assert _perched(tmp_path, "policy") >= 19


def test_shipped_policy_with_pd_geometric_perches_19_of_20(tmp_path):
    """The acceptance check: ``--planner rl`` with the default tracker (plan attitude and angular-acceleration
    feed-forward) perches >= 19 of 20 on a seed not used in training (measured 20/20)."""
    assert _perched(tmp_path, "pd-geometric") >= 19


ROBUST_SETTINGS = Path(__file__).resolve().parents[1] / "benchmarks" / "settings" / "rl_robust.toml"
RANDOMISED_POLICY = Path(__file__).resolve().parents[1] / "planners" / "rl_policy_randomized.npz"


def test_the_defaults_perch_on_the_mismatch_plant_where_the_nominal_policy_does_not(tmp_path):
    """The defaults (the randomised policy, rolled out under margins tighter than it was trained with;
    ``benchmarks/settings/rl_robust.toml`` writes them out) flown under ``mismatch`` on 20 launches of a
    seed used for no tuning: the hybrid perches >= 18 of 20 with each staged tracker (measured 20 and 20),
    where the nominal policy at its own margins (``rl_nominal.toml``) perches <= 2 (measured 0 and 0).
    Each default plan keeps the margins: motor commands inside the 25 % margin, |dOmega/dt| <= 50 rad/s^2
    between knots (to the knots' rounding). The settings file holds the defaults' values."""
    perched = {}
    for name, extra in (("defaults", []), ("nominal", ["--settings", str(SETTINGS / "rl_nominal.toml")])):
        out = tmp_path / name
        assert main(["compare", "--planners", "rl", "--trackers", "pd-geometric,se3", "--scenarios", "mismatch",
                     "--n", "20", "--seed", "31", "--out", str(out), "--quiet", *extra]) == 0
        rows = _rows(out / "results.csv")
        for tracker in ("pd-geometric", "se3"):
            perched[name, tracker] = sum(r["reason"] == "perched" for r in rows if r["tracker"] == tracker)
    assert min(perched["defaults", t] for t in ("pd-geometric", "se3")) >= 18, perched
    assert max(perched["nominal", t] for t in ("pd-geometric", "se3")) <= 2, perched

    ls = load_launch_set("paper")
    planner = RLPlanner(load_vehicle("default"), ls.target, None)
    settings = load_settings_file(ROBUST_SETTINGS)["rl"]
    assert {k: planner.config[k] for k in settings} == settings
    planner.setup()
    vehicle = planner.model_vehicle
    span = vehicle.thrust_max_n - vehicle.thrust_min_n
    margin = planner.config["thrust_margin"]
    for launch in ls.generate(5, 31):
        traj = planner.plan(launch)
        assert np.all(traj.knot_thrust >= 4 * (vehicle.thrust_min_n + margin * span) - 1e-9)
        assert np.all(traj.knot_thrust <= 4 * (vehicle.thrust_max_n - margin * span) + 1e-9)
        rate = np.diff(traj.knot_body_rate, axis=0) / np.diff(traj.knot_t_s)[:, None]
        assert np.max(np.linalg.norm(rate, axis=1)) <= planner.config["angular_acceleration_max_radps2"] * 1.02


def test_a_rollout_slower_than_normal_speed_min_at_the_wall_is_plan_failed():
    """``normal_speed_min_mps``: a rollout that reaches the wall slower than the bound is plan_failed
    (with the reason), one faster keeps its plan to the bit; 0 is no bound."""
    ls = load_launch_set("paper")
    launch = ls.generate(1, 11)[0]
    plan = _planner()[0].plan(launch)
    speed = float(plan.sample(np.array([plan.duration])).velocity_mps[0, 0])
    with pytest.raises(PlanFailed, match=f"reaches the wall at only {speed:.2f} m/s"):
        _planner(normal_speed_min_mps=speed + 0.01)[0].plan(launch)
    same = _planner(normal_speed_min_mps=speed - 0.01)[0].plan(launch)
    np.testing.assert_array_equal(same.knot_values[0], plan.knot_values[0])


def test_the_fallback_policy_plans_the_launches_the_policy_cannot_with_its_own_margins():
    """``fallback_policy``: launches 39 and 65 of seed 31 (the 300 launches there hold 5 such) are
    plan_failed for the randomised policy under an angular-acceleration limit of 50 rad/s^2 and a thrust
    margin of 0.25 (it turns back and times out); with ``fallback_policy = ""`` they are planned by the
    nominal policy at the ``fallback_*`` margins, the very plan that policy makes at those margins, and a
    launch the first policy plans itself keeps its own plan. A missing fallback file is a one-line error
    at construction."""
    ls = load_launch_set("paper")
    launches = ls.generate(300, 31)
    robust = {"policy": str(RANDOMISED_POLICY), "angular_acceleration_max_radps2": 50.0, "thrust_margin": 0.25}
    alone, _ = _planner(**robust)
    with_fallback, _ = _planner(**robust, fallback_policy="", fallback_thrust_margin=NOMINAL["thrust_margin"],
                                fallback_angular_acceleration_max_radps2=NOMINAL["angular_acceleration_max_radps2"])
    defaults, _ = _planner()  # the nominal policy at its margins
    for index in (39, 65):
        with pytest.raises(PlanFailed, match="timeout"):
            alone.plan(launches[index])
        got, want = with_fallback.plan(launches[index]), defaults.plan(launches[index])
        np.testing.assert_array_equal(got.knot_t_s, want.knot_t_s)
        np.testing.assert_array_equal(got.knot_values[0], want.knot_values[0])
    own, again = alone.plan(launches[0]), with_fallback.plan(launches[0])
    np.testing.assert_array_equal(own.knot_values[0], again.knot_values[0])
    with pytest.raises(UserInputError, match="fallback_policy: policy file no-such.npz"):
        _planner(fallback_policy="no-such.npz")
    with pytest.raises(UserInputError, match=r"fallback_thrust_margin must be in \[0, 0.5\), got 0.7"):
        _planner(fallback_policy="", fallback_thrust_margin=0.7)


HEAVY = Path(__file__).resolve().parents[1] / "benchmarks" / "vehicles" / "heavy_thrust_floor.toml"


def test_a_launch_no_rollout_on_the_flown_vehicle_plans_is_planned_on_the_policys_own():
    """``policy_vehicle_fallback``: on a 2.5 kg vehicle with a quarter of the default's pitch authority the
    shipped policy's rollouts reach the wall 30 deg short of upright on launch 1 of seed 3 (60 launches);
    the planner then plans it on the vehicle the policy was trained for, the very plan of
    ``rollout_vehicle = "policy"``. A launch the flown vehicle's rollouts plan keeps that plan, and on the
    policy's own vehicle there is no such fallback."""
    import warnings
    heavy = load_vehicle(str(HEAVY))
    ls = load_launch_set("paper")
    launches = ls.generate(60, 3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a policy flown on a vehicle it was not trained for
        without = RLPlanner(heavy, ls.target, {"policy_vehicle_fallback": False})
        planner = RLPlanner(heavy, ls.target)
        own = RLPlanner(heavy, ls.target, {"rollout_vehicle": "policy"})
        for p in (without, planner, own):
            p.setup()
    with pytest.raises(PlanFailed, match="reaches the wall at pitch"):
        without.plan(launches[1])
    got, want = planner.plan(launches[1]), own.plan(launches[1])
    np.testing.assert_array_equal(got.knot_t_s, want.knot_t_s)
    np.testing.assert_array_equal(got.knot_values[0], want.knot_values[0])
    kept, alone = planner.plan(launches[0]), without.plan(launches[0])
    np.testing.assert_array_equal(kept.knot_values[0], alone.knot_values[0])
    assert not np.array_equal(kept.knot_values[0][-1], own.plan(launches[0]).knot_values[0][-1])
    default = RLPlanner(load_vehicle("default"), ls.target)
    default.setup()
    assert default._on_policy_vehicle is None


def test_rl_trajectory_carries_the_rollout_heading():
    """The rl plan's yaw is the rollout's heading (``thrust_axis_heading``, unwrapped), so the tracker's
    R_c and R_P turn the way the policy turns (it turns through up to ~180 deg of heading while it flips;
    a yaw-0 reference made the tracker flip the other way)."""
    from perchbench.problem.launches import Target
    from perchbench.registry import planner_class
    from perchbench.rotations import rotation_angle, rotation_from_thrust_axis, thrust_axis_heading
    from perchbench.problem.vehicle import load_vehicle

    planner = planner_class("rl")(load_vehicle("default"), Target.default(), None)
    turned = 0.0
    for launch in load_launch_set("paper").generate(4, 4242):
        traj = planner.plan(launch)
        s = traj.sample(traj.knot_t_s)
        assert np.allclose(s.yaw_rad, np.unwrap(thrust_axis_heading(s.attitude)), atol=1e-9)
        assert np.max(np.abs(np.diff(s.yaw_rad))) < np.pi  # unwrapped: no 2 pi jumps
        rebuilt = rotation_from_thrust_axis(s.attitude[0, :, 2], s.yaw_rad[0])
        # launch attitude (tilt <= 7 deg about a horizontal axis): rebuilt up to the yaw-tilt coupling
        assert np.degrees(rotation_angle(rebuilt, s.attitude[0])) < 0.5
        turned = max(turned, abs(s.yaw_rad[-1] - s.yaw_rad[0]))
    assert turned > np.radians(45)


def test_policy_tracker_flies_the_plant(tmp_path):
    out = tmp_path / "pol"
    assert main(["run", "--planner", "rl", "--tracker", "policy", "--n", "5", "--seed", "4242", "--out", str(out),
                 "--quiet"]) == 0
    rows = _rows(out / "results.csv")
    assert len(rows) == 5 and sum(r["reason"] == "perched" for r in rows) >= 4


def test_pitch_trim_commands_add_the_trims_angular_acceleration_near_the_wall_only():
    """pitch_trim_commands: ``u + A^-1 [J R^T (-e_y) alpha; 0]`` for the flights within their trim's
    distance of the wall, the commands unchanged elsewhere and where alpha is 0; the collective thrust is kept."""
    from perchbench.command_limits import pitch_trim_commands
    from perchbench.rotations import rotation_from_thrust_axis

    vehicle = load_vehicle("default")
    rng = np.random.default_rng(5)
    n = 60
    x = np.zeros((n, 22))
    x[:, 0] = rng.uniform(-0.3, 0.0, size=n)
    b_z = rng.normal(size=(n, 3))
    x[:, 6:15] = rotation_from_thrust_axis(b_z / np.linalg.norm(b_z, axis=1, keepdims=True), rng.uniform(-0.5, 0.5, n)).reshape(n, 9)
    x[:, 15:18] = rng.normal(scale=3.0, size=(n, 3))
    u = rng.uniform(1.0, 5.0, size=(n, 4))
    trim = np.column_stack([rng.uniform(-30, 30, n), np.full(n, 0.16)])
    trim[::7, 0] = 0.0
    v = pitch_trim_commands(vehicle, x, u, trim, 0.0)
    near = (-x[:, 0] < 0.16) & (trim[:, 0] != 0)
    assert 10 < near.sum() < n - 10
    np.testing.assert_array_equal(v[~near], u[~near])
    r = x[near, 6:15].reshape(-1, 3, 3)
    d_omega = -r[:, 1, :] * trim[near, :1]  # R^T (-e_y) alpha
    torque = d_omega @ np.asarray(vehicle.inertia_kgm2).T
    np.testing.assert_allclose(v[near], u[near] + torque @ vehicle.inverse_allocation_matrix[:, :3].T, atol=1e-12)
    np.testing.assert_allclose(v.sum(axis=1), u.sum(axis=1), atol=1e-12)


def test_the_policy_tracker_flies_its_rollouts_trim_and_reaches_the_wall_upright_on_the_point():
    """Flown at its default 1 kHz on the nominal plant, the policy told its pre-flight aim and given that
    rollout's trim replays the rollout: every contact within 0.3 deg of 90 and 0.5 cm of the perch point,
    SD <= 0.2 cm in y and z (aimed by a rollout at the policy's own 10 ms period: 0.4 cm in y).
    Without the trim the pitch spreads by more than half a degree; without the aim the contact by more than
    a centimetre somewhere."""
    import perchbench

    flown = {}
    for aim, trim in ((True, True), (True, False), (False, True)):
        df = perchbench.run(planners=["rl"], trackers=["policy"], n=20, seed=31,
                            policy={"preflight_aim": aim, "preflight_trim": trim})
        assert df.success.all()
        flown[aim, trim] = df
    both = flown[True, True]
    assert np.max(np.abs(both.pitch_deg - 90)) < 0.3, both.pitch_deg
    assert np.max(np.hypot(both.contact_y_cm, both.contact_z_cm)) < 0.5
    assert both.contact_y_cm.std() <= 0.2 and both.contact_z_cm.std() <= 0.2
    assert np.std(flown[True, False].pitch_deg) > 0.5
    no_aim = flown[False, True]
    assert np.max(np.hypot(no_aim.contact_y_cm, no_aim.contact_z_cm)) > 1.0


def test_policy_tracker_needs_the_rl_planner(capsys):
    assert main(["run", "--planner", "minsnap", "--tracker", "policy", "--n", "1", "--quiet"]) == 2
    assert "only works with --planner rl" in capsys.readouterr().err


def test_train_without_torch_is_a_one_line_error(monkeypatch, capsys, tmp_path):
    monkeypatch.setitem(sys.modules, "torch", None)
    assert main(["train", "--steps", "10", "--out", str(tmp_path / "t")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "torch" in err[0] and err[0].startswith("perchbench: error:")


@pytest.mark.slow
def test_train_cli_log_curve_checkpoint_and_resume(tmp_path, capsys):
    cfg = tmp_path / "tiny.toml"
    cfg.write_text("[train]\nn_envs = 64\nrollout_len = 8\nepochs = 1\nminibatches = 2\neval_every = 2\n"
                   "eval_n = 16\ncheckpoint_every = 2\n")
    out = tmp_path / "run"
    assert main(["train", "--config", str(cfg), "--steps", "1024", "--out", str(out), "--quiet"]) == 0
    for name in ("log.csv", "learning_curve.png", "checkpoint.pt", "policy.npz", "config.toml"):
        assert (out / name).is_file(), name
    assert len(_rows(out / "log.csv")) == 2
    assert main(["train", "--config", str(cfg), "--steps", "1024", "--out", str(out), "--quiet"]) == 2  # exists
    assert main(["train", "--resume", str(out), "--steps", "2048", "--quiet"]) == 0
    rows = _rows(out / "log.csv")
    assert [int(r["iteration"]) for r in rows] == [1, 2, 3, 4]
    load_policy(out / "policy.npz")
    bad = tmp_path / "bad.toml"
    bad.write_text("[train]\nno_such_key = 1\n")
    assert main(["train", "--config", str(bad), "--out", str(tmp_path / "x"), "--quiet"]) == 2
    assert "no_such_key" in capsys.readouterr().err
