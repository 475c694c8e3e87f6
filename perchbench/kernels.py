"""The numba kernels: the rigid-body model of :mod:`perchbench.dynamics` for one vehicle, the RL
planner's single-launch policy rollout and the training environment's transition.

They live in one module on purpose: numba's on-disk cache (``cache=True``) is keyed by the source file
of each compiled function and does not notice a change in a function it calls from another file, so
kernels that call each other must share a file (a change anywhere here recompiles all of them).

The batched numpy model costs ~100 us of interpreter overhead per step for a single vehicle and a few
dozen small-array ops per step for a batch; the RL planner's one-launch rollout
(:mod:`planners.rl_rollout`) and the training environment's transition
(:mod:`perchbench.learning.env_kernel`) run these compiled loops instead (a few us per vehicle-step):

* :func:`derivative_one`: :func:`perchbench.dynamics.derivative` written out per element (eq.
  rotor_dynamic: ``[tau; T] = A [T_1..T_4]``, ``dv = (T/m) R e3 + g``, ``dR = R hat(Omega)``,
  ``dOmega = J^-1 (tau - Omega x J Omega)``, first-order motor lag when ``tau_m > 0``);
* :func:`step_one`: Euler or RK4 with the commands held, then R projected onto SO(3) by the SVD polar
  factor, as :func:`perchbench.dynamics.step`;
* :func:`step_one_ns`: the same with the polar factor by Newton-Schulz iterations
  ``X <- X (3 I - X^T X) / 2`` run to convergence (``|X^T X - I| < 1e-14``, at most 8), the same
  orthogonal factor without a LAPACK call (used inside parallel loops).

The flat state layout is ``perchbench.dynamics.STATE_LAYOUT`` (22 numbers, R row-major). The model
constants are passed as arguments (:func:`model_arrays`). Compiled functions are cached on disk
(``cache=True``). numba is a dependency of perchbench; where it cannot be imported :data:`AVAILABLE`
is false, the functions run as (very slow) Python, and callers use their numpy/torch paths instead.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

try:
    from numba import njit

    AVAILABLE = True
except ImportError:  # pragma: no cover - numba is a dependency; the numpy path is the fallback
    AVAILABLE = False

    def njit(*args, **kwargs):
        def wrap(f):
            return f
        return wrap if not args or not callable(args[0]) else args[0]

    prange = range
else:
    from numba import prange


def cache_is_warm(name: str) -> bool:
    """True when the on-disk cache of kernel ``name`` exists (numba then loads it instead of compiling,
    which takes seconds on a first run). Looks where numba puts it: ``__pycache__`` beside this file,
    else ``NUMBA_CACHE_DIR``."""
    places = [Path(__file__).parent / "__pycache__"]
    if os.environ.get("NUMBA_CACHE_DIR"):
        places.append(Path(os.environ["NUMBA_CACHE_DIR"]))
    return not AVAILABLE or any(any(place.rglob(f"kernels.{name}-*.nbi")) for place in places if place.is_dir())


def model_arrays(vehicle) -> tuple:
    """(mass, J, J^-1, allocation A, gravity vector, motor time constant) of a Vehicle, contiguous float64."""
    return (float(vehicle.mass_kg), np.ascontiguousarray(vehicle.inertia_kgm2, dtype=float),
            np.ascontiguousarray(vehicle.inverse_inertia_kgm2, dtype=float),
            np.ascontiguousarray(vehicle.allocation_matrix, dtype=float),
            np.asarray(vehicle.gravity_vector, dtype=float), float(vehicle.motor_time_constant_s))


@njit(cache=True)
def derivative_one(x, u, mass, inertia, inertia_inv, alloc, gravity, tau_m, out):
    """dx/dt of one flat state x (22,) under motor commands u (4,), written into ``out`` (22,)."""
    t0 = x[18] if tau_m > 0 else u[0]
    t1 = x[19] if tau_m > 0 else u[1]
    t2 = x[20] if tau_m > 0 else u[2]
    t3 = x[21] if tau_m > 0 else u[3]
    tq0 = alloc[0, 0] * t0 + alloc[0, 1] * t1 + alloc[0, 2] * t2 + alloc[0, 3] * t3
    tq1 = alloc[1, 0] * t0 + alloc[1, 1] * t1 + alloc[1, 2] * t2 + alloc[1, 3] * t3
    tq2 = alloc[2, 0] * t0 + alloc[2, 1] * t1 + alloc[2, 2] * t2 + alloc[2, 3] * t3
    coll = alloc[3, 0] * t0 + alloc[3, 1] * t1 + alloc[3, 2] * t2 + alloc[3, 3] * t3
    out[0] = x[3]
    out[1] = x[4]
    out[2] = x[5]
    # R row-major in x[6:15]: R[i, j] = x[6 + 3 i + j]; b_z = column 2
    out[3] = x[8] * coll / mass + gravity[0]
    out[4] = x[11] * coll / mass + gravity[1]
    out[5] = x[14] * coll / mass + gravity[2]
    wx, wy, wz = x[15], x[16], x[17]
    for i in range(3):
        r0 = x[6 + 3 * i]
        r1 = x[7 + 3 * i]
        r2 = x[8 + 3 * i]
        out[6 + 3 * i] = r1 * wz - r2 * wy
        out[7 + 3 * i] = -r0 * wz + r2 * wx
        out[8 + 3 * i] = r0 * wy - r1 * wx
    jw0 = inertia[0, 0] * wx + inertia[0, 1] * wy + inertia[0, 2] * wz
    jw1 = inertia[1, 0] * wx + inertia[1, 1] * wy + inertia[1, 2] * wz
    jw2 = inertia[2, 0] * wx + inertia[2, 1] * wy + inertia[2, 2] * wz
    g0 = tq0 - (wy * jw2 - wz * jw1)
    g1 = tq1 - (wz * jw0 - wx * jw2)
    g2 = tq2 - (wx * jw1 - wy * jw0)
    out[15] = inertia_inv[0, 0] * g0 + inertia_inv[0, 1] * g1 + inertia_inv[0, 2] * g2
    out[16] = inertia_inv[1, 0] * g0 + inertia_inv[1, 1] * g1 + inertia_inv[1, 2] * g2
    out[17] = inertia_inv[2, 0] * g0 + inertia_inv[2, 1] * g1 + inertia_inv[2, 2] * g2
    for i in range(4):
        out[18 + i] = (u[i] - x[18 + i]) / tau_m if tau_m > 0 else 0.0


@njit(cache=True)
def integrate_one(x, u, dt, rk4, mass, inertia, inertia_inv, alloc, gravity, tau_m, out, scratch):
    """Euler or RK4 step of ``dt`` from x (22,) with u (4,) held, into ``out`` (22,), before the
    projection onto SO(3); ``scratch`` (5, 22) holds the stages."""
    k1, k2, k3, k4, y = scratch[0], scratch[1], scratch[2], scratch[3], scratch[4]
    derivative_one(x, u, mass, inertia, inertia_inv, alloc, gravity, tau_m, k1)
    if rk4:
        for i in range(22):
            y[i] = x[i] + 0.5 * dt * k1[i]
        derivative_one(y, u, mass, inertia, inertia_inv, alloc, gravity, tau_m, k2)
        for i in range(22):
            y[i] = x[i] + 0.5 * dt * k2[i]
        derivative_one(y, u, mass, inertia, inertia_inv, alloc, gravity, tau_m, k3)
        for i in range(22):
            y[i] = x[i] + dt * k3[i]
        derivative_one(y, u, mass, inertia, inertia_inv, alloc, gravity, tau_m, k4)
        for i in range(22):
            out[i] = x[i] + (dt / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    else:
        for i in range(22):
            out[i] = x[i] + dt * k1[i]
    if tau_m <= 0:
        for i in range(4):
            out[18 + i] = u[i]


@njit(cache=True)
def step_one(x, u, dt, rk4, mass, inertia, inertia_inv, alloc, gravity, tau_m, out):
    """One step of ``dt`` with u held (Euler or RK4), R projected onto SO(3) by the SVD polar factor
    (as :func:`perchbench.rotations.project_to_so3`); result in ``out`` (22,)."""
    integrate_one(x, u, dt, rk4, mass, inertia, inertia_inv, alloc, gravity, tau_m, out, np.empty((5, 22)))
    polar_svd(out)


@njit(cache=True)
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
    p = uu @ vt
    for i in range(3):
        for j in range(3):
            r[6 + 3 * i + j] = p[i, j]


@njit(cache=True)
def polar_ns(r):
    """Orthogonal polar factor of the near-orthogonal R in r[6:15] (row-major), in place, by
    ``X <- X (3 I - X^T X) / 2`` until ``max |X^T X - I| < 1e-14`` (at most 8 iterations; it converges
    quadratically when the singular values are in (0, sqrt 3)). Returns whether it converged (r is
    then unchanged)."""
    a, b, c = r[6], r[7], r[8]
    d, e, f = r[9], r[10], r[11]
    g, h, k = r[12], r[13], r[14]
    converged = False
    for _ in range(9):
        # G = X^T X (symmetric)
        g00 = a * a + d * d + g * g
        g11 = b * b + e * e + h * h
        g22 = c * c + f * f + k * k
        g01 = a * b + d * e + g * h
        g02 = a * c + d * f + g * k
        g12 = b * c + e * f + h * k
        dev = max(abs(g00 - 1.0), abs(g11 - 1.0), abs(g22 - 1.0), abs(g01), abs(g02), abs(g12))
        if dev < 1e-14:
            converged = True
            break
        # C = 1.5 I - 0.5 G; X <- X C
        c00, c11, c22 = 1.5 - 0.5 * g00, 1.5 - 0.5 * g11, 1.5 - 0.5 * g22
        c01, c02, c12 = -0.5 * g01, -0.5 * g02, -0.5 * g12
        a, b, c = a * c00 + b * c01 + c * c02, a * c01 + b * c11 + c * c12, a * c02 + b * c12 + c * c22
        d, e, f = d * c00 + e * c01 + f * c02, d * c01 + e * c11 + f * c12, d * c02 + e * c12 + f * c22
        g, h, k = g * c00 + h * c01 + k * c02, g * c01 + h * c11 + k * c12, g * c02 + h * c12 + k * c22
    if converged:
        r[6], r[7], r[8] = a, b, c
        r[9], r[10], r[11] = d, e, f
        r[12], r[13], r[14] = g, h, k
    return converged


@njit(cache=True)
def step_one_ns(x, u, dt, rk4, mass, inertia, inertia_inv, alloc, gravity, tau_m, out, scratch):
    """:func:`step_one` with the Newton-Schulz polar factor (:func:`polar_ns`, no LAPACK call, no
    allocation: ``scratch`` (5, 22)); the SVD where it does not converge (a step turning the body by
    more than ~1 rad)."""
    integrate_one(x, u, dt, rk4, mass, inertia, inertia_inv, alloc, gravity, tau_m, out, scratch)
    if not polar_ns(out):
        polar_svd(out)


# ------------------------------------------------------------- the rl planner's rollout (planners/rl_rollout.py)
OUTCOME_CODES = ("running", "contact", "floor", "diverged", "timeout")
"""Outcome of :func:`rollout_one`, by the code it returns."""

POS_SCALE_M = 1.0
VEL_SCALE_MPS = 2.0
RATE_SCALE_RADPS = 10.0


@njit(cache=True)
def _policy_thrust(x, perch, w1, b1, w2, b2, w3, b3, lo, hi, out):
    """The deterministic policy's motor thrusts (4,) at state x (22,); weights as (in, out) arrays."""
    obs = np.empty(18)
    for i in range(3):
        obs[i] = (x[i] - perch[i]) / POS_SCALE_M
        obs[3 + i] = x[3 + i] / VEL_SCALE_MPS
        obs[15 + i] = x[15 + i] / RATE_SCALE_RADPS
    for i in range(9):
        obs[6 + i] = x[6 + i]
    h1 = np.maximum(obs @ w1 + b1, 0.0)
    h2 = np.maximum(h1 @ w2 + b2, 0.0)
    z = h2 @ w3 + b3
    for i in range(4):
        out[i] = lo + 0.5 * (np.tanh(z[i]) + 1.0) * (hi - lo)


