"""``pd-geometric``: the paper's tracker (Section IV), batched over N flights.

Every control tick (``rate_hz``, default 500 Hz) and for every flight, with the reference
``x_ref, v_ref, a_ref, psi_ref, R_ref, Omega_ref`` of the tick taken from a
:class:`perchbench.reference.ReferenceTable` built once in :meth:`PDGeometricTracker.reset`:

**Trajectory tracking (position loop, PD with acceleration feed-forward)**::

    a_c   = K_x (x_ref - x) + K_v (v_ref - v) + a_ref [+ o]              (m/s^2, world; o: after a replan,
                                                                         perchbench.staged_tracking)
    f     = m (a_c - g)                                                  thrust vector (N)
    T_c   = m |a_c - g|                                                  collective thrust (N)
    b_zc  = f / |f|,   (R_c)_Traj = rotation_from_thrust_axis(b_zc, psi_ref)

The paper writes ``T_c = -m |a_c| b_z`` and ``b_zc = a_c / |a_c|``: it folds gravity into ``a_c`` (and
counts thrust along body -z). Here ``a_c`` is the desired acceleration of the centre of mass and
``g = (0, 0, -9.81)`` is subtracted explicitly, so ``f`` is the force the rotors must make.
``rotation_from_thrust_axis`` is the paper's ``e_y = (-sin psi, cos psi, 0)``, ``b_xc = e_y x b_zc /|.|``,
``b_yc = b_zc x b_xc``.

**Stage switch (eq. switching_condition)**: with ``d = n . (x - x*)`` the distance to the surface along
its outward normal n (on the wall ``x*_x - x_x``), a flight switches from stage II to stage III at the first tick with ``d < epsilon_m`` and stays in
stage III. In stage III ``R_c = R_P = perch_attitude(psi_ref)`` and ``Omega_ref = 0`` (with
``perch_rate_feedforward``: the plan's rotation moved to end at ``R_P``, with its rates, until the
plan's end, the move taken gradually with ``perch_turn = "blend"``; ``perchbench/staged_tracking.py``);
the position
loop still sets the thrust, with ``perch_thrust = "projected"`` (default) as the part of ``f`` along
the body's thrust axis, ``T_c = max(f . R e3, 0)``: the perched axis ``b_z = n`` cannot push towards
the surface, and a vehicle short of it then coasts on instead of being driven back by ``|f|``. With
``"norm"`` stage III keeps the paper's ``T_c = m |a_c - g|``.

**Attitude control, outer P loop**::

    e_R     = -0.5 vee(R_c^T R - R^T R_c)
    Omega_c = K_R e_R + Omega_ref

**Inner PID loop on the body rates**::

    e_Omega   = -Omega + R^T R_c Omega_c
    dOmega_c  = K_p e_Omega + K_i int(e_Omega) dt + K_d d(e_Omega)/dt
    tau       = J dOmega_c + Omega x J Omega           (eq. rotor_dynamic solved for tau)
    [T1..T4]  = perchbench.allocation.motor_thrusts(vehicle, tau, T_c, saturation_priority, thrust_boost_max)

plus, with ``angular_acceleration_feedforward = true`` (default; not in the paper), the reference's
angular acceleration ``dOmega_c += R^T R_c dOmega_ref`` (re-expressed like ``Omega_ref`` below; in
stage III the stage's own, zero without ``perch_rate_feedforward``), so that the rate loop does not lag
a plan that accelerates its rotation. With
``use_plan_attitude = true`` (default) ``R_ref``, ``Omega_ref`` and ``dOmega_ref`` are the plan's own
where it has them (``rl``, ``collocation``), else flatness. ``desired_attitude = "plan"`` (default)
replaces the heading construction of ``R_c`` (and ``R_P``) by the plan's attitude tilted onto ``b_zc``
(onto ``-x``) by the smallest rotation, so that the vehicle follows the plan's own turn about its thrust
axis; ``"heading"`` is the paper's construction. Measurements: ``docs/trackers.md``.

The inner loop is discretised at the control period ``h``: the integral is a forward sum ``I += h e_Omega`` clamped to
``+-integrator_limit_rad`` per axis; the derivative is the backward difference of ``e_Omega`` passed
through a first-order low-pass with cut-off ``derivative_filter_hz`` (the first tick uses 0).

**Frame of Omega_ref.** The flatness body rates of the reference (``ReferenceTable.body_rate_radps``,
from the trajectory's jerk) are the rates of ``R_ref`` expressed in the ``R_ref`` frame. The paper's
inner loop maps ``Omega_c`` with ``R^T R_c``, i.e. it treats ``Omega_c`` as a vector in the ``R_c``
frame. ``K_R e_R`` is one: ``e_R`` is the axis of ``R_c^T R``, which has the same coordinates in the
body and the ``R_c`` frame. ``Omega_ref`` is one only when ``R_c = R_ref``; in stage II ``R_c`` differs
from ``R_ref`` by the feedback part of ``a_c``. With ``reexpress_reference_rate = true`` (the default)
the reference rate is first re-expressed in the ``R_c`` frame, ``Omega_ref <- R_c^T R_ref Omega_ref``,
so that ``R^T R_c Omega_ref`` is exactly the reference's world angular velocity in the current body
frame, ``R^T R_ref Omega_ref``. The paper's equations are then used unchanged. (The angular velocity
of ``R_c`` itself would also contain the rate of the feedback correction, which needs the derivative
of ``a_c``; like the paper, this is left to the feedback loops.) With ``false`` the raw ``Omega_ref``
is used, which differs by ``(I - R_c^T R_ref) Omega_ref``, second order in the tracking error.

**Motor lag** (not in the paper, whose vehicle's motors it takes as ideal): with
``motor_lag_feedforward`` and a vehicle whose motors lag by ``tau > 0`` the collective thrust gets
``+ tau dT_ref/dt`` and the reference angular acceleration ``+ tau d(dOmega_ref)/dt``
(``perchbench/staged_tracking.py``, "Motors that lag").

Parameters live in ``pd_geometric.toml`` beside this module. With ``gains = "design"`` (the default)
``k_x, k_v, k_R, k_p, k_i`` are derived at construction for ``vehicle`` by
:func:`perchbench.analysis.design.designed_gains` (python-control pole placement for the ``[design]``
margin targets under ``design_scenario``; ``docs/analysis.md``); ``gains = "manual"`` takes the TOML's
values (the hand-tuned set, ``docs/trackers.md``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from perchbench.config import NON_NEGATIVE, POSITIVE, setting
from perchbench.model import State, numpy_backend
from perchbench.errors import UserInputError
from perchbench.problem.launches import Target
from perchbench.rotations import tilt_to_thrust_axis, vee
from perchbench.staged_tracking import (
    StagedReferenceTracker,
    StagedTrackerSettings,
    gain_vector,
    matvec,
    perch_attitudes,
    thrust_attitude,
    transpose,
)
from perchbench.problem.vehicle import Vehicle


@dataclass(frozen=True)
class DesignTargetSettings:
    """The ``[design]`` table: the targets of ``gains = "design"``
    (:class:`perchbench.analysis.design.DesignTargets`, which checks them further)."""

    rate_phase_margin_deg: float = setting(NON_NEGATIVE)
    rate_gain_margin_db: float = setting(NON_NEGATIVE)
    attitude_phase_margin_deg: float = setting(NON_NEGATIVE)
    attitude_gain_margin_db: float = setting(NON_NEGATIVE)
    attitude_zeta: float = setting(POSITIVE)
    yaw_ratio: float = setting(POSITIVE)
    integral_zero_radps: float = setting(NON_NEGATIVE)
    position_zeta: float = setting(POSITIVE)
    position_separation: float = setting(POSITIVE)
    position_phase_margin_deg: float = setting(NON_NEGATIVE)
    position_gain_margin_db: float = setting(NON_NEGATIVE)
    omega_min_radps: float = setting(POSITIVE)
    omega_max_radps: float = setting(POSITIVE)


@dataclass(frozen=True)
class PDGeometricSettings(StagedTrackerSettings):
    """The settings of ``pd-geometric`` (defaults and units in ``pd_geometric.toml``): gains per axis
    (``[x, y, z]``), the feed-forward switches, and the ``[design]`` table."""

    gains: str = setting(choices=("design", "manual"))
    design_scenario: str = setting()
    k_x: list[float] = setting(NON_NEGATIVE)
    k_v: list[float] = setting(NON_NEGATIVE)
    k_R: list[float] = setting(NON_NEGATIVE)
    rate_feedforward: bool = setting()
    reexpress_reference_rate: bool = setting()
    desired_attitude: str = setting(choices=("heading", "plan"))
    perch_thrust: str = setting(choices=("norm", "projected"))
    angular_acceleration_feedforward: bool = setting()
    motor_lag_feedforward: bool = setting()
    k_p: list[float] = setting(NON_NEGATIVE)
    k_i: list[float] = setting(NON_NEGATIVE)
    k_d: list[float] = setting(NON_NEGATIVE)
    derivative_filter_hz: float = setting(NON_NEGATIVE)
    integrator_limit_rad: list[float] = setting(NON_NEGATIVE)
    design: DesignTargetSettings = setting()


class PDGeometricTracker(StagedReferenceTracker):
    """The paper's cascaded tracker (Section IV); see the module docstring for the equations."""

    name: ClassVar[str] = "pd-geometric"
    config_file: ClassVar[Path | None] = Path(__file__).with_name("pd_geometric.toml")
    config_schema = PDGeometricSettings

    def __init__(self, vehicle: Vehicle, target: Target, config: dict[str, Any] | None = None):
        super().__init__(vehicle, target, config)
        c = self.config
        if c["gains"] == "design":
            from perchbench.analysis.design import DESIGNED_KEYS, designed_gains

            given = [k for k in DESIGNED_KEYS if k in (config or {})]
            if given:
                raise UserInputError(f"tracker 'pd-geometric': {', '.join(given)} are derived when gains = 'design'; "
                                     f"add --set pd-geometric.gains=manual to set them")
            c.update(designed_gains(c, vehicle))
        self.k_x = gain_vector(c, "k_x")
        self.k_v = gain_vector(c, "k_v")
        self.k_R = gain_vector(c, "k_R")
        self.k_p = gain_vector(c, "k_p")
        self.k_i = gain_vector(c, "k_i")
        self.k_d = gain_vector(c, "k_d")
        self.integrator_limit = gain_vector(c, "integrator_limit_rad")
        self.reexpress = bool(c["reexpress_reference_rate"])
        self.use_rate_feedforward = bool(c["rate_feedforward"])
        self.attitude_from_plan = c["desired_attitude"] == "plan"
        self.project_perch_thrust = c["perch_thrust"] == "projected"
        self.use_accel_feedforward = self.use_rate_feedforward and bool(c["angular_acceleration_feedforward"])
        self.lag_s = vehicle.motor_time_constant_s if bool(c["motor_lag_feedforward"]) else 0.0
        h = 1.0 / self.rate_hz
        fc = float(c["derivative_filter_hz"])
        tau_f = 1.0 / (2 * np.pi * fc) if fc > 0 else 0.0
        self._alpha = h / (tau_f + h)  # discrete first-order low-pass coefficient
        self._reset_state(0)

    def position_gains(self) -> tuple[np.ndarray, np.ndarray]:
        return self.k_x, self.k_v

    def _reset_state(self, n: int) -> None:
        self._integral = np.zeros((n, 3))
        self._prev_error = np.zeros((n, 3))
        self._derivative = np.zeros((n, 3))
        self._first = True

    def command(self, t_s: float, state: State) -> np.ndarray:
        k = self._reference(t_s)
        tab = self.table
        veh = self.vehicle
        h = 1.0 / self.rate_hz
        x, v = state.position_m, state.velocity_mps
        r, omega = state.rotation, state.body_rate_radps
        x_ref, v_ref, a_ref = tab.position_m[:, k], tab.velocity_mps[:, k], tab.acceleration_mps2[:, k]
        a_ref = a_ref + self.surface_acceleration_mps2()  # the plan's frame moves with the surface
        yaw_ref, r_ref = tab.yaw_rad[:, k], tab.attitude[:, k]
        omega_ref = tab.body_rate_radps[:, k] if self.use_rate_feedforward else np.zeros_like(x)
        lead_accel, lead_thrust = self.motor_lag_lead(k, self.lag_s) if self.lag_s > 0 else (0.0, 0.0)

        # position loop (plus the offset that keeps the command continuous across plan switches)
        a_c = self.k_x * (x_ref - x) + self.k_v * (v_ref - v) + a_ref + self.acceleration_offset(t_s, a_ref)
        f = veh.mass_kg * numpy_backend.specific_thrust(veh.gravity_vector, a_c)
        thrust = np.linalg.norm(f, axis=-1)
        if self.attitude_from_plan:
            r_c = tilt_to_thrust_axis(r_ref, np.where(thrust[:, None] > 1e-9, f, r_ref[:, :, 2]))
        else:
            r_c = thrust_attitude(veh, f, yaw_ref, r_ref)
        plan_omega = omega_ref
        if self.reexpress:
            omega_ref = matvec(transpose(r_c) @ r_ref, omega_ref)

        # stage II -> III
        perch = self._update_stage(x, t_s)
        if np.any(perch):
            r_p = (tilt_to_thrust_axis(r_ref, np.broadcast_to(self.surface_normal(), f.shape)) if self.attitude_from_plan
                   else perch_attitudes(yaw_ref, self.surface_normal()))
            r_p, keep, perch_omega, perch_dw = self.perch_reference(t_s, r_p, plan_omega)
            keep = keep[:, None]
            r_c = np.where(perch[:, None, None], r_p, r_c)
            omega_ref = np.where(perch[:, None], perch_omega, omega_ref)
            if self.project_perch_thrust:  # what the body axis can make of f: none of a pull towards the wall
                along = np.maximum(np.sum(f * r[:, :, 2], axis=-1), 0.0)
                thrust = np.where(perch, along, thrust)

        # outer loop
        r_t = transpose(r)
        e_r = -0.5 * vee(transpose(r_c) @ r - r_t @ r_c)  # = -theta for R = R_c exp(hat(theta))
        omega_c = self.k_R * e_r + omega_ref

        # inner loop
        e_w = -omega + matvec(r_t @ r_c, omega_c)
        self._integral = np.clip(self._integral + h * e_w, -self.integrator_limit, self.integrator_limit)
        if self._first:
            self._prev_error = e_w.copy()
            self._first = False
        raw = (e_w - self._prev_error) / h
        self._derivative = self._derivative + self._alpha * (raw - self._derivative)
        self._prev_error = e_w
        domega_c = self.k_p * e_w + self.k_i * self._integral + self.k_d * self._derivative
        if self.use_accel_feedforward:
            dw = plan_dw = tab.body_accel_radps2[:, k] + lead_accel
            if self.reexpress:
                dw = matvec(transpose(r_c) @ r_ref, dw)
            if np.any(perch):
                dw = np.where(perch[:, None], np.where(keep, plan_dw + perch_dw, 0.0), dw)
            domega_c = domega_c + matvec(r_t @ r_c, dw)

        torque = numpy_backend.body_torque(veh.inertia_kgm2, omega, domega_c)
        return self.motor_thrusts(torque, thrust + lead_thrust)
