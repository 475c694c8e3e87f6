"""Inverse allocation with saturation (perchbench.allocation.motor_thrusts)."""

import numpy as np
import pytest

from perchbench.allocation import PRIORITIES, motor_thrusts
from perchbench.model import wrench
from perchbench.problem.vehicle import load_vehicle

VEHICLE = load_vehicle("default")
LO, HI = VEHICLE.thrust_min_n, VEHICLE.thrust_max_n
HOVER = VEHICLE.hover_thrust_n


def _wrench(u):
    torque, thrust = wrench(VEHICLE, u)
    return torque, thrust


@pytest.mark.parametrize("priority", PRIORITIES)
def test_unsaturated_is_the_exact_inverse(priority):
    rng = np.random.default_rng(1)
    torque = rng.uniform(-0.05, 0.05, size=(200, 3)) * np.array([1.0, 1.0, 0.2])
    thrust = rng.uniform(0.7, 1.3, size=200) * HOVER
    u = motor_thrusts(VEHICLE, torque, thrust, priority)
    exact = np.concatenate([torque, thrust[:, None]], axis=1) @ VEHICLE.inverse_allocation_matrix.T
    assert np.all((exact >= LO) & (exact <= HI))  # the cases really are unsaturated
    np.testing.assert_allclose(u, exact, rtol=0, atol=1e-12)
    t_out, f_out = _wrench(u)
    np.testing.assert_allclose(t_out, torque, atol=1e-12)
    np.testing.assert_allclose(f_out, thrust, atol=1e-12)


def test_collective_thrust_is_clipped_to_the_motor_range():
    u = motor_thrusts(VEHICLE, np.zeros((3, 3)), np.array([100.0, -5.0, 4 * HI]))
    np.testing.assert_allclose(u[0], HI)
    np.testing.assert_allclose(u[1], LO)
    np.testing.assert_allclose(u[2], HI)
    # at full collective thrust no torque is possible; the thrust is kept, the torque dropped
    u = motor_thrusts(VEHICLE, np.array([[0.3, -0.2, 0.05]]), np.array([4 * HI]))
    np.testing.assert_allclose(u, HI)


def test_saturated_roll_pitch_keeps_collective_thrust_and_direction():
    request = np.array([[2.0, -1.0, 0.0], [-3.0, 0.0, 0.0], [0.0, 5.0, 0.0]])  # far beyond authority
    thrust = np.array([HOVER, 1.5 * HOVER, 0.6 * HOVER])
    u = motor_thrusts(VEHICLE, request, thrust)
    torque, collective = _wrench(u)
    assert np.all(u >= LO - 1e-12) and np.all(u <= HI + 1e-12)
    np.testing.assert_allclose(collective, thrust, atol=1e-12)
    for i in range(3):
        s = torque[i, :2] @ request[i, :2] / (request[i, :2] @ request[i, :2])
        assert 0 < s < 1
        np.testing.assert_allclose(torque[i, :2], s * request[i, :2], atol=1e-12)  # same direction
        # the largest scale: some motor sits at a limit
        assert np.isclose(u[i], LO).any() or np.isclose(u[i], HI).any()
        assert abs(torque[i, 2]) < 1e-12


def test_roll_pitch_is_kept_before_yaw():
    rp = np.array([0.3, 0.2])
    rp_only = motor_thrusts(VEHICLE, np.array([[rp[0], rp[1], 0.0]]), np.array([HOVER]))
    assert np.all((rp_only > LO) & (rp_only < HI))  # feasible alone
    u = motor_thrusts(VEHICLE, np.array([[rp[0], rp[1], 5.0]]), np.array([HOVER]))  # huge yaw
    torque, collective = _wrench(u)
    np.testing.assert_allclose(torque[0, :2], rp, atol=1e-12)  # roll/pitch untouched
    assert 0 < torque[0, 2] < 5.0  # yaw gets what is left, same sign
    assert np.isclose(u, LO).any() or np.isclose(u, HI).any()
    np.testing.assert_allclose(collective, HOVER, atol=1e-12)
    # with the roll/pitch torque itself saturated there is nothing left for yaw in its direction
    u = motor_thrusts(VEHICLE, np.array([[5.0, 0.0, 1.0]]), np.array([HOVER]))
    torque, _ = _wrench(u)
    assert torque[0, 0] > 0 and abs(torque[0, 1]) < 1e-12
    assert 0 <= torque[0, 2] <= 1.0


