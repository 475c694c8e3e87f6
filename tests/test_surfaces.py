"""Tests of perch surfaces: the frame and its presets, launch sets in front of a surface, the contact
crossing on inclined planes, the surface metrics, every planner's terminal constraints on an incline,
bad surface input, and the docs' generated tables (end-to-end runs: ``test_surface_runs.py``)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from perchbench.cli import main
from perchbench.errors import UserInputError
from perchbench.metrics import SuccessCriteria, flight_metrics
from perchbench.problem.contact import interpolate_crossing
from perchbench.problem.launches import Target, load_launch_set
from perchbench.problem.surface import WALL, Surface, load_surface, surface_presets
from perchbench.problem.vehicle import load_vehicle
from perchbench.rotations import axis_angle
from perchbench.simulation import FlightResult

VEHICLE = load_vehicle("default")


def on(surface: str | Surface) -> Target:
    return load_launch_set("paper").on_surface(load_surface(surface)).target


# ------------------------------------------------------------------------------------ the frame
@pytest.mark.parametrize("name", surface_presets())
def test_every_preset_frame_is_a_right_handed_rotation_with_the_normal_at_its_incline(name):
    s = load_surface(name)
    r = s.frame
    assert np.allclose(r.T @ r, np.eye(3), atol=1e-15) and np.isclose(np.linalg.det(r), 1.0)
    assert np.allclose(r[:, 0], -s.normal) and np.allclose(np.cross(s.tangent_u, s.tangent_v), -s.normal)
    assert math.degrees(math.acos(np.clip(s.normal[2], -1, 1))) == pytest.approx(s.incline_deg, abs=1e-12)
    assert abs(s.tangent_u[2]) < 1e-15  # u is horizontal
    # the perch attitude has its thrust axis on the normal and is the paper's construction at psi_S
    from perchbench.rotations import rotation_from_thrust_axis
    assert np.allclose(s.perch_attitude(), rotation_from_thrust_axis(s.normal, math.radians(s.yaw_deg)), atol=1e-12)


def test_the_wall_frame_is_exactly_the_identity_and_the_presets_span_floor_to_ceiling():
    assert np.array_equal(WALL.frame, np.eye(3)) and np.array_equal(WALL.normal, [-1.0, 0.0, 0.0])
    inclines = {n: load_surface(n).incline_deg for n in surface_presets() if not load_surface(n).moves}
    assert inclines == {"wall": 90, "floor": 0, "incline-30": 30, "incline-60": 60, "overhang-120": 120,
                        "overhang-150": 150, "ceiling": 180}
    moving = {n: load_surface(n).incline_deg for n in surface_presets() if load_surface(n).moves}
    assert moving == {"moving-1mps": 90, "moving-3mps": 90, "heave-deck": 0, "truck-lid": 60}
    assert np.array_equal(load_surface("floor").normal, [0.0, 0.0, 1.0])
    assert np.array_equal(load_surface("ceiling").normal, [0.0, 0.0, -1.0])


def test_a_normal_in_the_file_gives_its_incline_and_heading(tmp_path):
    path = tmp_path / "tilted.toml"
    path.write_text('[surface]\nnormal = [0.0, -2.0, 2.0]\n')
    s = load_surface(str(path))
    assert s.incline_deg == pytest.approx(45.0) and s.heading_deg == pytest.approx(-90.0)
    assert np.allclose(s.normal, [0.0, -math.sqrt(0.5), math.sqrt(0.5)])
    assert s.name == "tilted"


# ------------------------------------------------------------------------------------ launches
@pytest.mark.parametrize("name", ["floor", "incline-60", "ceiling"])
def test_launches_lie_in_the_paper_cube_in_front_of_the_surface(name):
    ls = load_launch_set("paper").on_surface(load_surface(name))
    target = ls.target
    launches = ls.generate(300, 5)
    pos = np.stack([la.position_m for la in launches])
    local = (pos - target.point_m) @ target.surface.frame  # back in the surface frame
    assert np.all(local >= ls.position_min_m - 1e-12) and np.all(local <= ls.position_max_m + 1e-12)
    d = target.distance_m(pos)
    assert np.all((d >= 0.5 - 1e-12) & (d <= 1.5 + 1e-12))
    assert np.all(pos[:, 2] > target.floor_z_m)
    wall = load_launch_set("paper").generate(300, 5)  # the same draws, turned
    assert np.allclose(local, np.stack([la.position_m for la in wall]), atol=1e-12)


def test_the_wall_launch_set_is_the_paper_set_digit_for_digit():
    a = load_launch_set("paper").generate(50, 9)
    b = load_launch_set("paper").on_surface(load_surface("wall")).generate(50, 9)
    for x, y in zip(a, b):
        assert np.array_equal(x.position_m, y.position_m) and np.array_equal(x.velocity_mps, y.velocity_mps)
        assert np.array_equal(x.rotation, y.rotation)


def test_a_launch_box_through_the_ground_is_an_input_error():
    with pytest.raises(UserInputError, match="floor_below_perch_m"):
        load_launch_set("paper").on_surface(Surface("low-ceiling", 180.0))  # ground 1.5 m below: box reaches it


# ------------------------------------------------------------------------------------ contact
def test_the_crossing_of_an_inclined_plane_matches_the_analytic_point():
    target = on("incline-30")
    n = target.normal
    # a straight step from 2 cm in front of the plane to 1 cm behind it, along -n plus an in-plane drift
    drift = 0.3 * target.surface.tangent_v
    before, after = np.zeros(22), np.zeros(22)
    before[0:3] = target.point_m + 0.02 * n
    after[0:3] = target.point_m - 0.01 * n + drift * 0.001
    before[6:15] = after[6:15] = np.eye(3).ravel()
    c = interpolate_crossing(before, after, 1.0, 0.001, target)
    s = 2.0 / 3.0
    assert c.time_s == pytest.approx(1.0 + s * 0.001, abs=1e-15)
    assert np.allclose(c.position_m, target.point_m + s * drift * 0.001, atol=1e-15)
    assert abs(float(target.distance_m(c.position_m))) < 1e-15


def _contact(target, offset_uv, thrust_axis, velocity):
    surface = target.surface
    position = target.point_m + offset_uv[0] * surface.tangent_u + offset_uv[1] * surface.tangent_v
    b = np.asarray(thrust_axis, float) / np.linalg.norm(thrust_axis)
    from perchbench.rotations import rotation_from_thrust_axis
    r = rotation_from_thrust_axis(b, math.radians(surface.yaw_deg))
    return FlightResult("contact", 1.0, position, np.asarray(velocity, float), r, np.zeros(3), 0.0)


def test_metrics_are_measured_in_the_surface_frame():
    target = on("incline-60")
    s = target.surface
    tilt = axis_angle(s.tangent_u, math.radians(4.0))  # 4 deg about u: pitch 86 or 94
    b = tilt @ s.normal
    vel = -0.8 * s.normal + 0.1 * s.tangent_u
    row = flight_metrics(_contact(target, (0.01, -0.02), b, vel), target, SuccessCriteria())
    assert row["contact_u_cm"] == pytest.approx(1.0) and row["contact_v_cm"] == pytest.approx(-2.0)
    assert row["contact_error_cm"] == pytest.approx(math.hypot(1.0, 2.0))
    assert row["attitude_error_deg"] == pytest.approx(4.0) and abs(row["pitch_deg"] - 90.0) == pytest.approx(4.0)
    assert row["normal_speed_mps"] == pytest.approx(0.8) and row["tangential_speed_mps"] == pytest.approx(0.1)
    assert row["reason"] == "perched"
    strict = SuccessCriteria(attitude_error_max_deg=3.0)
    assert flight_metrics(_contact(target, (0.01, -0.02), b, vel), target, strict)["reason"] == "bad_attitude"
    slow = SuccessCriteria(normal_speed_min_mps=0.9)
    assert flight_metrics(_contact(target, (0.01, -0.02), b, vel), target, slow)["reason"] == "too_fast"
    sliding = SuccessCriteria(tangential_speed_max_mps=0.05)
    assert flight_metrics(_contact(target, (0.01, -0.02), b, vel), target, sliding)["reason"] == "too_fast"


def test_a_contact_off_the_plate_is_missed():
    target = load_launch_set("paper").on_surface(Surface("plate", 60.0, plate_size_m=(0.02, 0.5))).target
    good = flight_metrics(_contact(target, (0.009, 0.0), target.normal, -target.normal), target, SuccessCriteria())
    off = flight_metrics(_contact(target, (0.011, 0.0), target.normal, -target.normal), target, SuccessCriteria())
    assert good["reason"] == "perched" and off["reason"] == "missed"


# ------------------------------------------------------------------------------------ planners
def test_minsnap_meets_its_terminal_conditions_on_an_incline():
    from perchbench.planners.minsnap import MinSnapPlanner
    ls = load_launch_set("paper").on_surface(load_surface("incline-60"))
    planner = MinSnapPlanner(VEHICLE, ls.target)
    n = ls.target.normal
    for launch in ls.generate(5, 11):
        plan = planner.plan(launch)
        end = plan.sample(np.array([plan.duration]))
        assert np.allclose(end.position_m[0], ls.target.point_m, atol=1e-6)
        assert np.allclose(end.velocity_mps[0], -planner.config["normal_speed_mps"] * n, atol=1e-6)
        thrust = end.acceleration_mps2[0] + np.array([0.0, 0.0, VEHICLE.gravity_mps2])
        assert np.allclose(thrust / np.linalg.norm(thrust), n, atol=1e-6)
        inside = plan.sample(np.linspace(0.0, plan.duration, 400)[:-1])
        assert np.all(ls.target.distance_m(inside.position_m) > -1e-6)


def test_minsnap_grows_its_perch_thrust_past_a_vertical_surface_and_plans_an_overhang():
    from perchbench.planners.minsnap import MinSnapPlanner
    a_h = 9.81
    assert MinSnapPlanner(VEHICLE, on("wall")).perch_thrust_mps2 == a_h
    assert MinSnapPlanner(VEHICLE, on("incline-60")).perch_thrust_mps2 == a_h
    ls = load_launch_set("paper").on_surface(load_surface("overhang-120"))
    planner = MinSnapPlanner(VEHICLE, ls.target)
    assert planner.perch_thrust_mps2 == pytest.approx(2 * a_h)
    for launch in ls.generate(3, 11):
        plan = planner.plan(launch)
        end = plan.sample(np.array([plan.duration]))
        thrust = end.acceleration_mps2[0] + np.array([0.0, 0.0, VEHICLE.gravity_mps2])
        assert np.allclose(thrust, 2 * a_h * ls.target.normal, atol=1e-6)
    # 150 deg would need 3 a_h, beyond the motors: the wall's a_h
    assert MinSnapPlanner(VEHICLE, on("overhang-150")).perch_thrust_mps2 == a_h


def test_collocation_meets_its_terminal_constraints_on_an_incline():
    from perchbench.planners.collocation import CollocationPlanner
    ls = load_launch_set("paper").on_surface(load_surface("incline-30"))
    planner = CollocationPlanner(VEHICLE, ls.target)
    s = ls.target.surface
    c = planner.config
    for launch in ls.generate(3, 11):
        plan = planner.plan(launch)
        end = plan.sample(np.array([plan.duration]))
        assert np.allclose(end.position_m[0], ls.target.point_m, atol=1e-6)
        b = end.attitude[0][:, 2]
        assert abs(b @ s.tangent_u) < 1e-6 and abs(b @ s.tangent_v) < 1e-6 and b @ s.normal > 0.99
        normal_speed = -end.velocity_mps[0] @ s.normal
        assert c["normal_speed_min_mps"] - 1e-6 <= normal_speed <= c["normal_speed_max_mps"] + 1e-6
        tangential = math.hypot(end.velocity_mps[0] @ s.tangent_u, end.velocity_mps[0] @ s.tangent_v)
        assert tangential <= c["tangential_speed_max_mps"] + 1e-6
        points = planner.last_solution.states[:-1, 0:3]
        assert np.all(ls.target.distance_m(points) >= -1e-6)


def test_collocation_plans_the_crazyflie_on_the_wall():
    """The terminal thrust floor is a fraction of the weight: a 27 g vehicle can meet it."""
    from perchbench.planners.collocation import CollocationPlanner
    ls = load_launch_set("paper")
    crazyflie = load_vehicle("crazyflie")
    planner = CollocationPlanner(crazyflie, ls.target)
    for launch in ls.generate(3, 2):
        plan = planner.plan(launch)
        assert np.allclose(plan.sample(np.array([plan.duration])).position_m[0], ls.target.point_m, atol=1e-6)


def test_rl_refuses_a_surface_its_policy_was_not_trained_on_in_one_line(capsys, tmp_path):
    code = main(["run", "--planner", "rl", "--surface", "incline-60", "--n", "1", "--out", str(tmp_path / "o"),
                 "--set", "rl.surface_policy=nominal"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "trained on the wall (incline 90 deg) only" in err, err
    assert not (tmp_path / "o").exists()
    code = main(["run", "--planner", "rl", "--tracker", "policy", "--surface", "floor", "--n", "1",
                 "--out", str(tmp_path / "p"), "--set", "policy.surface_policy=randomized"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and err.startswith("perchbench: error: tracker 'policy': surface_policy "
                                                                  "'randomized' was trained on the wall"), err
    assert not (tmp_path / "p").exists()


# ------------------------------------------------------------------------------------ input and docs
BAD_SURFACES = {
    "zero normal": ("[surface]\nnormal = [0.0, 0.0, 0.0]\n", "non-zero vector"),
    "incline outside [0, 180]": ("[surface]\nincline_deg = 200.0\n", "incline_deg must be in [0, 180]"),
    "unknown key": ("[surface]\nincline_deg = 30.0\ntilt = 3\n", "tilt"),
    "bad plate": ("[surface]\nincline_deg = 30.0\nplate_size = [0.2, -1.0]\n", "plate_size"),
}


@pytest.mark.parametrize("case", sorted(BAD_SURFACES))
def test_a_bad_surface_file_is_one_line_exit_2_and_creates_nothing(case, capsys, tmp_path):
    text, needle = BAD_SURFACES[case]
    path = tmp_path / "surface.toml"
    path.write_text(text)
    code = main(["run", "--planner", "minsnap", "--surface", str(path), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("perchbench: error: ") and err.count("\n") == 1 and needle in err, err
    assert not (tmp_path / "o").exists()


def test_an_unknown_surface_and_a_box_through_the_ground_are_one_line_errors(capsys, tmp_path):
    assert main(["run", "--planner", "minsnap", "--surface", "roof", "--out", str(tmp_path / "o")]) == 2
    assert "unknown surface 'roof'" in capsys.readouterr().err
    path = tmp_path / "low.toml"
    path.write_text("[surface]\nincline_deg = 180.0\n")
    assert main(["run", "--planner", "minsnap", "--surface", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "above the floor" in err
    assert not (tmp_path / "o").exists()


def test_the_surface_tables_in_the_docs_are_the_command_s_output():
    """The surface tables of docs/surfaces.md and docs/rl.md are generated from their committed CSVs in
    docs/results/, not pasted."""
    from run_helpers import benchmark_script

    root = Path(__file__).parent.parent
    module = benchmark_script("surface_table")
    made = module.table(module.rows([root / "docs" / "results" / "surfaces" / "results.csv"]))
    text = (root / "docs" / "surfaces.md").read_text(encoding="utf-8")
    committed = text.split("<!-- surface-table -->\n", 1)[1].split("\n<!-- /surface-table -->", 1)[0]
    assert committed == made
    # rl's held-out tables (docs/rl.md) and the vehicles' (docs/surfaces.md, the first table of each)
    rl_text = (root / "docs" / "rl.md").read_text(encoding="utf-8")
    assert module.table(module.rows([root / "docs" / "results" / "rl-surfaces" / "held_out_seed21.csv"])) in rl_text
    for name in ("crazyflie", "light_lag", "heavy_thrust_floor"):
        first = module.table(module.rows([root / "docs" / "results" / "vehicles" / f"{name}.csv"])).split("\n\n")[0]
        assert f"`{name}`:\n\n{first}\n" in text, name
