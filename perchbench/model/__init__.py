"""The quadrotor model, written once (:mod:`~perchbench.model.equations`), and its backends.

============================  ==========================================================================
module                        holds
============================  ==========================================================================
``equations``                 the forward and inverse rigid-body equations, motor lag, allocation: the
                              one definition, on tuples of components
``parameters``                :class:`ModelParameters`, the constants every backend reads
``state``                     the flat state ``(N, 22)`` and :class:`State`, its named views
``numba_backend``             the equations compiled (one vehicle, a batch), integrators, SO(3) projection
``numpy_backend``             the equations on numpy arrays (batches, inverse dynamics along trajectories)
``casadi_backend``            the equations on CasADi symbols (the collocation planner's model)
``compile``                   numba compilation whose cache follows every model source
============================  ==========================================================================

This module's :func:`step` is the plant's step (the compiled batch); :func:`derivative` the numpy one.
"""

from __future__ import annotations

import numpy as np

from perchbench.model.parameters import ModelParameters, model_parameters
from perchbench.model.state import STATE_LAYOUT, STATE_SIZE, Integrator, State

__all__ = ["ModelParameters", "model_parameters", "STATE_LAYOUT", "STATE_SIZE", "Integrator", "State", "step",
           "derivative", "wrench", "specific_thrust_acceleration"]


def step(vehicle, state: State, command_n: np.ndarray, dt_s: float, integrator: Integrator | str = Integrator.RK4,
         external_force_n: np.ndarray | None = None) -> State:
    """Advance a batch by one step of ``dt_s`` with the commands held; returns a new state.

    Args:
        vehicle: the physical parameters of the integrated model.
        state: N vehicles.
        command_n: (N, 4) commanded motor thrusts (N); clipped to the motor limits by the caller.
        dt_s: step length.
        integrator: ``"euler"`` or ``"rk4"``.
        external_force_n: optional (N, 3) world-frame force held over the step.
    """
    from perchbench.model import numba_backend

    x = np.ascontiguousarray(state.array, dtype=float)
    u = np.ascontiguousarray(np.broadcast_to(np.asarray(command_n, dtype=float), (x.shape[0], 4)))
    out = np.empty_like(x)
    rk4 = Integrator(integrator) is Integrator.RK4
    if external_force_n is None:
        numba_backend.step_batch_free(x, u, float(dt_s), rk4, vehicle.model_parameters, out)
    else:
        force = np.ascontiguousarray(np.broadcast_to(np.asarray(external_force_n, dtype=float), (x.shape[0], 3)))
        numba_backend.step_batch(x, u, float(dt_s), rk4, vehicle.model_parameters, force, out)
    return State(out)


def derivative(vehicle, x: np.ndarray, command_n: np.ndarray, external_force_n: np.ndarray | None = None) -> np.ndarray:
    """dx/dt (N, 22) of flat states x (N, 22) under motor commands (N, 4) (numpy backend). With ideal
    motors the motor entries are zero (:func:`step` writes the command into the state)."""
    from perchbench.model import numpy_backend

    return numpy_backend.derivative(vehicle.model_parameters, np.asarray(x, dtype=float), command_n, external_force_n)


def wrench(vehicle, motor_thrust_n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Body torques (N, 3) in N m and collective thrust (N,) in N from motor thrusts (N, 4)."""
    from perchbench.model import numpy_backend

    w = numpy_backend.wrench(vehicle.allocation_matrix, motor_thrust_n)
    return w[..., :3], w[..., 3]


def specific_thrust_acceleration(vehicle, acceleration_mps2: np.ndarray) -> np.ndarray:
    """Thrust vector per unit mass ``a - g`` (..., 3) needed for a world acceleration (..., 3)."""
    from perchbench.model import numpy_backend

    return numpy_backend.specific_thrust(vehicle.gravity_vector, acceleration_mps2)