def test_random_requests_respect_every_rule_and_batch_matches_rows():
    rng = np.random.default_rng(7)
    n = 500
    request = rng.normal(0, 0.5, size=(n, 3)) * np.array([1.0, 1.0, 0.3])
    thrust = rng.uniform(-2.0, 30.0, size=n)
    u = motor_thrusts(VEHICLE, request, thrust)
    assert u.shape == (n, 4)
    assert np.all(u >= LO) and np.all(u <= HI)
    torque, collective = _wrench(u)
    np.testing.assert_allclose(collective, np.clip(thrust, 4 * LO, 4 * HI), atol=1e-10)
    # each torque group is the request scaled by a factor in [0, 1]
    rp_req = request[:, :2]
    s_rp = np.sum(torque[:, :2] * rp_req, axis=1) / np.sum(rp_req ** 2, axis=1)
    assert np.all((s_rp > -1e-9) & (s_rp < 1 + 1e-9))
    np.testing.assert_allclose(torque[:, :2], s_rp[:, None] * rp_req, atol=1e-9)
    s_y = torque[:, 2] / request[:, 2]
    assert np.all((s_y > -1e-9) & (s_y < 1 + 1e-9))
    rows = np.stack([motor_thrusts(VEHICLE, request[i:i + 1], thrust[i:i + 1])[0] for i in range(20)])
    np.testing.assert_allclose(rows, u[:20], atol=1e-14)


@pytest.mark.parametrize("priority", PRIORITIES)
def test_a_flights_thrusts_do_not_depend_on_the_batch_it_is_in(priority):
    """Bit for bit: a flight's motor thrusts are the same alone, in a pair or in a batch of 500, so that a
    resumed run (whose re-flown batches may be smaller) writes the rows the first run would have."""
    rng = np.random.default_rng(11)
    request = rng.normal(0, 0.5, size=(500, 3)) * np.array([1.0, 1.0, 0.3])
    thrust = rng.uniform(0.0, 30.0, size=500)
    u = motor_thrusts(VEHICLE, request, thrust, priority)
    for i in range(0, 500, 7):
        np.testing.assert_array_equal(motor_thrusts(VEHICLE, request[i:i + 1], thrust[i:i + 1], priority)[0], u[i])
        j = slice(max(i - 1, 0), i + 1)
        np.testing.assert_array_equal(motor_thrusts(VEHICLE, request[j], thrust[j], priority)[-1], u[i])


@pytest.mark.parametrize("priority", PRIORITIES)
@pytest.mark.parametrize("preset", ["default", "crazyflie"])
def test_hover_request_gives_equal_motors(preset, priority):
    v = load_vehicle(preset)
    u = motor_thrusts(v, np.zeros((1, 3)), np.array([v.hover_thrust_n]), priority)
    np.testing.assert_allclose(u, v.hover_thrust_n / 4)


def test_torque_first_keeps_a_roll_pitch_torque_that_fits_and_moves_the_collective_thrust():
    rp = np.array([[0.3, -0.2, 0.0]])  # fits the motor range alone, not on top of this thrust
    for thrust in (3.9 * HI, 4.1 * LO):
        kept, _ = _wrench(motor_thrusts(VEHICLE, rp, np.array([thrust]), "thrust"))
        assert np.linalg.norm(kept[0, :2]) < 0.9 * np.linalg.norm(rp[0, :2])  # thrust first gives torque up
        u = motor_thrusts(VEHICLE, rp, np.array([thrust]), "torque")
        torque, collective = _wrench(u)
        np.testing.assert_allclose(torque[0, :2], rp[0, :2], atol=1e-12)  # the whole torque
        assert np.isclose(u, HI).any() if thrust > HOVER else np.isclose(u, LO).any()
        # the collective thrust moves towards the request as far as the torque allows, and no further
        assert (collective[0] < thrust) if thrust > HOVER else (collective[0] > thrust)
        exact = np.array([[*rp[0], collective[0]]]) @ VEHICLE.inverse_allocation_matrix.T
        np.testing.assert_allclose(u, exact, atol=1e-12)