@njit(cache=True)
def limit_commands_one(x, u, dt, lo, hi, rate_max, accel_max, inertia, inertia_inv, alloc, alloc_inv):
    """:func:`planners.rl.limit_commands` for one state x (22,): ``u`` (4,) changed in place."""
    if math.isfinite(rate_max) or math.isfinite(accel_max):
        wx, wy, wz = x[15], x[16], x[17]
        w = np.array([wx, wy, wz])
        jw = inertia @ w
        gyro = np.array([wy * jw[2] - wz * jw[1], wz * jw[0] - wx * jw[2], wx * jw[1] - wy * jw[0]])
        wrench = alloc @ u
        acc = inertia_inv @ (wrench[0:3] - gyro)
        norm = math.sqrt(acc[0] ** 2 + acc[1] ** 2 + acc[2] ** 2)
        if norm > accel_max:
            acc = acc * (accel_max / norm)
        ahead = w + dt * acc
        speed = math.sqrt(ahead[0] ** 2 + ahead[1] ** 2 + ahead[2] ** 2)
        if speed > rate_max:
            acc = (ahead * (rate_max / speed) - w) / dt
            norm = math.sqrt(acc[0] ** 2 + acc[1] ** 2 + acc[2] ** 2)
            if norm > accel_max:
                acc = acc * (accel_max / norm)
        tq = inertia @ acc + gyro
        full = np.array([tq[0], tq[1], tq[2], wrench[3]])
        v = alloc_inv @ full
        for i in range(4):
            u[i] = v[i]
    for i in range(4):
        u[i] = min(max(u[i], lo), hi)


