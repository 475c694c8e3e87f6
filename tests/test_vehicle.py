"""Tests of perchbench.problem.vehicle: presets, TOML files, validation messages, the allocation matrix."""

from __future__ import annotations

import numpy as np
import pytest

from perchbench.errors import UserInputError
from perchbench.problem.vehicle import Vehicle, load_vehicle, vehicle_from_dict, vehicle_presets

DEFAULT_FIELDS = {
    "mass_kg": 1.0,
    "inertia_kgm2": [0.0023, 0.0023, 0.004],
    "arm_length_m": 0.17,
    "torque_coefficient_m": 0.016,
    "thrust_min_n": 0.0,
    "thrust_max_n": 6.5,
    "motor_time_constant_s": 0.0,
}


def write_toml(path, fields: dict, table: str | None = "vehicle") -> str:
    lines = [f"[{table}]"] if table else []
    for key, value in fields.items():
        if isinstance(value, str):
            lines.append(f'{key} = "{value}"')
        elif isinstance(value, bool):
            lines.append(f"{key} = {'true' if value else 'false'}")
        elif isinstance(value, list):
            lines.append(f"{key} = {value!r}")
        else:
            lines.append(f"{key} = {value!r}")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return str(path)


# ------------------------------------------------------------------------------------------- presets
def test_presets_listed():
    assert {"default", "crazyflie"} <= set(vehicle_presets())


def test_default_preset_has_the_issue_figures():
    v = load_vehicle("default")
    assert v.mass_kg == 1.0
    np.testing.assert_array_equal(v.inertia_kgm2, np.diag([0.0023, 0.0023, 0.004]))
    assert v.arm_length_m == 0.17
    assert v.torque_coefficient_m == 0.016
    assert v.thrust_min_n == 0.0
    assert v.thrust_max_n == 6.5
    assert v.motor_time_constant_s == 0.0
    assert v.gravity_mps2 == 9.81
    np.testing.assert_array_equal(v.gravity_vector, [0.0, 0.0, -9.81])
    assert v.hover_thrust_n == pytest.approx(9.81)
    assert load_vehicle().to_dict() == v.to_dict()  # "default" is the default


def test_crazyflie_preset_is_plausible():
    v = load_vehicle("crazyflie")
    assert 0.02 < v.mass_kg < 0.04  # 27 g
    assert 0.03 < v.arm_length_m < 0.06
    assert np.all(np.diag(v.inertia_kgm2) < 1e-4)
    assert 4 * v.thrust_max_n > v.hover_thrust_n  # can hover


def test_unknown_preset_names_allowed_values():
    with pytest.raises(UserInputError) as err:
        load_vehicle("no-such-vehicle")
    msg = str(err.value)
    assert "no-such-vehicle" in msg and "default" in msg and "crazyflie" in msg
    assert "\n" not in msg


# ---------------------------------------------------------------------------------------------- TOML
def test_toml_with_the_field_names_loads(tmp_path):
    fields = dict(DEFAULT_FIELDS, mass_kg=1.3, motor_time_constant_s=0.02, body_rate_max_radps=15.0)
    v = load_vehicle(write_toml(tmp_path / "mine.toml", fields))
    assert v.name == "mine"
    assert v.mass_kg == 1.3
    assert v.motor_time_constant_s == 0.02
    assert v.body_rate_max_radps == 15.0
    np.testing.assert_array_equal(v.inertia_kgm2, np.diag([0.0023, 0.0023, 0.004]))


def test_toml_without_table_and_with_full_inertia_loads(tmp_path):
    inertia = [[0.003, 0.0001, 0.0], [0.0001, 0.004, 0.0], [0.0, 0.0, 0.005]]
    fields = dict(DEFAULT_FIELDS, inertia_kgm2=inertia, name="full")
    del fields["motor_time_constant_s"]  # optional, defaults to 0
    v = load_vehicle(write_toml(tmp_path / "v.toml", fields, table=None))
    assert v.name == "full"
    np.testing.assert_array_equal(v.inertia_kgm2, np.array(inertia))
    assert v.motor_time_constant_s == 0.0


def test_to_dict_round_trips():
    v = load_vehicle("default")
    d = v.to_dict()
    for key in ("mass_kg", "inertia_kgm2", "arm_length_m", "torque_coefficient_m", "thrust_min_n",
                "thrust_max_n", "motor_time_constant_s"):
        assert key in d
    d.pop("gravity_mps2")
    assert vehicle_from_dict(d, "roundtrip").to_dict() == v.to_dict()