def test_torque_first_scales_a_roll_pitch_torque_that_does_not_fit_along_its_direction():
    request = np.array([[2.0, -1.0, 0.0], [-3.0, 0.0, 0.0], [0.0, 5.0, 0.0]])  # far beyond authority
    u = motor_thrusts(VEHICLE, request, np.full(3, HOVER), "torque")
    torque, _ = _wrench(u)
    for i in range(3):
        s = torque[i, :2] @ request[i, :2] / (request[i, :2] @ request[i, :2])
        assert 0 < s < 1
        np.testing.assert_allclose(torque[i, :2], s * request[i, :2], atol=1e-12)
        # the largest such torque: the motors span the whole range
        np.testing.assert_allclose([u[i].min(), u[i].max()], [LO, HI], atol=1e-12)


def test_torque_first_never_gives_less_roll_pitch_torque_and_thrust_first_never_less_thrust():
    rng = np.random.default_rng(11)
    n = 500
    request = rng.normal(0, 0.5, size=(n, 3)) * np.array([1.0, 1.0, 0.3])
    thrust = rng.uniform(-2.0, 30.0, size=n)
    by = {p: motor_thrusts(VEHICLE, request, thrust, p) for p in PRIORITIES}
    wrenches = {p: _wrench(u) for p, u in by.items()}
    for u in by.values():
        assert np.all(u >= LO) and np.all(u <= HI)
    rp_norm = {p: np.linalg.norm(w[0][:, :2], axis=1) for p, w in wrenches.items()}
    thrust_error = {p: np.abs(w[1] - thrust) for p, w in wrenches.items()}
    assert np.all(rp_norm["torque"] >= rp_norm["thrust"] - 1e-9)
    assert np.all(thrust_error["thrust"] <= thrust_error["torque"] + 1e-9)
    assert np.any(rp_norm["torque"] > rp_norm["thrust"] + 1e-3)  # the cases do saturate
    # torque first: the roll/pitch torque is the request scaled along its direction
    rp_req = request[:, :2]
    s_rp = np.sum(wrenches["torque"][0][:, :2] * rp_req, axis=1) / np.sum(rp_req ** 2, axis=1)
    assert np.all((s_rp > -1e-9) & (s_rp < 1 + 1e-9))
    np.testing.assert_allclose(wrenches["torque"][0][:, :2], s_rp[:, None] * rp_req, atol=1e-9)


def test_an_unknown_priority_is_refused():
    with pytest.raises(ValueError, match="thrust, torque"):
        motor_thrusts(VEHICLE, np.zeros((1, 3)), np.array([HOVER]), "yaw")


def test_the_rise_of_the_collective_thrust_is_bounded_and_lowering_is_not():
    span = HI - LO
    rp = np.array([[0.3, -0.2, 0.0]])
    r = (rp[:, :2] @ VEHICLE.inverse_allocation_matrix[:, :2].T)[0]
    low, high = 4 * (LO + 0.01 * span), 4 * (HI - 0.01 * span)  # the torque needs a higher share at low thrust, a lower one at high
    assert (LO - r.min()) - low / 4 > 0.05 * span and (HI - r.max()) < high / 4
    for boost in (0.0, 0.02, 0.05):
        u = motor_thrusts(VEHICLE, rp, np.array([low]), "torque", boost)
        torque, collective = _wrench(u)
        np.testing.assert_allclose(collective[0] / 4, low / 4 + boost * span, atol=1e-12)  # raised by the bound only
        s = torque[0, :2] @ rp[0, :2] / (rp[0, :2] @ rp[0, :2])
        assert 0 < s < 1 and np.isclose(u, LO).any()  # and the torque scaled to what that share allows
        np.testing.assert_allclose(torque[0, :2], s * rp[0, :2], atol=1e-12)
        u = motor_thrusts(VEHICLE, rp, np.array([high]), "torque", boost)
        torque, collective = _wrench(u)
        np.testing.assert_allclose(torque[0, :2], rp[0, :2], atol=1e-12)  # lowered as far as needed, torque whole
        assert collective[0] < high and np.isclose(u, HI).any()
    # a bound of the whole span is no bound
    np.testing.assert_allclose(motor_thrusts(VEHICLE, rp, np.array([low]), "torque", 1.0),
                               motor_thrusts(VEHICLE, rp, np.array([low]), "torque"), atol=1e-15)