@njit(cache=True)
def rollout_one(x0, perch, w1, b1, w2, b2, w3, b3, lo, hi, dt, rk4, n_steps, floor_z, box_x_min, box_yz_max,
                max_rate, mass, inertia, inertia_inv, alloc, gravity, tau_m, states, commands, limits, alloc_inv):
    """Roll the policy out from x0 (22,) for at most ``n_steps``; fills ``states`` (n_steps+1, 22) and
    ``commands`` (n_steps, 4). ``limits`` = (command low, command high, body-rate bound, angular-acceleration
    bound), applied by :func:`limit_commands_one` when ``limits[4] > 0``. Returns (outcome code, index k of
    the last step taken, crossing fraction)."""
    for i in range(22):
        states[0, i] = x0[i]
    u = np.empty(4)
    for k in range(n_steps):
        x = states[k]
        xn = states[k + 1]
        _policy_thrust(x, perch, w1, b1, w2, b2, w3, b3, lo, hi, u)
        if limits[4] > 0:
            limit_commands_one(x, u, dt, limits[0], limits[1], limits[2], limits[3], inertia, inertia_inv, alloc,
                               alloc_inv)
        for i in range(4):
            commands[k, i] = u[i]
        step_one(x, u, dt, rk4, mass, inertia, inertia_inv, alloc, gravity, tau_m, xn)
        if x[0] < perch[0] and xn[0] >= perch[0]:
            return 1, k, (perch[0] - x[0]) / (xn[0] - x[0])
        finite = True
        for i in range(22):
            if not np.isfinite(xn[i]):
                finite = False
        if not finite:
            return 3, k, 0.0
        if xn[2] <= floor_z:
            return 2, k, 0.0
        rate = np.sqrt(xn[15] ** 2 + xn[16] ** 2 + xn[17] ** 2)
        if (xn[0] < box_x_min or abs(xn[1] - perch[1]) > box_yz_max or abs(xn[2] - perch[2]) > box_yz_max
                or rate > max_rate):
            return 3, k, 0.0
    return 4, n_steps - 1, 0.0


