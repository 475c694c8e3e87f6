"""The compiled task kernels: the policy's command limits, the RL planner's single-launch rollout and
the training environment's batched transition.

They call the model (:mod:`perchbench.model.numba_backend`, the equations of
:mod:`perchbench.model.equations`) and the task rules (:mod:`perchbench.problem.task`) and add only what is
theirs: the policy's forward pass, the order of one control step, the reward. Compiled with
:func:`perchbench.model.compile.compiled`, whose cache follows every source they inline.

* :func:`limit_commands_one`: the action limits (thrust margin, body-rate and angular-acceleration
  bounds) on the nominal model;
* :func:`pitch_trim_one`: the pitch trim of the ``rl`` planner's rollout near the wall (and of the
  ``policy`` tracker that flies it);
* :func:`rollout_one`: the deterministic policy rolled out from one state until the wall, the floor,
  the box or the time limit (:class:`perchbench.problem.task.Outcome` codes);
* :func:`crossing_one`: the state on the wall inside the crossing step, integrated with the model;
* :func:`transition_kernel`: ``PerchEnv.transition`` for N vehicles, each on its own plant;
* :func:`launch_states`, :func:`restart_episodes`: launch states from uniform draws, and the training
  environment's restart of the vehicles whose episode ended, in place.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from perchbench.model import equations
from perchbench.model.compile import AVAILABLE, compiled, is_cached, jitable, prange
from perchbench.model.numba_backend import NO_FORCE, step_one
from perchbench.model.parameters import ModelParameters
from perchbench.problem.task import (OBS_SIZE, Bounds, classify_step_up, crosses_wall, crossing_fraction, judge_contact,
                                     observe_one, pitch_deg_of, thrust_axis_error_rad, thrust_from_action)

__all__ = ["AVAILABLE", "is_cached", "limit_commands_one", "limit_commands_batch", "policy_thrust", "rollout_one",
           "crossing_one", "transition_kernel", "TransitionOutputs", "TransitionWork", "launch_states", "restart_episodes",
           "PLANT_COLUMNS"]

@jitable
def policy_thrust(x, aim, condition, weights, lo, hi, out):
    """The deterministic policy's motor thrusts (4,) at state x (22,) aiming at ``aim`` (3,):
    ``T = lo + (tanh z + 1) / 2 (hi - lo)`` with ``z = W3 relu(W2 relu(W1 obs + b1) + b2) + b3``;
    ``weights`` = (W1, b1, W2, b2, W3, b3), W as (in, out) arrays. The observation is the state's
    (:func:`perchbench.problem.task.observe_one`) followed by ``condition`` (0 numbers for a wall policy,
    :data:`perchbench.problem.task.CONDITION_SIZE` for a surface-conditioned one)."""
    w1, b1, w2, b2, w3, b3 = weights
    obs = np.empty(OBS_SIZE + condition.shape[0])
    observe_one(x, aim, obs)
    for i in range(condition.shape[0]):
        obs[OBS_SIZE + i] = condition[i]
    h1 = np.maximum(obs @ w1 + b1, 0.0)
    h2 = np.maximum(h1 @ w2 + b2, 0.0)
    z = h2 @ w3 + b3
    for i in range(4):
        out[i] = thrust_from_action(z[i], lo, hi)


@jitable
def limit_commands_one(x, u, dt, lo, hi, rate_max, accel_max, p):
    """Motor commands ``u`` (4,) in state x (22,) changed in place to keep the action limits over the
    next step of ``dt``, on the model ``p``:

    1. ``|dOmega| <= accel_max`` (scaled down along itself), ``dOmega = J^-1 (tau - Omega x J Omega)``;
    2. ``|Omega + dt dOmega| <= rate_max``: where the one-step prediction leaves the ball, dOmega is the one
       that lands on its surface along the predicted direction, then 1. again;
    3. ``u = A^-1 [J dOmega + Omega x J Omega; T]`` (the collective thrust kept), clipped to [lo, hi].

    With both bounds infinite only the clipping is applied."""
    if math.isfinite(rate_max) or math.isfinite(accel_max):
        w = (x[15], x[16], x[17])
        wr = equations.wrench(p.allocation, (u[0], u[1], u[2], u[3]))
        acc = equations.angular_acceleration(p.inertia_kgm2, p.inertia_inverse, w, (wr[0], wr[1], wr[2]))
        a0, a1, a2 = acc
        norm = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        if norm > accel_max:
            a0, a1, a2 = a0 * (accel_max / norm), a1 * (accel_max / norm), a2 * (accel_max / norm)
        h0, h1, h2 = w[0] + dt * a0, w[1] + dt * a1, w[2] + dt * a2
        speed = math.sqrt(h0 * h0 + h1 * h1 + h2 * h2)
        if speed > rate_max:
            k = rate_max / speed
            a0, a1, a2 = (h0 * k - w[0]) / dt, (h1 * k - w[1]) / dt, (h2 * k - w[2]) / dt
            norm = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
            if norm > accel_max:
                a0, a1, a2 = a0 * (accel_max / norm), a1 * (accel_max / norm), a2 * (accel_max / norm)
        tq = equations.body_torque(p.inertia_kgm2, w, (a0, a1, a2))
        v = equations.motor_commands(p.allocation_inverse, (tq[0], tq[1], tq[2], wr[3]))
        for i in range(4):
            u[i] = v[i]
    for i in range(4):
        u[i] = min(max(u[i], lo), hi)


@jitable
def pitch_trim_one(x, u, alpha, p):
    """Motor commands ``u`` (4,) in state x (22,) changed in place to add the angular acceleration
    ``alpha`` (rad/s^2) about the world axis -y, which turns the thrust axis towards -x (the perching pitch
    of :func:`perchbench.rotations.pitch_deg` grows): ``u = A^-1 (A u + [J R^T (-e_y) alpha; 0])``, the
    collective thrust kept (no limits)."""
    # R^T (-e_y) is minus the second row of R (x[6:15], row-major)
    tq = equations.body_torque(p.inertia_kgm2, (0.0, 0.0, 0.0), (-x[9] * alpha, -x[10] * alpha, -x[11] * alpha))
    wr = equations.wrench(p.allocation, (u[0], u[1], u[2], u[3]))
    v = equations.motor_commands(p.allocation_inverse, (wr[0] + tq[0], wr[1] + tq[1], wr[2] + tq[2], wr[3]))
    for i in range(4):
        u[i] = v[i]


@compiled
def pitch_trim_batch(x, u, alpha, distance, wall_x, p):
    """:func:`pitch_trim_one` for N states x (N, 22) and commands u (N, 4), in place, where the flight is
    within ``distance[i]`` (m) of the wall plane ``x = wall_x`` and ``alpha[i]`` (N,) is not 0."""
    for i in range(x.shape[0]):
        if alpha[i] != 0.0 and wall_x - x[i, 0] < distance[i]:
            pitch_trim_one(x[i], u[i], alpha[i], p)


@compiled
def limit_commands_batch(x, u, dt, lo, hi, rate_max, accel_max, p):
    """:func:`limit_commands_one` for N states x (N, 22) and commands u (N, 4), in place."""
    for i in range(x.shape[0]):
        limit_commands_one(x[i], u[i], dt, lo, hi, rate_max, accel_max, p)


@compiled
def rollout_one(x0, aim, wall_x, trim, weights, lo, hi, dt, rk4, n_steps, bounds, p, limits, states, commands,
                condition, up):
    """Roll the policy, observing its position relative to ``aim`` (3,) and ``condition`` (see
    :func:`policy_thrust`), out from x0 (22,) until it crosses the wall plane ``x = wall_x`` (at most
    ``n_steps`` on the model ``p``, whose gravity may be turned: a surface's frame); fills ``states``
    (n_steps+1, 22) and ``commands`` (n_steps, 4). ``trim`` = (alpha, distance): within ``distance`` (m)
    of the wall the policy's commands get the pitch angular acceleration ``alpha`` of
    :func:`pitch_trim_one` (0: none). ``limits`` = (command low, command high, body-rate
    bound, angular-acceleration bound, on) applied by :func:`limit_commands_one` when on > 0, after the trim;
    ``bounds`` a :class:`perchbench.problem.task.Bounds` about ``aim``, its floor a height along world up
    ``up`` (3-tuple; :func:`perchbench.problem.task.classify_step_up`). Returns (:class:`perchbench.problem.task.Outcome`
    code, index k of the last step taken, crossing fraction)."""
    scratch = np.empty((5, 22))
    for i in range(22):
        states[0, i] = x0[i]
    u = np.empty(4)
    for k in range(n_steps):
        x = states[k]
        xn = states[k + 1]
        policy_thrust(x, aim, condition, weights, lo, hi, u)
        trimmed = trim[0] != 0.0 and wall_x - x[0] < trim[1]
        if trimmed:
            pitch_trim_one(x, u, trim[0], p)
        if limits[4] > 0:
            limit_commands_one(x, u, dt, limits[0], limits[1], limits[2], limits[3], p)
        elif trimmed:
            for i in range(4):
                u[i] = min(max(u[i], lo), hi)
        for i in range(4):
            commands[k, i] = u[i]
        step_one(x, u, dt, rk4, p, NO_FORCE, xn, scratch)
        crossed = crosses_wall(x[0], xn[0], wall_x)
        code = classify_step_up(xn, aim, bounds, crossed, up[0], up[1], up[2])
        if code == 1:
            return 1, k, (wall_x - x[0]) / (xn[0] - x[0])
        if code != 0:
            return code, k, 0.0
    return 5, n_steps - 1, 0.0


@compiled
def crossing_one(x_k, u_k, dt, rk4, frac, wall_x, p):
    """The state on the wall inside the step from x_k (22,) under u_k (4,): the step fraction s with
    ``x(s dt) = wall_x`` by secant iterations from the linear estimate ``frac``, each a model step of
    ``s dt``. Returns (state (22,) with x = wall_x, s)."""
    out = np.empty(22)
    scratch = np.empty((5, 22))
    s0 = max(frac, 1e-6)
    s1 = min(1.0, s0 * 1.01 + 1e-4)
    step_one(x_k, u_k, s0 * dt, rk4, p, NO_FORCE, out, scratch)
    f0 = out[0] - wall_x
    step_one(x_k, u_k, s1 * dt, rk4, p, NO_FORCE, out, scratch)
    f1 = out[0] - wall_x
    for _ in range(4):
        if abs(f1) < 1e-12 or f1 == f0:
            break
        s_new = min(max(s1 - f1 * (s1 - s0) / (f1 - f0), 1e-6), 1.0)
        s0, f0, s1 = s1, f1, s_new
        step_one(x_k, u_k, s1 * dt, rk4, p, NO_FORCE, out, scratch)
        f1 = out[0] - wall_x
    step_one(x_k, u_k, s1 * dt, rk4, p, NO_FORCE, out, scratch)
    out[0] = wall_x
    return out, s1


# ------------------------------------------------------------- the training transition
class TransitionOutputs(NamedTuple):
    """What :func:`transition_kernel` writes, N rows each (float64 unless noted)."""

    state: np.ndarray
    """(N, 22) next states (a non-finite step keeps its state)."""
    reward: np.ndarray
    """(N,) rewards."""
    outcome: np.ndarray
    """(N,) int64 :class:`perchbench.problem.task.Outcome` codes."""
    success: np.ndarray
    """(N,) bool: a contact the success rule accepts."""
    applied: np.ndarray
    """(N, 4) the thrust each plant received at the end of the step."""
    observation: np.ndarray
    """(N, 18 + C) observations of the next states (C = 3 for a surface-conditioned env, else 0)."""

    @classmethod
    def empty(cls, n: int, obs_size: int = OBS_SIZE) -> "TransitionOutputs":
        return cls(np.empty((n, 22)), np.empty(n), np.empty(n, dtype=np.int64), np.empty(n, dtype=np.bool_),
                   np.empty((n, 4)), np.empty((n, obs_size)))


TRANSITION_CHUNKS = 32
"""The vehicles of one :func:`transition_kernel` call are split into at most this many contiguous chunks,
each with its own work rows (fewer work arrays than vehicles keep the step's memory in the caches)."""


class TransitionWork(NamedTuple):
    """Work arrays of :func:`transition_kernel`, one row per chunk of vehicles (C = min(N,
    :data:`TRANSITION_CHUNKS`) rows): commands (C, 4), integrator stages (C, 5, 22), per-plant allocation
    (C, 4, 4), the state at the end of an actuation delay (C, 22)."""

    commands: np.ndarray
    stages: np.ndarray
    allocation: np.ndarray
    delayed: np.ndarray

    @classmethod
    def empty(cls, n: int) -> "TransitionWork":
        """Work arrays for N vehicles."""
        c = max(1, min(int(n), TRANSITION_CHUNKS))
        return cls(np.empty((c, 4)), np.empty((c, 5, 22)), np.empty((c, 4, 4)), np.empty((c, 22)))


PLANT_COLUMNS = ("mass_scale", "inertia_scale", "motor_time_constant_s", "actuation_delay_s", "thrust_scale")
"""Columns of the per-vehicle plant array of :func:`transition_kernel` (domain randomisation)."""


@compiled(parallel=True)
def transition_kernel(x_all, z_all, t_all, perch, env, p, plant, prev_applied, gravity, out, work):
    """``PerchEnv.transition`` for N vehicles: states x_all (N, 22), pre-squash actions z_all (N, 4) and
    episode times t_all (N,) in; ``out`` a :class:`TransitionOutputs` and ``work`` a
    :class:`TransitionWork` of N rows each. ``env`` is a
    :class:`perchbench.learning.env_kernel.EnvParameters`, ``p`` the nominal
    :class:`perchbench.model.parameters.ModelParameters`.

    ``plant`` (N, 5) is each vehicle's plant (:data:`PLANT_COLUMNS`): mass and inertia scales of the
    model, motor time constant, actuation delay d (0 <= d <= dt) and thrust scale. The plant receives
    ``thrust_scale * command``; over the step it gets ``prev_applied`` (N, 4) (what it got last step; a
    row of NaN: this step's thrust) for the first d seconds and the new command after (two integration
    steps where d > 0); ``out.applied`` (N, 4) is the new one. The inertia scale s enters through the
    torque rows of the allocation: ``(s J)^-1 (tau - Omega x s J Omega) = J^-1 (tau / s - Omega x J Omega)``.

    ``gravity`` (N, 3) is each vehicle's gravity vector: the model's, or in a surface-conditioned env
    the one of its episode's surface frame, ``-g R_S^T e_z``; the floor is a height along ``-gravity``
    and with ``out.observation`` wider than 18 columns the observation ends with world up in that frame,
    ``-gravity / |gravity|`` (:data:`perchbench.problem.task.CONDITION_SIZE`).

    With action limits (thrust margin, body-rate and angular-acceleration bounds, 0 = none) the command
    is first held to them by :func:`limit_commands_one` on the nominal model (the policy's action
    parameterisation; the planner's rollout applies the same)."""
    # numba's parallel loop takes scalars and arrays only: the named tuples are unpacked here
    x_out, reward_out, outcome_out, success_out, applied_out, obs_out = out
    u_buf, scratch, alloc_buf, mid_buf = work
    lo, hi, dt, rk4, hover, max_time = env.thrust_min_n, env.thrust_max_n, env.dt_s, env.rk4, env.hover_motor_n, env.max_time_s
    floor_z, x_min, yz_half, rate_max = env.bounds
    w1, w2, w3, w_action_rate, w_body_rate = env.w1, env.w2, env.w3, env.w_action_rate, env.w_body_rate
    contact_bonus, k_e, k_att, k_vn, k_vt, k_rate = env.contact_bonus, env.k_e, env.k_att, env.k_vn, env.k_vt, env.k_rate
    success_bonus = env.success_bonus
    v_star, crash_penalty, k_progress, gamma_shaping = (env.target_normal_speed_mps, env.crash_penalty, env.k_progress,
                                                         env.gamma_shaping)
    error_max, pitch_max, normal_max = env.contact_error_max_m, env.pitch_error_max_deg, env.normal_speed_max_mps
    mass, inertia, inertia_inv, alloc, alloc_inv, gravity_nominal, tau_nominal = p
    limited = env.action_thrust_margin > 0 or env.action_body_rate_max_radps > 0 or env.action_angular_acceleration_max_radps2 > 0
    rate_bound = env.action_body_rate_max_radps if env.action_body_rate_max_radps > 0 else math.inf
    accel_bound = env.action_angular_acceleration_max_radps2 if env.action_angular_acceleration_max_radps2 > 0 else math.inf
    lo_m, hi_m = lo + env.action_thrust_margin * (hi - lo), hi - env.action_thrust_margin * (hi - lo)
    n = x_all.shape[0]
    chunks = u_buf.shape[0]
    wall = perch[0]
    for chunk in prange(chunks):
        for i in range(chunk * n // chunks, (chunk + 1) * n // chunks):
            nominal = ModelParameters(mass, inertia, inertia_inv, alloc, alloc_inv, gravity_nominal, tau_nominal)
            bounds = Bounds(floor_z, x_min, yz_half, rate_max)
            x = x_all[i]
            xn = x_out[i]
            u = u_buf[chunk]
            a2 = 0.0
            du2 = 0.0
            for k in range(4):
                u[k] = thrust_from_action(z_all[i, k], lo, hi)
            if limited:
                limit_commands_one(x, u, dt, lo_m, hi_m, rate_bound, accel_bound, nominal)
            for k in range(4):
                a2 += ((u[k] - hover) / (hi - lo)) ** 2
            if plant[i, 1] == 1.0:
                alloc_i = alloc
            else:
                alloc_i = alloc_buf[chunk]
                for r in range(4):
                    for c in range(4):
                        alloc_i[r, c] = alloc[r, c] / plant[i, 1] if r < 3 else alloc[r, c]
            g_i = gravity[i]
            g_norm = math.sqrt(g_i[0] * g_i[0] + g_i[1] * g_i[1] + g_i[2] * g_i[2])
            up0, up1, up2 = -g_i[0] / g_norm, -g_i[1] / g_norm, -g_i[2] / g_norm
            plant_i = ModelParameters(mass * plant[i, 0], inertia, inertia_inv, alloc_i, alloc_inv, g_i, plant[i, 2])
            delay_i = plant[i, 3]
            held = prev_applied[i]
            for k in range(4):
                applied_out[i, k] = plant[i, 4] * u[k]
            if math.isnan(held[0]):  # no previous thrust given: as if it were this step's
                held = applied_out[i]
            for k in range(4):
                du2 += ((applied_out[i, k] - held[k]) / (hi - lo)) ** 2
            if delay_i > 0:
                mid = mid_buf[chunk]
                step_one(x, held, delay_i, rk4, plant_i, NO_FORCE, mid, scratch[chunk])
                step_one(mid, applied_out[i], dt - delay_i, rk4, plant_i, NO_FORCE, xn, scratch[chunk])
            else:
                step_one(x, applied_out[i], dt, rk4, plant_i, NO_FORCE, xn, scratch[chunk])
            # the paper's running cost, the smoothness terms and the progress shaping
            r0, r1, r2 = x[0] - perch[0], x[1] - perch[1], x[2] - perch[2]
            dist = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
            d_x = max(-r0, 0.0)
            reward = -dt * (w1 * math.exp(-d_x) * thrust_axis_error_rad(x[8], x[11], x[14]) + w2 * dist
                            + w3 * math.sqrt(a2))
            reward -= w_action_rate * math.sqrt(du2)
            reward -= dt * w_body_rate * math.sqrt(xn[15] ** 2 + xn[16] ** 2 + xn[17] ** 2) / 10.0
            dist_new = math.sqrt((xn[0] - perch[0]) ** 2 + (xn[1] - perch[1]) ** 2 + (xn[2] - perch[2]) ** 2)
            reward += k_progress * (dist - gamma_shaping * dist_new)
            # contact: the state interpolated linearly to the wall, xc = x + s (xn - x)
            crossed = crosses_wall(x[0], xn[0], wall)
            success = False
            if crossed:
                s = crossing_fraction(x[0], xn[0], wall)
                c1, c2, c3 = x[1] + s * (xn[1] - x[1]), x[2] + s * (xn[2] - x[2]), x[3] + s * (xn[3] - x[3])
                c4, c5 = x[4] + s * (xn[4] - x[4]), x[5] + s * (xn[5] - x[5])
                c8, c11, c14 = x[8] + s * (xn[8] - x[8]), x[11] + s * (xn[11] - x[11]), x[14] + s * (xn[14] - x[14])
                c15, c16, c17 = x[15] + s * (xn[15] - x[15]), x[16] + s * (xn[16] - x[16]), x[17] + s * (xn[17] - x[17])
                err = math.sqrt((c1 - perch[1]) ** 2 + (c2 - perch[2]) ** 2)
                vt = math.sqrt(c4 * c4 + c5 * c5)
                rate_c = math.sqrt(c15 * c15 + c16 * c16 + c17 * c17)
                reward += (contact_bonus - k_e * min(err / 0.1, 3.0) - k_att * thrust_axis_error_rad(c8, c11, c14) / 0.35
                           - k_vn * min(abs(c3 - v_star), 2.0) - k_vt * min(vt, 2.0) - k_rate * min(rate_c / 10.0, 2.0))
                success = judge_contact(err, pitch_deg_of(c8, c14), c3, error_max, pitch_max, normal_max) == 0
                if success:
                    reward += success_bonus
            code = classify_step_up(xn, perch, bounds, crossed, up0, up1, up2)
            if code == 0 and t_all[i] + dt >= max_time - 1e-9:
                code = 5
            if code >= 2:
                reward -= crash_penalty
            if code == 3:
                finite = True
                for k in range(22):
                    if not math.isfinite(xn[k]):
                        finite = False
                if not finite:
                    for k in range(22):
                        xn[k] = x[k]
            reward_out[i] = reward
            outcome_out[i] = code
            success_out[i] = success
            observe_one(xn, perch, obs_out[i])
            if obs_out.shape[1] > OBS_SIZE:
                obs_out[i, OBS_SIZE], obs_out[i, OBS_SIZE + 1], obs_out[i, OBS_SIZE + 2] = up0, up1, up2


@jitable
def launch_one(u, position_min, position_max, velocity_min, velocity_max, perch, tilt_max_rad, hover_n, incline_range,
               g, x, obs, gravity):
    """One launch state x (22,) and its observation obs (18 + C,) from uniform draws ``u`` in [0, 1) (see
    :func:`launch_states`). With an ``incline_range`` [low, high] (deg; empty: none) the launch is in the
    frame of a surface at incline ``low + (high - low) u[8]``: the attitude ``Ry(90 - i)^T R_tilt`` (the
    near-hover attitude of the world turned into that frame), ``gravity`` (3,) ``-g (-cos i, 0, sin i)``
    and the observation's last 3 numbers world up in that frame; else ``gravity`` = (0, 0, -g)."""
    for k in range(3):
        x[k] = perch[k] + position_min[k] + (position_max[k] - position_min[k]) * u[k]
        x[3 + k] = velocity_min[k] + (velocity_max[k] - velocity_min[k]) * u[3 + k]
    tilt, az = tilt_max_rad * u[6], 2.0 * math.pi * u[7]
    ax, ay = math.cos(az), math.sin(az)
    sn, cs = math.sin(tilt), 1.0 - math.cos(tilt)
    # K = hat((ax, ay, 0)); K^2 = a a^T - I
    x[6], x[7], x[8] = 1.0 + cs * (ax * ax - 1.0), cs * ax * ay, sn * ay
    x[9], x[10], x[11] = cs * ax * ay, 1.0 + cs * (ay * ay - 1.0), -sn * ax
    x[12], x[13], x[14] = -sn * ay, sn * ax, 1.0 - cs
    for k in range(15, 18):
        x[k] = 0.0
    for k in range(18, 22):
        x[k] = hover_n
    up0, up2 = 0.0, 1.0
    if incline_range.shape[0] == 2:
        incline = math.radians(incline_range[0] + (incline_range[1] - incline_range[0]) * u[8])
        up0, up2 = -math.cos(incline), math.sin(incline)
        # Ry(90 - i)^T = [[sin i, 0, -cos i], [0, 1, 0], [cos i, 0, sin i]] = [[up2, 0, up0], [0, 1, 0], [-up0, 0, up2]]
        for c in range(3):
            r0, r2 = x[6 + c], x[12 + c]
            x[6 + c] = up2 * r0 + up0 * r2
            x[12 + c] = -up0 * r0 + up2 * r2
    gravity[0], gravity[1], gravity[2] = (-g * up0, 0.0, -g * up2) if incline_range.shape[0] == 2 else (0.0, 0.0, -g)
    observe_one(x, perch, obs)
    if obs.shape[0] > OBS_SIZE:
        obs[OBS_SIZE], obs[OBS_SIZE + 1], obs[OBS_SIZE + 2] = up0, 0.0, up2


@compiled
def launch_states(uniforms, position_min, position_max, velocity_min, velocity_max, perch, tilt_max_rad, hover_n,
                  incline_range, g, x_out, obs_out, gravity_out):
    """Launch states (k, 22), their observations (k, 18 + C) and gravity vectors (k, 3) from uniform draws
    ``uniforms`` (k, 8 or 9) in [0, 1): position ``perch + min + (max - min) u`` (3), velocity likewise (3),
    a tilt ``tilt_max u`` about the horizontal axis at azimuth ``2 pi u`` (Rodrigues: ``R = I + sin a K +
    (1 - cos a) K^2``), no body rates, motors at ``hover_n``; with an ``incline_range`` the surface's
    incline from the ninth draw (:func:`launch_one`)."""
    for i in range(uniforms.shape[0]):
        launch_one(uniforms[i], position_min, position_max, velocity_min, velocity_max, perch, tilt_max_rad, hover_n,
                   incline_range, g, x_out[i], obs_out[i], gravity_out[i])


@compiled
def restart_episodes(done, uniforms, plants, position_min, position_max, velocity_min, velocity_max, perch,
                     tilt_max_rad, hover_n, incline_range, g, x, obs, plant, prev_applied, t, ep_return, gravity):
    """Start new episodes in place in the rows where ``done`` (N,) is true, the j-th such row from
    ``uniforms[j]`` (k, 8 or 9) (a launch as :func:`launch_states`) on the plant ``plants[j]`` (k, 5)
    (:data:`PLANT_COLUMNS`): the state x (N, 22) with its motors at the plant's hover thrust
    ``hover_n * mass_scale``, which is also the thrust held before the launch ``prev_applied`` (N, 4);
    its observation into ``obs`` (N, 18 + C, any float dtype), its gravity into ``gravity`` (N, 3),
    ``t`` and ``ep_return`` (N,) zeroed."""
    j = 0
    for i in range(done.shape[0]):
        if not done[i]:
            continue
        launch_one(uniforms[j], position_min, position_max, velocity_min, velocity_max, perch, tilt_max_rad, hover_n,
                   incline_range, g, x[i], obs[i], gravity[i])
        hover = hover_n * plants[j, 0]
        for k in range(4):
            x[i, 18 + k] = hover
            prev_applied[i, k] = hover
        for k in range(plant.shape[1]):
            plant[i, k] = plants[j, k]
        t[i] = 0.0
        ep_return[i] = 0.0
        j += 1
