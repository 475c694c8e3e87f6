"""``se3``: the geometric tracking controller of Lee, Leok and McClamroch (2010), batched over N flights.

Every control tick (``rate_hz``, default 500 Hz), with the reference ``x_d, v_d, a_d, psi_d`` of the
tick and the flatness rates ``Omega_ref`` (from jerk) and ``dOmega_ref`` (from snap) of the
:class:`perchbench.reference.ReferenceTable`::

    e_x   = x - x_d,  e_v = v - v_d
    F_des = -k_x e_x - k_v e_v + m (a_d - g)           (Lee's  -k_x e_x - k_v e_v - m g e3 + m a_d)
    f     = F_des . R e3                                collective thrust (N)
    b3d   = F_des / |F_des|,  R_d = rotation_from_thrust_axis(b3d, psi_d)
    e_R   = 0.5 vee(R_d^T R - R^T R_d)
    e_W   = Omega - R^T R_d Omega_d
    M     = -k_R e_R - k_W e_W + Omega x J Omega - J (hat(Omega) R^T R_d Omega_d - R^T R_d dOmega_d)
    [T1..T4] = perchbench.allocation.motor_thrusts(vehicle, M, f, saturation_priority, thrust_boost_max)

(Lee's body z axis points down with ``f`` along ``-R e3``; here thrust is along body +z, so the signs
of the thrust terms flip and the formulas above are the same controller in this convention.)

**Deviation: the desired heading.** Lee et al. complete ``b3d`` to ``R_d`` with a desired direction
``b1d``: ``b2d = b3d x b1d / |.|``, ``b1d' = b2d x b3d``. With ``b1d = (cos psi, sin psi, 0)`` that
construction is singular when ``b3d`` is parallel to ``b1d``, which is exactly the perched attitude
``b3d = -x`` at ``psi = 0`` (pitch 90 deg). Like the paper's tracker, this one uses
``rotation_from_thrust_axis`` (``e_y = (-sin psi, cos psi, 0)``, ``b_x = e_y x b3d / |.|``), regular at
the perch and singular only at 90 deg of roll.

**Omega_d, dOmega_d.** Lee's ``Omega_d`` is the rate of ``R_d`` in the ``R_d`` frame, which needs the
derivatives of ``F_des`` (so of the feedback). As is usual, the feed-forward uses the reference's
flatness rates instead: the rates of ``R_ref`` in the ``R_ref`` frame. With
``reexpress_reference_rate = true`` (default) they are re-expressed in the ``R_d`` frame,
``Omega_d = R_d^T R_ref Omega_ref``, ``dOmega_d = R_d^T R_ref dOmega_ref``, so that ``R^T R_d Omega_d`` is
the reference's world angular velocity in the current body frame (see ``trackers/pd_geometric.py``).

**Stage III** (the paper's eq. switching_condition, shared with ``pd-geometric``): at the first tick
where the distance along the surface normal ``n . (x - x*) < epsilon_m`` (on the wall ``x*_x - x_x``) a
flight switches to ``R_d = R_P``, thrust axis along n with heading ``psi_d``,
``Omega_d = dOmega_d = 0`` (with ``perch_rate_feedforward``: the plan's rotation moved to end at ``R_P``
and its rates, until the plan's end, the move taken gradually with ``perch_turn = "blend"``;
``perchbench/staged_tracking.py``) and stays there; the position
loop still sets ``f``.

**Motor lag.** With ``motor_lag_feedforward`` and a vehicle whose motors lag (``motor_time_constant_s =
tau > 0``) the feed-forward is led through the lag: ``f += tau dT_ref/dt``, ``dOmega_d += tau
d(dOmega_ref)/dt`` (``perchbench/staged_tracking.py``, "Motors that lag"). Lee et al. assume ideal motors.

Parameters in ``se3.toml`` beside this module; tuning in ``docs/trackers.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from perchbench.config import NON_NEGATIVE, POSITIVE, setting
from perchbench.model import State, numpy_backend
from perchbench.problem.launches import Target
from perchbench.rotations import vee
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
class SE3Settings(StagedTrackerSettings):
    """The settings of ``se3`` (defaults and units in ``se3.toml``): gains per axis (``[x, y, z]``) for
    the reference vehicle, scaled to the flown one with ``scale_gains_to_vehicle``."""

    k_x: list[float] = setting(NON_NEGATIVE)
    k_v: list[float] = setting(NON_NEGATIVE)
    k_R: list[float] = setting(NON_NEGATIVE)
    k_Omega: list[float] = setting(NON_NEGATIVE)
    scale_gains_to_vehicle: bool = setting()
    reference_mass_kg: float = setting(POSITIVE)
    reference_inertia_kgm2: list[float] = setting(POSITIVE)
    rate_feedforward: bool = setting()
    reexpress_reference_rate: bool = setting()
    motor_lag_feedforward: bool = setting()


class SE3Tracker(StagedReferenceTracker):
    """Lee-Leok-McClamroch geometric tracking on SE(3); see the module docstring for the equations."""

    name: ClassVar[str] = "se3"
    config_file: ClassVar[Path | None] = Path(__file__).with_name("se3.toml")
    config_schema = SE3Settings

    def __init__(self, vehicle: Vehicle, target: Target, config: dict[str, Any] | None = None):
        super().__init__(vehicle, target, config)
        c = self.config
        self.k_x = gain_vector(c, "k_x")
        self.k_v = gain_vector(c, "k_v")
        self.k_R = gain_vector(c, "k_R")
        self.k_W = gain_vector(c, "k_Omega")
        if bool(c["scale_gains_to_vehicle"]):
            # the gains are m omega^2, J omega^2 ... of the reference vehicle: keep the loops' frequencies
            mass_ratio = vehicle.mass_kg / float(c["reference_mass_kg"])
            inertia_ratio = np.diag(vehicle.inertia_kgm2) / gain_vector(c, "reference_inertia_kgm2")
            self.k_x, self.k_v = self.k_x * mass_ratio, self.k_v * mass_ratio
            self.k_R, self.k_W = self.k_R * inertia_ratio, self.k_W * inertia_ratio
        self.reexpress = bool(c["reexpress_reference_rate"])
        self.use_rate_feedforward = bool(c["rate_feedforward"])
        self.lag_s = vehicle.motor_time_constant_s if bool(c["motor_lag_feedforward"]) else 0.0

    def position_gains(self) -> tuple[np.ndarray, np.ndarray]:
        return self.k_x / self.vehicle.mass_kg, self.k_v / self.vehicle.mass_kg

    def command(self, t_s: float, state: State) -> np.ndarray:
        k = self._reference(t_s)
        tab = self.table
        veh = self.vehicle
        x, v = state.position_m, state.velocity_mps
        r, omega = state.rotation, state.body_rate_radps
        x_d, v_d, a_d = tab.position_m[:, k], tab.velocity_mps[:, k], tab.acceleration_mps2[:, k]
        a_d = a_d + self.surface_acceleration_mps2()  # the plan's frame moves with the surface
        yaw_d, r_ref = tab.yaw_rad[:, k], tab.attitude[:, k]
        lead_accel, lead_thrust = self.motor_lag_lead(k, self.lag_s) if self.lag_s > 0 else (0.0, 0.0)
        if self.use_rate_feedforward:
            omega_d, domega_d = tab.body_rate_radps[:, k], tab.body_accel_radps2[:, k] + lead_accel
        else:
            omega_d, domega_d = np.zeros_like(x), np.zeros_like(x)
        plan_omega, plan_domega = omega_d, domega_d

        # translational part
        a_d = a_d + self.acceleration_offset(t_s, a_d)  # keeps the command continuous across plan switches
        f_des = -self.k_x * (x - x_d) - self.k_v * (v - v_d) + self.feedforward_force(state, a_d)
        thrust = np.sum(f_des * r[:, :, 2], axis=-1) + lead_thrust
        r_d = thrust_attitude(veh, f_des, yaw_d, r_ref)
        if self.reexpress:
            rel = transpose(r_d) @ r_ref
            omega_d, domega_d = matvec(rel, omega_d), matvec(rel, domega_d)

        # stage II -> III
        perch = self._update_stage(x, t_s)
        if np.any(perch):
            r_p, keep, perch_omega, perch_domega = self.perch_reference(t_s, perch_attitudes(yaw_d, self.surface_normal()), plan_omega)
            keep = keep[:, None]
            r_d = np.where(perch[:, None, None], r_p, r_d)
            omega_d = np.where(perch[:, None], perch_omega, omega_d)
            domega_d = np.where(perch[:, None], np.where(keep, plan_domega + perch_domega, 0.0), domega_d)

        # rotational part
        r_t = transpose(r)
        e_r = 0.5 * vee(transpose(r_d) @ r - r_t @ r_d)
        rel = r_t @ r_d
        w_d_body = matvec(rel, omega_d)
        e_w = omega - w_d_body
        # feedback plus the inverse dynamics of the desired body acceleration R^T R_d dOmega_d - Omega x Omega_d
        accel_d = matvec(rel, domega_d) - np.cross(omega, w_d_body)
        torque = -self.k_R * e_r - self.k_W * e_w + self.feedforward_torque(state, accel_d)
        return self.motor_thrusts(torque, thrust)

    def feedforward_force(self, state: State, acceleration_mps2: np.ndarray) -> np.ndarray:
        """The force (N, 3) that gives the vehicle the acceleration (N, 3) with no error: the model's
        inverse, ``m (a_d - g)``."""
        veh = self.vehicle
        return veh.mass_kg * numpy_backend.specific_thrust(veh.gravity_vector, acceleration_mps2)

    def feedforward_torque(self, state: State, angular_acceleration_radps2: np.ndarray) -> np.ndarray:
        """The body torque (N, 3) that gives the vehicle the angular acceleration (N, 3) with no error: the
        model's inverse, ``J dOmega + Omega x J Omega``."""
        return numpy_backend.body_torque(self.vehicle.inertia_kgm2, state.body_rate_radps, angular_acceleration_radps2)
