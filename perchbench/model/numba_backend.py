"""The model compiled by numba: :func:`perchbench.model.equations.state_derivative` on one vehicle's flat
state, the integrators, the projection onto SO(3) and a batched step.

* :func:`derivative_one`: the equations on floats, written into ``out`` (22,);
* :func:`integrate_one`: explicit Euler or classical RK4 with the commands held over the step;
* :func:`project_rotation`: the orthogonal polar factor of R by Newton-Schulz iterations
  ``X <- X (3 I - X^T X) / 2`` run to convergence (``max |X^T X - I| < 1e-14``, at most 8; quadratic
  for singular values in (0, sqrt 3)), the SVD polar factor where they do not converge (a step turning
  the body by more than ~1 rad). Both give the factor :func:`perchbench.rotations.project_to_so3`
  computes, without a LAPACK call on the common path;
* :func:`step_one`: integrate, then project;
* :func:`step_batch`: :func:`step_one` over N vehicles (the plant's step).

The parameters are one :class:`perchbench.model.parameters.ModelParameters`. Compiled functions are
cached on disk (:func:`perchbench.model.compile.compiled`).
"""

from __future__ import annotations

import numpy as np

from perchbench.model import equations
from perchbench.model.compile import compiled, jitable
from perchbench.model.state import STATE_SIZE


NO_FORCE = None
"""The external force of a step without one (the force terms are then compiled out)."""


@jitable
def _store(d, out):
    """The 22 components of a derivative into ``out`` (22,), written out (a loop over the tuple would index
    it at run time)."""
    (out[0], out[1], out[2], out[3], out[4], out[5], out[6], out[7], out[8], out[9], out[10], out[11], out[12],
     out[13], out[14], out[15], out[16], out[17], out[18], out[19], out[20], out[21]) = d


@jitable
def derivative_one(x, u, p, force, out):
    """dx/dt of one flat state x (22,) under commands u (4,) and the world force ``force`` (a 3-tuple, N,
    or None), into ``out`` (22,)."""
    _store(equations.state_derivative(x, (u[0], u[1], u[2], u[3]), p, force), out)


@jitable
def integrate_one(x, u, dt, rk4, p, force, out, scratch):
    """Euler or RK4 step of ``dt`` from x (22,) with u (4,) and ``force`` (3-tuple or None) held, into ``out``
    (22,), before the projection; ``scratch`` (5, 22) holds the stages. Ideal motors: the thrust states
    take the commands. (The equations are compiled into each stage: :func:`equations.state_derivative`
    is inlined, so the model parameters are not copied on every evaluation.)"""
    k1, k2, k3, k4, y = scratch[0], scratch[1], scratch[2], scratch[3], scratch[4]
    c = (u[0], u[1], u[2], u[3])
    _store(equations.state_derivative(x, c, p, force), k1)
    if rk4:
        for i in range(STATE_SIZE):
            y[i] = x[i] + 0.5 * dt * k1[i]
        _store(equations.state_derivative(y, c, p, force), k2)
        for i in range(STATE_SIZE):
            y[i] = x[i] + 0.5 * dt * k2[i]
        _store(equations.state_derivative(y, c, p, force), k3)
        for i in range(STATE_SIZE):
            y[i] = x[i] + dt * k3[i]
        _store(equations.state_derivative(y, c, p, force), k4)
        for i in range(STATE_SIZE):
            out[i] = x[i] + (dt / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    else:
        for i in range(STATE_SIZE):
            out[i] = x[i] + dt * k1[i]
    if p.motor_time_constant_s <= 0:
        for i in range(4):
            out[18 + i] = u[i]


@jitable
def polar_svd(r):
    """Orthogonal polar factor of R in r[6:15] (row-major), in place, by the SVD."""
    m = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            m[i, j] = r[6 + 3 * i + j]
    uu, _, vt = np.linalg.svd(m)
    if np.linalg.det(uu) * np.linalg.det(vt) < 0:
        for i in range(3):
            uu[i, 2] = -uu[i, 2]
    q = uu @ vt
    for i in range(3):
        for j in range(3):
            r[6 + 3 * i + j] = q[i, j]


@jitable
def polar_newton_schulz(r):
    """Orthogonal polar factor of the near-orthogonal R in r[6:15], in place, by Newton-Schulz
    iterations (see the module docstring). Returns whether they converged (else r is unchanged)."""
    a, b, c = r[6], r[7], r[8]
    d, e, f = r[9], r[10], r[11]
    g, h, k = r[12], r[13], r[14]
    converged = False
    for _ in range(9):
        g00 = a * a + d * d + g * g  # G = X^T X (symmetric)
        g11 = b * b + e * e + h * h
        g22 = c * c + f * f + k * k
        g01 = a * b + d * e + g * h
        g02 = a * c + d * f + g * k
        g12 = b * c + e * f + h * k
        dev = max(abs(g00 - 1.0), abs(g11 - 1.0), abs(g22 - 1.0), abs(g01), abs(g02), abs(g12))
        if dev < 1e-14:
            converged = True
            break
        c00, c11, c22 = 1.5 - 0.5 * g00, 1.5 - 0.5 * g11, 1.5 - 0.5 * g22  # C = 1.5 I - 0.5 G; X <- X C
        c01, c02, c12 = -0.5 * g01, -0.5 * g02, -0.5 * g12
        a, b, c = a * c00 + b * c01 + c * c02, a * c01 + b * c11 + c * c12, a * c02 + b * c12 + c * c22
        d, e, f = d * c00 + e * c01 + f * c02, d * c01 + e * c11 + f * c12, d * c02 + e * c12 + f * c22
        g, h, k = g * c00 + h * c01 + k * c02, g * c01 + h * c11 + k * c12, g * c02 + h * c12 + k * c22
    if converged:
        r[6], r[7], r[8] = a, b, c
        r[9], r[10], r[11] = d, e, f
        r[12], r[13], r[14] = g, h, k
    return converged


@jitable
def project_rotation(x):
    """R in x[6:15] onto SO(3), in place: Newton-Schulz, the SVD where it does not converge."""
    if not polar_newton_schulz(x):
        polar_svd(x)


@jitable(inline=True)
def step_one(x, u, dt, rk4, p, force, out, scratch):
    """One step of ``dt`` from x (22,) with u (4,) and ``force`` (3-tuple) held, R projected onto SO(3);
    result in ``out`` (22,); ``scratch`` (5, 22) work space."""
    integrate_one(x, u, dt, rk4, p, force, out, scratch)
    project_rotation(out)


@compiled
def step_batch(x, u, dt, rk4, p, force, out):
    """:func:`step_one` for N vehicles: x (N, 22), u (N, 4), force (N, 3) -> out (N, 22)."""
    scratch = np.empty((5, STATE_SIZE))
    for i in range(x.shape[0]):
        step_one(x[i], u[i], dt, rk4, p, (force[i, 0], force[i, 1], force[i, 2]), out[i], scratch)


@compiled
def step_batch_free(x, u, dt, rk4, p, out):
    """:func:`step_batch` without an external force."""
    scratch = np.empty((5, STATE_SIZE))
    for i in range(x.shape[0]):
        step_one(x[i], u[i], dt, rk4, p, NO_FORCE, out[i], scratch)


@compiled
def derivative_batch(x, u, p, force, out):
    """:func:`derivative_one` for N vehicles: x (N, 22), u (N, 4), force (N, 3) -> out (N, 22)."""
    for i in range(x.shape[0]):
        derivative_one(x[i], u[i], p, (force[i, 0], force[i, 1], force[i, 2]), out[i])
