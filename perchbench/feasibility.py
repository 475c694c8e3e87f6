"""Feasibility check of a plan against a vehicle's limits, run on every plan; its verdict lands in the results.

A plan is feasible for a vehicle when, sampled every ``dt_s`` over ``[0, duration]``, the inputs that
differential flatness (:mod:`perchbench.flatness`) says it needs stay inside the limits shrunk by a
margin ``m`` (a fraction of each range):

* every motor thrust in ``[T_min + m (T_max - T_min), T_max - m (T_max - T_min)]``;
* the collective thrust in ``[4 T_min + 4 m (T_max - T_min), 4 T_max - 4 m (T_max - T_min)]``;
* the body-rate norm at most ``(1 - m) * body_rate_max_radps``.

Where the plan carries its own collective thrust and body rates (``rl``'s rollout, ``collocation``'s
model; the trackers use them too, ``use_plan_attitude``), the inputs come from those instead of from
flatness of the sampled positions: ``dOmega/dt`` by differences of the sampled rates,
``tau = J dOmega/dt + Omega x J Omega`` and ``[T_1..T_4] = A^-1 [tau; T]``. (Flatness of a rollout's
Hermite interpolant differentiates its knot jerks once more and gives motor thrusts of hundreds of
newtons that no part of the plan asks for.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from perchbench.model import numpy_backend

from perchbench.flatness import flat_state
from perchbench.trajectory import Trajectory
from perchbench.problem.vehicle import Vehicle


@dataclass(frozen=True)
class FeasibilityReport:
    """Result of :func:`check_feasibility`; extremes are over the sampled plan.

    Attributes:
        feasible: every limit met with the margin.
        margin: the margin used (fraction of each range).
        min_motor_thrust_n, max_motor_thrust_n: extremes over motors and samples.
        max_collective_thrust_n: largest collective thrust.
        max_body_rate_radps: largest body-rate norm.
        violations: which limits were violated (empty when feasible).
    """

    feasible: bool
    margin: float
    min_motor_thrust_n: float
    max_motor_thrust_n: float
    max_collective_thrust_n: float
    max_body_rate_radps: float
    violations: tuple[str, ...]

    @property
    def detail(self) -> str:
        return "feasible" if self.feasible else "infeasible: " + "; ".join(self.violations)


FEASIBILITY_MARGIN = 0.05
"""The margin of the ``feasible`` column of every run (``RunSpec.feasibility_margin``) and the default of
:func:`check_feasibility`: a plan is feasible when it keeps 5 % of the thrust span and of the body-rate
limit in reserve. (A planner may plan to a margin of its own, e.g. minsnap's ``feasibility_margin``.)"""


def check_feasibility(trajectory: Trajectory, vehicle: Vehicle, margin: float = FEASIBILITY_MARGIN,
                      dt_s: float = 0.01) -> FeasibilityReport:
    """Check a plan against ``vehicle``'s limits with ``margin`` (see the module docstring)."""
    n = max(3, int(np.ceil(trajectory.duration / dt_s)) + 1)
    t = np.linspace(0.0, trajectory.duration, n)
    sample = trajectory.sample(t)
    if sample.thrust_n is not None and sample.body_rate_radps is not None:
        thrust, omega = np.asarray(sample.thrust_n, float), np.asarray(sample.body_rate_radps, float)
        torque = numpy_backend.body_torque(vehicle.inertia_kgm2, omega, np.gradient(omega, t, axis=0))
        motors = numpy_backend.motor_commands(vehicle.inverse_allocation_matrix,
                                              np.concatenate([torque, thrust[:, None]], axis=1))
    else:
        fs = flat_state(vehicle, sample)
        thrust, omega, motors = fs.thrust_n, fs.body_rate_radps, fs.motor_thrust_n
    span = vehicle.thrust_max_n - vehicle.thrust_min_n
    lo, hi = vehicle.thrust_min_n + margin * span, vehicle.thrust_max_n - margin * span
    rate_limit = (1 - margin) * vehicle.body_rate_max_radps
    rates = np.linalg.norm(omega, axis=-1)
    violations = []
    if not np.all(np.isfinite(motors)) or not np.all(np.isfinite(rates)):
        violations.append("non-finite inputs")
    else:
        if motors.min() < lo:
            violations.append(f"motor thrust {motors.min():.3g} N < {lo:.3g} N")
        if motors.max() > hi:
            violations.append(f"motor thrust {motors.max():.3g} N > {hi:.3g} N")
        if thrust.max() > 4 * hi:
            violations.append(f"collective thrust {thrust.max():.3g} N > {4 * hi:.3g} N")
        if thrust.min() < 4 * lo:
            violations.append(f"collective thrust {thrust.min():.3g} N < {4 * lo:.3g} N")
        if rates.max() > rate_limit:
            violations.append(f"body rate {rates.max():.3g} rad/s > {rate_limit:.3g} rad/s")
    return FeasibilityReport(
        feasible=not violations,
        margin=margin,
        min_motor_thrust_n=float(np.nanmin(motors)),
        max_motor_thrust_n=float(np.nanmax(motors)),
        max_collective_thrust_n=float(np.nanmax(thrust)),
        max_body_rate_radps=float(np.nanmax(rates)),
        violations=tuple(violations),
    )