@njit(cache=True)
def crossing_one(x_k, u_k, dt, rk4, frac, wall_x, mass, inertia, inertia_inv, alloc, gravity, tau_m):
    """The state on the wall inside the step from x_k (22,) under u_k (4,): the secant iteration of
    :func:`planners.rl.crossing_state`. Returns (state (22,) with x = wall_x, step fraction s)."""
    out = np.empty(22)
    s0 = max(frac, 1e-6)
    s1 = min(1.0, s0 * 1.01 + 1e-4)
    step_one(x_k, u_k, s0 * dt, rk4, mass, inertia, inertia_inv, alloc, gravity, tau_m, out)
    f0 = out[0] - wall_x
    step_one(x_k, u_k, s1 * dt, rk4, mass, inertia, inertia_inv, alloc, gravity, tau_m, out)
    f1 = out[0] - wall_x
    for _ in range(4):
        if abs(f1) < 1e-12 or f1 == f0:
            break
        s_new = min(max(s1 - f1 * (s1 - s0) / (f1 - f0), 1e-6), 1.0)
        s0, f0, s1 = s1, f1, s_new
        step_one(x_k, u_k, s1 * dt, rk4, mass, inertia, inertia_inv, alloc, gravity, tau_m, out)
        f1 = out[0] - wall_x
    step_one(x_k, u_k, s1 * dt, rk4, mass, inertia, inertia_inv, alloc, gravity, tau_m, out)
    out[0] = wall_x
    return out, s1


