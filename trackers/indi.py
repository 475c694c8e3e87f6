"""``indi``: the ``se3`` controller with incremental nonlinear dynamic inversion (INDI) in place of its
model inverse, batched over N flights.

``se3`` turns the accelerations its loops ask for into a force and a torque through the model,
``F = m (a - g)`` and ``M = J dOmega + Omega x J Omega``. INDI (Smeur, Chu and de Croon, JGCD 2016;
Tal and Karaman, "Accurate tracking of aggressive quadrotor trajectories using INDI and differential
flatness", IEEE TCST 2021) asks the vehicle instead: it measures what the current force and torque
achieve and changes them by the model's effectiveness times the difference between the acceleration
asked for and the acceleration measured. With the accelerometer's specific force ``f`` (body axes), the
thrusts the motors produce ``T_i`` (rotor-speed sensing) and the body rates ``Omega``, each passed
through the same second-order low-pass ``H(s) = w^2 / (s^2 + 2 zeta w s + w^2)`` (subscript f; the
filter's second state is the derivative of its output, so ``dOmega_f`` is the filtered angular
acceleration, synchronous with the others)::

    tau_f = R e3 sum_i T_f,i                 thrust vector the motors produce (world)
    a_f   = R f_f + g                        acceleration measured (world)
    F     = tau_f + m (a_des - a_f)          (se3: m (a_des - g))
    M_f   = torques of T_f (the allocation)
    M     = M_f + J (dOmega_des - dOmega_f)  (se3: J dOmega_des + Omega x J Omega)

with ``a_des = a_d - (k_x e_x + k_v e_v) / m`` and ``dOmega_des = J^-1 (-k_R e_R - k_Omega e_Omega) +
R^T R_d dOmega_d - Omega x Omega_d`` the accelerations of ``se3``'s loops (its gains, its stage III, its
attitude and thrust from F: ``trackers/se3.py``). Written as ``se3``'s law, INDI replaces the model's
``-m g`` by the measured ``tau_f - m R f_f`` and ``Omega x J Omega`` by ``M_f - J dOmega_f``: with the
model exact and no filter they are equal; with the vehicle heavier than the model (``mismatch``,
``severe``) the measured terms carry the difference, which ``se3`` leaves to its position error.
``m`` and ``J`` are the nominal vehicle's times ``mass_scale`` and ``inertia_scale`` (the control
effectiveness, settings).

**Deviations.** Tal and Karaman filter the body rates with the motor speeds and use the accelerometer
unfiltered in the thrust increment; here every signal goes through the one filter, so that the
increments compare signals of the same delay (Smeur et al.'s synchronisation). ``incremental_thrust =
false`` keeps ``se3``'s ``F`` (INDI on the attitude only). The filter is discretised exactly (zero-order
hold) at the control period and starts at the first readings with zero derivative.

The accelerometer and rotor readings come from the simulator (:class:`perchbench.tracking.SensorReadings`,
``uses_sensors``), with the scenario's ``accelerometer_noise_mps2``; the body rates are the measured
state's. Parameters in ``indi.toml``; figures in ``docs/trackers.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from perchbench.config import POSITIVE, Range, setting
from perchbench.model import State, numpy_backend
from perchbench.problem.launches import Target
from perchbench.problem.vehicle import Vehicle
from perchbench.staged_tracking import matvec
from perchbench.tracking import SensorReadings
from perchbench.trackers.se3 import SE3Settings, SE3Tracker


@dataclass(frozen=True)
class INDISettings(SE3Settings):
    """The settings of ``indi``: those of ``se3`` plus the filter and the effectiveness (``indi.toml``)."""

    filter_hz: float = setting(POSITIVE)
    filter_damping: float = setting(Range(0.0, 10.0, low_open=True))
    mass_scale: float = setting(POSITIVE)
    inertia_scale: float = setting(POSITIVE)
    incremental_thrust: bool = setting()


class LowPass2:
    """The second-order low-pass ``w^2 / (s^2 + 2 zeta w s + w^2)`` over a batch of signals (N, k),
    discretised exactly with the input held over each period; state ``(y, dy/dt)``.

    Args:
        cutoff_hz: ``w / 2 pi``; damping: ``zeta``.
    """

    def __init__(self, cutoff_hz: float, damping: float):
        self.w = 2.0 * np.pi * float(cutoff_hz)
        self.zeta = float(damping)
        self._period = None
        self.y: np.ndarray | None = None
        self.dy: np.ndarray | None = None

    def _discretise(self, period_s: float) -> None:
        from scipy.linalg import expm

        w, z = self.w, self.zeta
        a = np.array([[0.0, 1.0], [-w * w, -2.0 * z * w]])
        ad = expm(a * period_s)
        self._ad = ad
        self._bd = np.linalg.solve(a, (ad - np.eye(2)) @ np.array([0.0, w * w]))  # A^-1 (A_d - I) B
        self._period = period_s

    def update(self, u: np.ndarray, period_s: float) -> None:
        """One period of ``period_s`` with input ``u`` (N, k); the first call starts at ``y = u``, ``dy = 0``."""
        u = np.asarray(u, dtype=float)
        if self.y is None:
            self.y, self.dy = u.copy(), np.zeros_like(u)
            return
        if period_s != self._period:
            self._discretise(period_s)
        ad, bd = self._ad, self._bd
        self.y, self.dy = (ad[0, 0] * self.y + ad[0, 1] * self.dy + bd[0] * u,
                           ad[1, 0] * self.y + ad[1, 1] * self.dy + bd[1] * u)


class INDITracker(SE3Tracker):
    """``se3`` with INDI in place of its model inverse; see the module docstring for the equations."""

    name: ClassVar[str] = "indi"
    config_file: ClassVar[Path | None] = Path(__file__).with_name("indi.toml")
    config_schema = INDISettings
    uses_sensors: ClassVar[bool] = True

    def __init__(self, vehicle: Vehicle, target: Target, config: dict[str, Any] | None = None):
        super().__init__(vehicle, target, config)
        c = self.config
        self.mass = vehicle.mass_kg * float(c["mass_scale"])
        self.inertia = vehicle.inertia_kgm2 * float(c["inertia_scale"])
        self.incremental_thrust = bool(c["incremental_thrust"])

    def _reset_state(self, n: int) -> None:
        super()._reset_state(n)
        c = self.config
        self._filters = {k: LowPass2(float(c["filter_hz"]), float(c["filter_damping"]))
                         for k in ("rate", "motors", "specific_force")}
        self._readings: SensorReadings | None = None
        self._t_last: float | None = None

    def observe(self, readings: SensorReadings) -> None:
        self._readings = readings

    def command(self, t_s: float, state: State) -> np.ndarray:
        if self._readings is None:
            raise RuntimeError("tracker 'indi': command() without the tick's readings (observe())")
        period = 0.0 if self._t_last is None else t_s - self._t_last
        self._t_last = t_s
        f = self._filters
        f["rate"].update(state.body_rate_radps, period)
        f["motors"].update(self._readings.motor_thrust_n, period)
        f["specific_force"].update(self._readings.specific_force_mps2, period)
        return super().command(t_s, state)

    def feedforward_force(self, state: State, acceleration_mps2: np.ndarray) -> np.ndarray:
        """``tau_f + m (a_d - a_f)`` (module docstring); se3's ``m (a_d - g)`` with ``incremental_thrust = false``."""
        if not self.incremental_thrust:
            return super().feedforward_force(state, acceleration_mps2)
        r = state.rotation
        thrust_f = r[:, :, 2] * self._filters["motors"].y.sum(axis=1)[:, None]
        accel_f = matvec(r, self._filters["specific_force"].y) + self.vehicle.gravity_vector
        return thrust_f + self.mass * (acceleration_mps2 - accel_f)

    def feedforward_torque(self, state: State, angular_acceleration_radps2: np.ndarray) -> np.ndarray:
        """``M_f + J (dOmega_des - dOmega_f)`` (module docstring)."""
        torque_f = numpy_backend.wrench(self.vehicle.allocation_matrix, self._filters["motors"].y)[:, 0:3]
        return torque_f + (angular_acceleration_radps2 - self._filters["rate"].dy) @ self.inertia.T