def _load_error(tmp_path, fields, name="bad.toml") -> str:
    with pytest.raises(UserInputError) as err:
        load_vehicle(write_toml(tmp_path / name, fields))
    msg = str(err.value)
    assert "\n" not in msg, msg
    return msg


@pytest.mark.parametrize("field", ["mass_kg", "inertia_kgm2", "arm_length_m", "torque_coefficient_m",
                                   "thrust_min_n", "thrust_max_n"])
def test_missing_field_is_named(tmp_path, field):
    fields = dict(DEFAULT_FIELDS)
    del fields[field]
    msg = _load_error(tmp_path, fields)
    assert field in msg and "missing" in msg


@pytest.mark.parametrize("field", ["mass_kg", "arm_length_m", "torque_coefficient_m", "thrust_min_n",
                                   "motor_time_constant_s"])
def test_negative_value_is_named(tmp_path, field):
    msg = _load_error(tmp_path, dict(DEFAULT_FIELDS, **{field: -0.5}))
    assert field in msg


def test_zero_mass_is_rejected(tmp_path):
    assert "mass_kg" in _load_error(tmp_path, dict(DEFAULT_FIELDS, mass_kg=0.0))


@pytest.mark.parametrize("field", ["mass_kg", "arm_length_m", "thrust_max_n", "motor_time_constant_s"])
@pytest.mark.parametrize("value", ["heavy", True])
def test_non_number_is_named(tmp_path, field, value):
    msg = _load_error(tmp_path, dict(DEFAULT_FIELDS, **{field: value}))
    assert field in msg and "number" in msg


def test_non_finite_is_named(tmp_path):
    path = tmp_path / "nan.toml"
    write_toml(path, DEFAULT_FIELDS)
    path.write_text(path.read_text().replace("mass_kg = 1.0", "mass_kg = nan"))
    assert "nan" in path.read_text()
    with pytest.raises(UserInputError, match="mass_kg"):
        load_vehicle(str(path))


def test_non_number_inertia_is_named(tmp_path):
    msg = _load_error(tmp_path, dict(DEFAULT_FIELDS, inertia_kgm2=["a", "b", "c"]))
    assert "inertia_kgm2" in msg
    msg = _load_error(tmp_path, dict(DEFAULT_FIELDS, inertia_kgm2=[0.1, 0.2]))
    assert "inertia_kgm2" in msg


@pytest.mark.parametrize("thrust_min", [6.5, 7.0])
def test_thrust_min_not_below_max_is_named(tmp_path, thrust_min):
    msg = _load_error(tmp_path, dict(DEFAULT_FIELDS, thrust_min_n=thrust_min))
    assert "thrust_min_n" in msg and "thrust_max_n" in msg


def test_vehicle_that_cannot_hover(tmp_path):
    # 4 x 2.0 N = 8 N < 9.81 N weight
    msg = _load_error(tmp_path, dict(DEFAULT_FIELDS, thrust_max_n=2.0))
    assert "hover" in msg and "thrust_max_n" in msg
    # exactly at the weight is not enough either (no control authority left)
    msg = _load_error(tmp_path, dict(DEFAULT_FIELDS, mass_kg=4 * 6.5 / 9.81))
    assert "hover" in msg
    # minimum thrust above the weight: cannot come down to hover
    msg = _load_error(tmp_path, dict(DEFAULT_FIELDS, thrust_min_n=2.6))
    assert "hover" in msg and "thrust_min_n" in msg


@pytest.mark.parametrize("inertia", [
    [0.0023, -0.0023, 0.004],  # negative diagonal
    [0.0023, 0.0, 0.004],  # singular
    [[0.003, 0.004, 0.0], [0.004, 0.003, 0.0], [0.0, 0.0, 0.005]],  # symmetric, indefinite
    [[0.003, 0.001, 0.0], [0.0, 0.003, 0.0], [0.0, 0.0, 0.005]],  # not symmetric
])
def test_non_pd_inertia_is_named(tmp_path, inertia):
    msg = _load_error(tmp_path, dict(DEFAULT_FIELDS, inertia_kgm2=inertia))
    assert "inertia_kgm2" in msg


def test_unknown_field_is_named(tmp_path):
    msg = _load_error(tmp_path, dict(DEFAULT_FIELDS, mass_lb=2.2))
    assert "mass_lb" in msg and "mass_kg" in msg  # names the culprit and the allowed fields


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(UserInputError, match="not found"):
        load_vehicle(str(tmp_path / "absent.toml"))
    bad = tmp_path / "broken.toml"
    bad.write_text("[vehicle\nmass_kg = 1\n")
    with pytest.raises(UserInputError) as err:
        load_vehicle(str(bad))
    assert "broken.toml" in str(err.value) and "\n" not in str(err.value)


