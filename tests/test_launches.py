"""Tests of launch sets (seeded, reproducible, inside their bounds, TOML files and their errors) and of
scenario presets (nominal / mismatch) and the plant vehicle they build."""

from __future__ import annotations

import numpy as np
import pytest

from perchbench.errors import UserInputError
from perchbench.problem.launches import LaunchSet, Target, launch_set_presets, load_launch_set
from perchbench.rotations import to_quaternion
from perchbench.problem.scenario import load_scenario, scenario_presets
from perchbench.problem.vehicle import load_vehicle

GOOD = """
name = "mine"

[launches]
position_min = [-2.0, -0.2, -0.1]
position_max = [-1.0, 0.2, 0.1]
velocity_min = [0.5, -0.1, 0.0]
velocity_max = [1.0, 0.1, 0.2]
tilt_max_deg = 10.0

[target]
point = [0.0, 0.3, 1.0]
floor_z = -0.2
"""


def write(tmp_path, text, name="set.toml"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return str(path)


def stack(launches, attr):
    return np.stack([getattr(launch, attr) for launch in launches])


def one_line_error(func, *args) -> str:
    with pytest.raises(UserInputError) as err:
        func(*args)
    msg = str(err.value)
    assert msg and "\n" not in msg, msg
    return msg


# --------------------------------------------------------------------------------------- reproducible
def test_same_seed_gives_identical_launches():
    ls = load_launch_set("paper")
    a, b = ls.generate(20, seed=3), ls.generate(20, seed=3)
    for attr in ("position_m", "velocity_mps", "rotation", "body_rate_radps"):
        np.testing.assert_array_equal(stack(a, attr), stack(b, attr))
    assert [launch.index for launch in a] == list(range(20))
    # a fresh load of the preset gives the same launches too
    np.testing.assert_array_equal(stack(load_launch_set("paper").generate(20, seed=3), "position_m"),
                                  stack(a, "position_m"))


def test_different_seed_gives_different_launches():
    ls = load_launch_set("paper")
    a, b = ls.generate(20, seed=0), ls.generate(20, seed=1)
    for attr in ("position_m", "velocity_mps", "rotation"):
        assert np.all(np.any(stack(a, attr) != stack(b, attr), axis=tuple(range(1, stack(a, attr).ndim))))


def test_draws_follow_the_documented_order():
    # numpy.random.Generator(PCG64(seed)): positions, velocities, tilt angle, tilt axis azimuth
    ls = load_launch_set("paper")
    n, seed = 8, 42
    rng = np.random.Generator(np.random.PCG64(seed))
    pos = rng.uniform([-1.5, -0.5, -0.5], [-0.5, 0.5, 0.5], size=(n, 3))
    vel = rng.uniform(-0.5, 0.5, size=(n, 3))
    tilt = np.radians(rng.uniform(0.0, 5.0, size=n))
    azimuth = rng.uniform(0.0, 2 * np.pi, size=n)
    launches = ls.generate(n, seed)
    np.testing.assert_array_equal(stack(launches, "position_m"), pos)
    np.testing.assert_array_equal(stack(launches, "velocity_mps"), vel)
    b_z = stack(launches, "rotation")[:, :, 2]
    np.testing.assert_allclose(np.arccos(np.clip(b_z[:, 2], -1, 1)), tilt, atol=1e-7)
    # the tilt axis is horizontal at the drawn azimuth: b_z leans towards (sin az, -cos az, 0)
    lean = b_z[:, :2] / np.linalg.norm(b_z[:, :2], axis=-1, keepdims=True)
    np.testing.assert_allclose(lean, np.stack([np.sin(azimuth), -np.cos(azimuth)], -1), atol=1e-9)


def test_number_of_launches_is_respected():
    ls = load_launch_set("paper")
    assert len(ls.generate(1, 0)) == 1 and len(ls.generate(50, 0)) == 50
    one_line_error(ls.generate, 0, 0)


# ------------------------------------------------------------------------------------------ paper set
def test_paper_set_bounds():
    assert "paper" in launch_set_presets()
    ls = load_launch_set("paper")
    launches = ls.generate(500, seed=0)
    pos, vel = stack(launches, "position_m"), stack(launches, "velocity_mps")
    rot, rates = stack(launches, "rotation"), stack(launches, "body_rate_radps")
    lo, hi = np.array([-1.5, -0.5, -0.5]), np.array([-0.5, 0.5, 0.5])
    assert np.all(pos >= lo) and np.all(pos <= hi)
    assert np.all(np.abs(vel) <= 0.5)
    # and they fill the box (a broken generator that returns the centre would pass the bounds)
    assert np.all(pos.min(0) < lo + 0.02) and np.all(pos.max(0) > hi - 0.02)
    assert np.all(vel.min(0) < -0.48) and np.all(vel.max(0) > 0.48)
    # attitude: rotations, tilted by at most 5 deg, zero body rates
    np.testing.assert_allclose(np.swapaxes(rot, -1, -2) @ rot, np.broadcast_to(np.eye(3), rot.shape), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-14)
    tilt = np.degrees(np.arccos(np.clip(rot[:, 2, 2], -1.0, 1.0)))
    assert tilt.max() <= 5.0 + 1e-9 and tilt.max() > 4.9
    np.testing.assert_array_equal(rates, 0.0)
    # yaw zero: a pure tilt about a horizontal axis, no twist about the vertical (quaternion z = 0) ...
    np.testing.assert_allclose(to_quaternion(rot)[:, 3], 0.0, atol=1e-15)
    # ... so the heading of b_x is zero up to the second-order term of a 5 deg tilt, (1 - cos 5 deg) / 2
    heading = np.arctan2(rot[:, 1, 0], rot[:, 0, 0])
    assert np.max(np.abs(heading)) <= (1 - np.cos(np.radians(5.0))) / 2 + 1e-12
    # target: perch point at the origin, floor 1.5 m below it
    np.testing.assert_array_equal(ls.target.point_m, [0.0, 0.0, 0.0])
    assert ls.target.floor_z_m == -1.5
    assert ls.name == "paper"


def test_to_dict_describes_the_set():
    d = load_launch_set("paper").to_dict()
    assert d["position_min"] == [-1.5, -0.5, -0.5] and d["position_max"] == [-0.5, 0.5, 0.5]
    assert d["velocity_min"] == [-0.5] * 3 and d["velocity_max"] == [0.5] * 3
    assert d["tilt_max_deg"] == 5.0 and d["target"] == {"point": [0.0, 0.0, 0.0], "floor_z": -1.5}


# -------------------------------------------------------------------------------------------- TOML sets
def test_toml_launch_set_loads(tmp_path):
    ls = load_launch_set(write(tmp_path, GOOD))
    assert ls.name == "mine"
    np.testing.assert_array_equal(ls.target.point_m, [0.0, 0.3, 1.0])
    assert ls.target.floor_z_m == -0.2
    assert ls.tilt_max_deg == 10.0
    launches = ls.generate(300, seed=5)
    pos, vel = stack(launches, "position_m"), stack(launches, "velocity_mps")
    rel = pos - [0.0, 0.3, 1.0]  # bounds are relative to the perch point
    assert np.all(rel >= [-2.0, -0.2, -0.1]) and np.all(rel <= [-1.0, 0.2, 0.1])
    assert np.all(vel >= [0.5, -0.1, 0.0]) and np.all(vel <= [1.0, 0.1, 0.2])
    tilt = np.degrees(np.arccos(np.clip(stack(launches, "rotation")[:, 2, 2], -1, 1)))
    assert tilt.max() <= 10.0 + 1e-9 and tilt.max() > 9.5


def test_toml_defaults(tmp_path):
    text = "[launches]\nposition_min = [-1.0, 0.0, 0.0]\nposition_max = [-0.5, 0.0, 0.0]\n"
    ls = load_launch_set(write(tmp_path, text, "minimal.toml"))
    assert ls.name == "minimal"
    np.testing.assert_array_equal(ls.target.point_m, [0.0, 0.0, 0.0])
    assert ls.target.floor_z_m == pytest.approx(-1.5)  # 1.5 m below the perch point
    launch = ls.generate(3, 0)[0]
    np.testing.assert_array_equal(launch.velocity_mps, 0.0)
    np.testing.assert_allclose(launch.rotation, np.eye(3), atol=1e-15)  # no tilt by default
    # the floor default follows the perch point
    text2 = text + "[target]\npoint = [0.0, 0.0, 2.0]\n"
    text2 = text2.replace("[-1.0, 0.0, 0.0]", "[-1.0, 0.0, -1.0]")
    assert load_launch_set(write(tmp_path, text2, "raised.toml")).target.floor_z_m == pytest.approx(0.5)


def test_malformed_toml(tmp_path):
    msg = one_line_error(load_launch_set, write(tmp_path, "[launches\nposition_min = [", "broken.toml"))
    assert "broken.toml" in msg and "TOML" in msg


def test_missing_file(tmp_path):
    msg = one_line_error(load_launch_set, str(tmp_path / "nowhere.toml"))
    assert "nowhere.toml" in msg and "not found" in msg
    msg = one_line_error(load_launch_set, "no-such-set")
    assert "no-such-set" in msg and "paper" in msg  # names the allowed values


@pytest.mark.parametrize("x_max", ["0.0", "0.3"])
def test_set_at_or_behind_the_wall(tmp_path, x_max):
    text = GOOD.replace("position_max = [-1.0, 0.2, 0.1]", f"position_max = [{x_max}, 0.2, 0.1]")
    msg = one_line_error(load_launch_set, write(tmp_path, text))
    assert "wall" in msg and "x" in msg


def test_wall_check_in_direct_construction():
    with pytest.raises(UserInputError, match="wall"):
        LaunchSet("direct", np.array([-1.0, 0, 0]), np.array([0.0, 0, 0]), np.zeros(3), np.zeros(3), 0.0,
                  Target.default())


@pytest.mark.parametrize("old, new, culprit", [
    ('name = "mine"', 'name = "mine"\ncolour = "red"', "colour"),
    ("tilt_max_deg = 10.0", "tilt_max_deg = 10.0\nyaw_max_deg = 3.0", "yaw_max_deg"),
    ("floor_z = -0.2", "floor_z = -0.2\nceiling_z = 3.0", "ceiling_z"),
    ("[target]", "[targets]", "targets"),
])
def test_unknown_keys(tmp_path, old, new, culprit):
    msg = one_line_error(load_launch_set, write(tmp_path, GOOD.replace(old, new)))
    assert culprit in msg and "allowed" in msg


@pytest.mark.parametrize("old, new, word", [
    ("position_min = [-2.0, -0.2, -0.1]", "position_min = [-2.0, -0.2]", "position_min"),
    ("position_min = [-2.0, -0.2, -0.1]", 'position_min = "far"', "position_min"),
    ("position_min = [-2.0, -0.2, -0.1]", "position_min = [-0.5, -0.2, -0.1]", "position_min"),  # min > max
    ("velocity_max = [1.0, 0.1, 0.2]", "velocity_max = [0.0, 0.1, 0.2]", "velocity_min"),  # min > max
    ("tilt_max_deg = 10.0", "tilt_max_deg = -1.0", "tilt_max_deg"),
    ("tilt_max_deg = 10.0", "tilt_max_deg = 95.0", "tilt_max_deg"),
    ("tilt_max_deg = 10.0", 'tilt_max_deg = "steep"', "tilt_max_deg"),
    ("floor_z = -0.2", "floor_z = 1.5", "floor"),  # launches below the floor
])
def test_bad_values(tmp_path, old, new, word):
    assert old in GOOD
    msg = one_line_error(load_launch_set, write(tmp_path, GOOD.replace(old, new)))
    assert word in msg


def test_missing_launches_table(tmp_path):
    msg = one_line_error(load_launch_set, write(tmp_path, '[target]\npoint = [0.0, 0.0, 0.0]\n'))
    assert "launches" in msg


# ------------------------------------------------------------------------------------------- scenarios
def test_scenario_presets():
    assert {"nominal", "mismatch"} <= set(scenario_presets())
    nominal = load_scenario("nominal")
    assert nominal.name == "nominal"
    assert nominal.mass_scale == 1.0 and nominal.inertia_scale == 1.0
    assert nominal.motor_time_constant_s is None and nominal.actuation_delay_s == 0.0
    mismatch = load_scenario("mismatch")
    assert mismatch.name == "mismatch"
    assert mismatch.mass_scale == pytest.approx(1.15)  # +15 %
    assert mismatch.inertia_scale == pytest.approx(1.20)  # +20 %
    assert mismatch.motor_time_constant_s == pytest.approx(0.030)  # 30 ms motor lag
    assert mismatch.actuation_delay_s == pytest.approx(0.010)  # 10 ms delay
    assert load_scenario().name == "nominal"


def test_plant_vehicle_scales_mass_and_inertia():
    nominal = load_vehicle("default")
    plant = load_scenario("mismatch").plant_vehicle(nominal)
    assert plant.mass_kg == pytest.approx(1.15 * nominal.mass_kg, rel=1e-15)
    np.testing.assert_allclose(plant.inertia_kgm2, 1.2 * nominal.inertia_kgm2, rtol=1e-15)
    assert plant.motor_time_constant_s == pytest.approx(0.03)
    # what the scenario does not touch stays nominal
    assert plant.arm_length_m == nominal.arm_length_m
    assert plant.torque_coefficient_m == nominal.torque_coefficient_m
    assert plant.thrust_max_n == nominal.thrust_max_n and plant.thrust_min_n == nominal.thrust_min_n
    np.testing.assert_allclose(plant.allocation_matrix, nominal.allocation_matrix, rtol=0)
    # the nominal vehicle itself is untouched (planners and trackers keep it)
    assert nominal.mass_kg == 1.0 and nominal.motor_time_constant_s == 0.0
    same = load_scenario("nominal").plant_vehicle(nominal)
    assert same.to_dict() | {"name": nominal.name} == nominal.to_dict()
    # a nominal scenario keeps the vehicle's own motor lag
    lagged = nominal.scaled(motor_time_constant_s=0.02)
    assert load_scenario("nominal").plant_vehicle(lagged).motor_time_constant_s == 0.02


def test_scenario_toml_file_and_errors(tmp_path):
    good = '[scenario]\nname = "heavy"\nmass_scale = 1.3\nactuation_delay_s = 0.005\n'
    sc = load_scenario(write(tmp_path, good, "heavy.toml"))
    assert sc.name == "heavy" and sc.mass_scale == 1.3 and sc.inertia_scale == 1.0
    assert sc.actuation_delay_s == 0.005 and sc.motor_time_constant_s is None
    msg = one_line_error(load_scenario, write(tmp_path, good + "wind_mps = 3.0\n", "windy.toml"))
    assert "wind_mps" in msg
    msg = one_line_error(load_scenario, write(tmp_path, good.replace("1.3", "-1.0"), "neg.toml"))
    assert "mass_scale" in msg
    msg = one_line_error(load_scenario, write(tmp_path, good.replace("0.005", "-0.01"), "neg2.toml"))
    assert "actuation_delay_s" in msg
    msg = one_line_error(load_scenario, write(tmp_path, good.replace("1.3", '"big"'), "str.toml"))
    assert "mass_scale" in msg
    msg = one_line_error(load_scenario, "windy")
    assert "nominal" in msg and "mismatch" in msg
    one_line_error(load_scenario, str(tmp_path / "absent.toml"))


def test_a_launch_knows_its_acceleration():
    """Motors at hover thrust: a level launch does not accelerate, one tilted by theta about y accelerates
    g (sin theta, 0, cos theta - 1), as the model's derivative at the launch state says."""
    from perchbench.model import numpy_backend
    from perchbench.problem.launches import Launch
    from perchbench.problem.vehicle import load_vehicle
    from perchbench.rotations import expm_so3

    vehicle = load_vehicle("crazyflie")
    level = Launch(0, np.zeros(3), np.zeros(3), np.eye(3), np.zeros(3))
    np.testing.assert_allclose(level.acceleration_mps2(vehicle), 0.0, atol=1e-12)
    theta = 0.3
    tilted = Launch(1, np.zeros(3), np.ones(3), expm_so3(np.array([[0.0, theta, 0.0]]))[0], np.zeros(3))
    g = vehicle.gravity_mps2
    np.testing.assert_allclose(tilted.acceleration_mps2(vehicle), [g * np.sin(theta), 0.0, g * (np.cos(theta) - 1)],
                               atol=1e-12)
    x = tilted.state(vehicle)
    model = numpy_backend.derivative(vehicle.model_parameters, x[None], x[None, 18:22])[0, 3:6]
    np.testing.assert_allclose(tilted.acceleration_mps2(vehicle), model, atol=1e-12)
