"""The model's physical constants as one named structure that every backend reads."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class ModelParameters(NamedTuple):
    """Constants of :func:`perchbench.model.equations.state_derivative` (SI, contiguous float64).

    A NamedTuple so that numba takes it as one argument (a typed tuple of floats and arrays).

    Attributes:
        mass_kg: m.
        inertia_kgm2: (3, 3) J, body frame.
        inertia_inverse: (3, 3) J^-1.
        allocation: (4, 4) A, ``[tau; T] = A [T_1..T_4]``.
        allocation_inverse: (4, 4) A^-1.
        gravity_mps2: (3,) g, world frame.
        motor_time_constant_s: tau_m (0: ideal motors).
    """

    mass_kg: float
    inertia_kgm2: np.ndarray
    inertia_inverse: np.ndarray
    allocation: np.ndarray
    allocation_inverse: np.ndarray
    gravity_mps2: np.ndarray
    motor_time_constant_s: float


def model_parameters(vehicle) -> ModelParameters:
    """The :class:`ModelParameters` of a :class:`perchbench.problem.vehicle.Vehicle`."""
    f64 = lambda a: np.array(a, dtype=np.float64, order="C")  # noqa: E731  (own, writable copies: one array type)
    return ModelParameters(float(vehicle.mass_kg), f64(vehicle.inertia_kgm2), f64(vehicle.inverse_inertia_kgm2),
                           f64(vehicle.allocation_matrix), f64(vehicle.inverse_allocation_matrix),
                           f64(vehicle.gravity_vector), float(vehicle.motor_time_constant_s))