def test_direct_construction_validates():
    with pytest.raises(UserInputError, match="mass_kg"):
        Vehicle("x", -1.0, [1e-3, 1e-3, 2e-3], 0.1, 0.01, 0.0, 5.0)
    with pytest.raises(UserInputError, match="body_rate_max_radps"):
        Vehicle("x", 1.0, [1e-3, 1e-3, 2e-3], 0.1, 0.01, 0.0, 5.0, body_rate_max_radps=0.0)


# ----------------------------------------------------------------------------------------- allocation
@pytest.mark.parametrize("preset", ["default", "crazyflie"])
def test_allocation_times_inverse_is_identity(preset):
    v = load_vehicle(preset)
    a, a_inv = v.allocation_matrix, v.inverse_allocation_matrix
    np.testing.assert_allclose(a @ a_inv, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(a_inv @ a, np.eye(4), atol=1e-12)


def test_allocation_matrix_entries():
    # the paper's eq. (thrust2generalforce) divided by k_F (inputs are thrusts T_i = k_F w_i^2, so
    # k_M w_i^2 = (k_M / k_F) T_i), with +1 in the thrust row (thrust along +b_z, not -b_z)
    v = load_vehicle("default")
    d = 0.17 / np.sqrt(2.0)
    c = 0.016
    expected = np.array([[-d, d, d, -d], [d, -d, d, -d], [c, c, -c, -c], [1, 1, 1, 1]])
    np.testing.assert_allclose(v.allocation_matrix, expected, rtol=1e-15)


# Docstring table of vehicle.py: positions (in units of l/sqrt2) and reaction-torque sign about +z.
MOTORS = {
    1: ((-1, -1), +1),  # rear right, clockwise
    2: ((+1, +1), +1),  # front left, clockwise
    3: ((-1, +1), -1),  # rear left, counter-clockwise
    4: ((+1, -1), -1),  # front right, counter-clockwise
}


@pytest.mark.parametrize("motor", [1, 2, 3, 4])
def test_single_motor_torque_sign(motor):
    v = load_vehicle("default")
    thrust = np.zeros(4)
    thrust[motor - 1] = 2.0
    tau_x, tau_y, tau_z, total = v.allocation_matrix @ thrust
    (sx, sy), spin = MOTORS[motor]
    # r x (T e_z) = (y T, -x T, 0): a motor at negative y rolls the body negatively, etc.
    assert np.sign(tau_x) == sy and np.sign(tau_y) == -sx and np.sign(tau_z) == spin
    d = v.arm_length_m / np.sqrt(2.0)
    r = np.array([sx * d, sy * d, 0.0])
    lever = np.cross(r, [0.0, 0.0, 2.0])
    np.testing.assert_allclose([tau_x, tau_y], lever[:2], rtol=1e-14)
    assert tau_z == pytest.approx(spin * v.torque_coefficient_m * 2.0, rel=1e-14)
    assert total == pytest.approx(2.0, rel=1e-15)


def test_motor1_signs_as_documented():
    # the example in the module docstring: motor 1 at (-, -) -> tau_x < 0, tau_y > 0, tau_z > 0
    a = load_vehicle("default").allocation_matrix
    assert a[0, 0] < 0 and a[1, 0] > 0 and a[2, 0] > 0 and a[3, 0] == 1.0


def test_inverse_allocation_of_pure_thrust_is_equal_motors():
    v = load_vehicle("default")
    np.testing.assert_allclose(v.inverse_allocation_matrix @ [0, 0, 0, 9.81], np.full(4, 9.81 / 4), rtol=1e-14)


def test_scaled_copy():
    v = load_vehicle("default")
    s = v.scaled(mass_scale=1.15, inertia_scale=1.2, motor_time_constant_s=0.03, name="plant")
    assert s.mass_kg == pytest.approx(1.15)
    np.testing.assert_allclose(s.inertia_kgm2, 1.2 * v.inertia_kgm2, rtol=1e-15)
    assert s.motor_time_constant_s == 0.03 and s.name == "plant"
    assert s.arm_length_m == v.arm_length_m and s.thrust_max_n == v.thrust_max_n
    assert v.mass_kg == 1.0  # original untouched
    assert v.scaled().motor_time_constant_s == v.motor_time_constant_s