# ------------------------------------------------------------- the training transition (perchbench/learning/env_kernel.py)
@njit(cache=True)
def _attitude_error(bx, by, bz):
    """Angle (rad) between b_z = (bx, by, bz) and -x (``perchbench.learning.env.attitude_error``)."""
    n = math.sqrt(bx * bx + by * by + bz * bz)
    c = min(max(-bx / n, -1.0 + 1e-7), 1.0 - 1e-7)
    return math.acos(c)


PLANT_COLUMNS = ("mass_scale", "inertia_scale", "motor_time_constant_s", "actuation_delay_s", "thrust_scale")
"""Columns of the per-vehicle plant array of :func:`transition_kernel` (domain randomisation)."""


@njit(cache=True, parallel=True)
def transition_kernel(x_all, z_all, t_all, perch, params, model_inertia, model_inertia_inv, model_alloc,
                      gravity, model_alloc_inv, plant, prev_applied, x_out, reward_out, outcome_out, success_out, u_buf,
                      scratch, alloc_buf, mid_buf, applied_out):
    """``PerchEnv.transition`` for N vehicles: x_all (N, 22), z_all (N, 4), t_all (N,) in; next states
    (N, 22), rewards (N,), outcome codes (N,) int64, success (N,) bool out; ``u_buf`` (N, 4),
    ``scratch`` (N, 5, 22), ``alloc_buf`` (N, 4, 4) and ``mid_buf`` (N, 22) float64 work arrays.
    ``params`` (float64) packs the vehicle and ``EnvConfig`` numbers in the order of :func:`pack_params`.

    ``plant`` (N, 5) is each vehicle's plant (``PLANT_COLUMNS``): mass and inertia scales of the model,
    motor time constant, actuation delay d (0 <= d <= dt) and thrust scale. The thrust the plant gets is
    ``thrust_scale * command``; over the step it receives ``prev_applied`` (N, 4) (what it got last
    step; a row of NaN: this step's thrust) for the first d seconds and the new command after (two integration steps where d > 0);
    ``applied_out`` (N, 4) is the new one. The inertia scale s enters through the torque rows of the
    allocation: ``(s J)^-1 (tau - Omega x s J Omega) = J^-1 (tau / s - Omega x J Omega)``.

    With action limits (``params[27:30]``: thrust margin, body-rate and angular-acceleration bounds, 0 =
    none) the command is first held to them by :func:`limit_commands_one` on the nominal model (the
    policy's action parameterisation; the planner's rollout applies the same)."""
    (mass, tau_m, lo, hi, hover, dt, rk4f, w1, w2, w3, contact_bonus, k_e, k_att, k_vn, k_vt, k_rate, v_star,
     crash_penalty, k_progress, gamma_shaping, floor_z, box_x_min, box_yz_max, max_rate, max_time,
     w_action_rate, w_body_rate, act_margin, act_rate, act_accel) = (
        params[0], params[1], params[2], params[3], params[4], params[5], params[6], params[7], params[8],
        params[9], params[10], params[11], params[12], params[13], params[14], params[15], params[16],
        params[17], params[18], params[19], params[20], params[21], params[22], params[23], params[24],
        params[25], params[26], params[27], params[28], params[29])
    rk4 = rk4f > 0.5
    limited = act_margin > 0 or act_rate > 0 or act_accel > 0
    rate_bound = act_rate if act_rate > 0 else math.inf
    accel_bound = act_accel if act_accel > 0 else math.inf
    lo_m, hi_m = lo + act_margin * (hi - lo), hi - act_margin * (hi - lo)
    n = x_all.shape[0]
    wall = perch[0]
    for i in prange(n):
        x = x_all[i]
        xn = x_out[i]
        u = u_buf[i]
        a2 = 0.0
        du2 = 0.0
        for k in range(4):
            u[k] = lo + 0.5 * (math.tanh(z_all[i, k]) + 1.0) * (hi - lo)
        if limited:
            limit_commands_one(x, u, dt, lo_m, hi_m, rate_bound, accel_bound, model_inertia, model_inertia_inv,
                               model_alloc, model_alloc_inv)
        for k in range(4):
            a2 += ((u[k] - hover) / (hi - lo)) ** 2
        mass_i = mass * plant[i, 0]
        alloc_i = alloc_buf[i]
        for r in range(4):
            for c in range(4):
                alloc_i[r, c] = model_alloc[r, c] / plant[i, 1] if r < 3 else model_alloc[r, c]
        tau_i = plant[i, 2]
        delay_i = plant[i, 3]
        held = prev_applied[i]
        for k in range(4):
            applied_out[i, k] = plant[i, 4] * u[k]
        if math.isnan(held[0]):  # no previous thrust given: as if it were this step's
            held = applied_out[i]
        for k in range(4):
            du2 += ((applied_out[i, k] - held[k]) / (hi - lo)) ** 2
        if delay_i > 0:
            mid = mid_buf[i]
            step_one_ns(x, held, delay_i, rk4, mass_i, model_inertia, model_inertia_inv, alloc_i, gravity,
                        tau_i, mid, scratch[i])
            step_one_ns(mid, applied_out[i], dt - delay_i, rk4, mass_i, model_inertia, model_inertia_inv, alloc_i,
                        gravity, tau_i, xn, scratch[i])
        else:
            step_one_ns(x, applied_out[i], dt, rk4, mass_i, model_inertia, model_inertia_inv, alloc_i, gravity,
                        tau_i, xn, scratch[i])
        # the paper's running cost, the smoothness terms and the progress shaping
        r0, r1, r2 = x[0] - perch[0], x[1] - perch[1], x[2] - perch[2]
        dist = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
        d_x = max(-r0, 0.0)
        reward = -dt * (w1 * math.exp(-d_x) * _attitude_error(x[8], x[11], x[14]) + w2 * dist + w3 * math.sqrt(a2))
        reward -= w_action_rate * math.sqrt(du2)
        reward -= dt * w_body_rate * math.sqrt(xn[15] ** 2 + xn[16] ** 2 + xn[17] ** 2) / 10.0
        dist_new = math.sqrt((xn[0] - perch[0]) ** 2 + (xn[1] - perch[1]) ** 2 + (xn[2] - perch[2]) ** 2)
        reward += k_progress * (dist - gamma_shaping * dist_new)
        # contact, interpolated linearly to the wall: xc = x + s (xn - x)
        crossed = (x[0] < wall) and (xn[0] >= wall)
        s = (wall - x[0]) / max(xn[0] - x[0], 1e-9)
        s = min(max(s, 0.0), 1.0)
        c1, c2, c3 = x[1] + s * (xn[1] - x[1]), x[2] + s * (xn[2] - x[2]), x[3] + s * (xn[3] - x[3])
        c4, c5 = x[4] + s * (xn[4] - x[4]), x[5] + s * (xn[5] - x[5])
        c8, c11, c14 = x[8] + s * (xn[8] - x[8]), x[11] + s * (xn[11] - x[11]), x[14] + s * (xn[14] - x[14])
        c15, c16, c17 = x[15] + s * (xn[15] - x[15]), x[16] + s * (xn[16] - x[16]), x[17] + s * (xn[17] - x[17])
        err = math.sqrt((c1 - perch[1]) ** 2 + (c2 - perch[2]) ** 2)
        att_c = _attitude_error(c8, c11, c14)
        vn = c3
        vt = math.sqrt(c4 * c4 + c5 * c5)
        rate_c = math.sqrt(c15 * c15 + c16 * c16 + c17 * c17)
        contact_r = (contact_bonus - k_e * min(err / 0.1, 3.0) - k_att * att_c / 0.35
                     - k_vn * min(abs(vn - v_star), 2.0) - k_vt * min(vt, 2.0) - k_rate * min(rate_c / 10.0, 2.0))
        pitch = math.degrees(math.atan2(-c8, c14))
        success = crossed and (err <= 0.05) and (abs(pitch - 90.0) <= 10.0) and (vn <= 2.0)
        # episode ends
        finite = True
        for k in range(22):
            if not math.isfinite(xn[k]):
                finite = False
        floor = (not crossed) and (xn[2] <= floor_z)
        box = (not crossed) and ((xn[0] < box_x_min) or (abs(xn[1] - perch[1]) > box_yz_max)
                                 or (abs(xn[2] - perch[2]) > box_yz_max) or not finite)
        spin = (not crossed) and (math.sqrt(xn[15] ** 2 + xn[16] ** 2 + xn[17] ** 2) > max_rate)
        timeout = (not crossed) and (t_all[i] + dt >= max_time - 1e-9)
        code = 0
        if crossed:
            code = 1
        elif floor:
            code = 2
        elif box:
            code = 3
        elif spin:
            code = 4
        elif timeout:
            code = 5
        if crossed:
            reward += contact_r
        if code >= 2:
            reward -= crash_penalty
        if not finite:
            for k in range(22):
                xn[k] = x[k]
        reward_out[i] = reward
        outcome_out[i] = code
        success_out[i] = success
