"""The closed loop compiled: the ``se3`` and ``pd-geometric`` trackers, the actuation pipeline, the
plant and the task's events of a batch of flights in one numba call.

:func:`perchbench.simulation.fly` runs a batch step by step in Python: per control tick the tracker's
batched numpy ``command``, per plant step the compiled plant and the event checks. Those numpy calls
cost ~20 ms a flight at a batch of 64. :func:`fly_staged` runs the same loop flight by flight inside one
compiled function, reading the tracker's :class:`~perchbench.reference.ReferenceTable` (tabulated by
``tracker.reset`` as before) and writing the end state of each flight, its tracking-error sums and the
traces of the recorded flights; :func:`fly_batch` turns those into the same
:class:`~perchbench.simulation.FlightResult` objects. The numpy trackers stay the definition: the
compiled loop is tested against them flight by flight (``tests/test_compiled_flight.py``: states,
contact and traces to 1e-9), and ``fly`` uses it only where it does the same thing:

* the tracker is ``se3`` or ``pd-geometric`` itself (a subclass may change ``command``), any settings;
* no replanning (a replan re-tabulates the reference during the flight);
* any scenario: mass, inertia and thrust errors, motor lag, actuation delay, sensor noise (drawn up
  front by the same generators, the attitude noise's ``exp`` taken in numpy), wind, gusts and drag.

Per control tick, with the measured state, the equations are those of ``trackers/se3.py`` and
``trackers/pd_geometric.py`` (their module docstrings) and of :mod:`perchbench.staged_tracking` (stage
III, ``perch_turn`` step or blend; the motor-lag lead of the feed-forward), the allocation that of
:func:`perchbench.allocation.motor_thrusts`; per plant step, the delay line, the thrust scale,
:func:`perchbench.model.numba_backend.step_one` and the events of ``fly`` in its order (contact, floor,
diverged, spin, timeout). Without replanning the acceleration offset of a plan switch is zero, so it is
left out. ``SimulationConfig.compiled_loop = false`` (``--set simulation.compiled_loop=false``) flies
every batch through the numpy loop.
"""

from __future__ import annotations

import math

import numpy as np

from perchbench.model import numba_backend
from perchbench.model.compile import compiled, jitable
from perchbench.model.state import STATE_SIZE
from perchbench.problem.task import Outcome

# the kernel's outcome codes (perchbench.problem.task.Outcome), in the order fly() checks them
RUNNING, CONTACT, FLOOR, DIVERGED, SPIN = int(Outcome.RUNNING), int(Outcome.CONTACT), int(Outcome.FLOOR), \
    int(Outcome.DIVERGED), int(Outcome.SPIN)
TIMEOUT = int(Outcome.TIMEOUT)

STAGE_PATH = 2
STAGE_PERCH = 3


# ------------------------------------------------------------------------------------ small linear algebra
@jitable
def _cross(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@jitable
def _norm(a):
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


@jitable
def _matmul(a, b, out):
    """out = a @ b (3x3)."""
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]


@jitable
def _matmul_tn(a, b, out):
    """out = a^T @ b (3x3)."""
    for i in range(3):
        for j in range(3):
            out[i, j] = a[0, i] * b[0, j] + a[1, i] * b[1, j] + a[2, i] * b[2, j]


@jitable
def _matvec(m, v, out):
    for i in range(3):
        out[i] = m[i, 0] * v[0] + m[i, 1] * v[1] + m[i, 2] * v[2]


@jitable
def _rotation_from_thrust_axis(b, yaw, out, w):
    """``perchbench.rotations.rotation_from_thrust_axis`` of one axis ``b`` (3,) and heading; w (2, 3) work."""
    nb = _norm(b)
    bz = w[0]
    for i in range(3):
        bz[i] = b[i] / nb
    ey0, ey1 = -math.sin(yaw), math.cos(yaw)
    bx = w[1]
    bx[0] = ey1 * bz[2] - 0.0 * bz[1]
    bx[1] = 0.0 * bz[0] - ey0 * bz[2]
    bx[2] = ey0 * bz[1] - ey1 * bz[0]
    nx = _norm(bx)
    for i in range(3):
        bx[i] = bx[i] / nx
    for i in range(3):
        out[i, 0] = bx[i]
        out[i, 2] = bz[i]
    out[0, 1] = bz[1] * bx[2] - bz[2] * bx[1]
    out[1, 1] = bz[2] * bx[0] - bz[0] * bx[2]
    out[2, 1] = bz[0] * bx[1] - bz[1] * bx[0]


@jitable
def _axis_angle(axis, angle, out):
    """Rodrigues' formula (``perchbench.rotations.axis_angle``): I + sin K + (1 - cos) K^2."""
    s, c1 = math.sin(angle), 1.0 - math.cos(angle)
    x, y, z = axis[0], axis[1], axis[2]
    k = ((0.0, -z, y), (z, 0.0, -x), (-y, x, 0.0))
    for i in range(3):
        for j in range(3):
            kk = k[i][0] * k[0][j] + k[i][1] * k[1][j] + k[i][2] * k[2][j]
            out[i, j] = (1.0 if i == j else 0.0) + s * k[i][j] + c1 * kk


@jitable
def _tilt_to_thrust_axis(r, b, out, w):
    """``perchbench.rotations.tilt_to_thrust_axis`` of one attitude r (3, 3) onto the axis b (3,);
    w (3, 3, 3) work."""
    nb = _norm(b)
    b0, b1, b2 = b[0] / nb, b[1] / nb, b[2] / nb
    a0, a1, a2 = r[0, 2], r[1, 2], r[2, 2]
    c = a0 * b0 + a1 * b1 + a2 * b2
    q = w[0]
    if c < -1.0 + 1e-9:
        ax = w[1, 0]
        for i in range(3):
            ax[i] = r[i, 0]
        _axis_angle(ax, np.pi, q)
    else:
        s0, s1, s2 = a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0
        k = ((0.0, -s2, s1), (s2, 0.0, -s0), (-s1, s0, 0.0))
        for i in range(3):
            for j in range(3):
                kk = k[i][0] * k[0][j] + k[i][1] * k[1][j] + k[i][2] * k[2][j]
                q[i, j] = (1.0 if i == j else 0.0) + k[i][j] + kk / (1.0 + c)
    _matmul(q, r, out)


# ------------------------------------------------------------------------------------ allocation
@jitable
def _largest_scale(base, delta, lower, upper):
    """``perchbench.allocation.largest_scale`` of one flight."""
    s = np.inf
    for i in range(4):
        if delta[i] > 0:
            s = min(s, (upper - base[i]) / delta[i])
        elif delta[i] < 0:
            s = min(s, (lower - base[i]) / delta[i])
    return min(max(s, 0.0), 1.0)


@jitable
def _motor_thrusts(a_inv, torque, thrust, lo, hi, torque_first, boost_max, out, w):
    """``perchbench.allocation.motor_thrusts`` of one flight into out (4,); w (3, 4) work."""
    rp, yaw, base = w[0], w[1], w[2]
    for m in range(4):
        rp[m] = torque[0] * a_inv[m, 0] + torque[1] * a_inv[m, 1]
        yaw[m] = torque[2] * a_inv[m, 2]
    if not torque_first:
        collective = min(max(thrust, 4 * lo), 4 * hi)
        for m in range(4):
            base[m] = collective / 4.0
        s_rp = _largest_scale(base, rp, lo, hi)
        for m in range(4):
            out[m] = base[m] + s_rp * rp[m]
    else:
        spread = max(rp[0], rp[1], rp[2], rp[3]) - min(rp[0], rp[1], rp[2], rp[3])
        s_rp = (hi - lo) / spread if spread > hi - lo else 1.0
        for m in range(4):
            rp[m] = s_rp * rp[m]
        requested = min(max(thrust / 4.0, lo), hi)
        share = min(max(requested, lo - min(rp[0], rp[1], rp[2], rp[3])), hi - max(rp[0], rp[1], rp[2], rp[3]))
        share = min(share, requested + boost_max * (hi - lo))
        for m in range(4):
            base[m] = share
        s = _largest_scale(base, rp, lo, hi)
        for m in range(4):
            out[m] = base[m] + s * rp[m]
    s_y = _largest_scale(out, yaw, lo, hi)
    for m in range(4):
        out[m] = min(max(out[m] + s_y * yaw[m], lo), hi)


# ------------------------------------------------------------------------------------ the trackers
# Parameters of a tracker, packed for the kernel:
#   gains (8, 3): se3 k_x, k_v, k_R, k_Omega; pd-geometric k_x, k_v, k_R, k_p, k_i, k_d, integrator limit;
#   flags (9,): rate feed-forward, re-express, perch rate feed-forward, blend, torque first, and for
#   pd-geometric: attitude from the plan, projected perch thrust, angular acceleration feed-forward;
#   reals (7,): epsilon, switch window, thrust boost, mass, pd-geometric's filter coefficient and period, the
#   motor lag of the feed-forward's lead (0: none).
SE3, PD_GEOMETRIC = 0, 1


@jitable
def _stage(i, t, x, normal, point, epsilon, window, duration, stage, t_switch):
    """``StagedReferenceTracker._update_stage`` of one flight; returns whether it is in stage III."""
    d = (x[0] - point[0]) * normal[0] + (x[1] - point[1]) * normal[1] + (x[2] - point[2]) * normal[2]
    close = d < epsilon
    if window > 0:
        close = close and t >= duration[i] - window
    if stage[i] != STAGE_PERCH and close:
        t_switch[i] = t
    if stage[i] == STAGE_PERCH or close:
        stage[i] = STAGE_PERCH
    return stage[i] == STAGE_PERCH


@jitable
def _perch_reference(i, t, r_p, r_ref, plan_w, plan_dw, duration, end_att, tab_dt, perch_ff, blend, t_switch,
                     r_out, w_out, dw_out, w3, w33, w333):
    """``StagedReferenceTracker.perch_reference`` of one flight from R_P ``r_p``: the target attitude
    into ``r_out``, its rate into ``w_out`` and the stage's angular acceleration feed-forward (the
    plan's plus the blend's where the plan's rotation is kept, else 0) into ``dw_out``."""
    tmp, axis, cr = w3[10], w3[11], w3[12]
    q, m1 = w33[3], w33[4]
    if not (perch_ff and t < duration[i]):
        for a in range(3):
            for b in range(3):
                r_out[a, b] = r_p[a, b]
        for j in range(3):
            w_out[j] = 0.0
            dw_out[j] = 0.0
        return
    ea = end_att[i]
    if not blend:
        for j in range(3):
            tmp[j] = r_p[j, 2]
        _tilt_to_thrust_axis(ea, tmp, m1, w333)
        for a in range(3):  # Q = tilt(R_end, b_P) R_end^T
            for b in range(3):
                q[a, b] = m1[a, 0] * ea[b, 0] + m1[a, 1] * ea[b, 1] + m1[a, 2] * ea[b, 2]
        for j in range(3):
            w_out[j] = plan_w[j]
            dw_out[j] = plan_dw[j] + 0.0
    else:
        for j in range(3):
            tmp[j] = ea[j, 2]
            axis[j] = r_p[j, 2]
        _cross(tmp, axis, cr)
        sin = _norm(cr)
        angle = math.atan2(sin, tmp[0] * axis[0] + tmp[1] * axis[1] + tmp[2] * axis[2])
        if sin > 1e-12:
            for j in range(3):
                axis[j] = cr[j] / max(sin, 1e-12)
        else:
            for j in range(3):
                axis[j] = ea[j, 0]
        span = max(duration[i] - min(t_switch[i], t), tab_dt)
        s = min(max((t - t_switch[i]) / span, 0.0), 1.0)
        _axis_angle(axis, s * angle, q)
        rate = angle / span if s < 1.0 else 0.0
        for j in range(3):
            axis[j] = axis[j] * rate  # Q(s)'s rate, a fixed world axis
        _matmul(q, r_ref, m1)
        for j in range(3):  # ... in the target's body axes, (Q R_ref)^T
            tmp[j] = m1[0, j] * axis[0] + m1[1, j] * axis[1] + m1[2, j] * axis[2]
        _cross(plan_w, tmp, cr)
        for j in range(3):
            w_out[j] = plan_w[j] + tmp[j]
            dw_out[j] = plan_dw[j] + -cr[j]
    _matmul(q, r_ref, r_out)


@jitable
def _body_torque(inertia, omega, accel, w3):
    """``equations.body_torque``: J dOmega + Omega x J Omega, into w3[9]."""
    out, tmp, cr = w3[9], w3[10], w3[12]
    if inertia[0, 1] == 0.0 and inertia[0, 2] == 0.0 and inertia[1, 2] == 0.0:
        jx, jy, jz = inertia[0, 0], inertia[1, 1], inertia[2, 2]
        out[0] = jx * accel[0] + (jz - jy) * omega[1] * omega[2]
        out[1] = jy * accel[1] + (jx - jz) * omega[2] * omega[0]
        out[2] = jz * accel[2] + (jy - jx) * omega[0] * omega[1]
    else:
        _matvec(inertia, accel, tmp)
        _matvec(inertia, omega, cr)
        out[0] = tmp[0] + (omega[1] * cr[2] - omega[2] * cr[1])
        out[1] = tmp[1] + (omega[2] * cr[0] - omega[0] * cr[2])
        out[2] = tmp[2] + (omega[0] * cr[1] - omega[1] * cr[0])
    return out


@jitable
def _thrust_attitude(f, yaw, r_ref, mass, out, w3):
    """``staged_tracking.thrust_attitude`` of one flight: thrust axis along f (N) or, where f vanishes,
    the reference's."""
    tmp = w3[10]
    nf = _norm(f)
    if nf > 1e-6 * mass:
        for j in range(3):
            tmp[j] = f[j] / nf  # normalised here and again in the construction, as in numpy
    else:
        for j in range(3):
            tmp[j] = r_ref[j, 2]
    _rotation_from_thrust_axis(tmp, yaw, out, w3[13:15])


@jitable
def _in_target_axes(reexpress, r_d, r_ref, v, out, work):
    """The reference's rate (or its derivative) ``v`` in the target's axes, ``(R_d^T R_ref) v`` with
    ``reexpress_reference_rate``, else ``v`` itself, into ``out``; ``work`` (3, 3)."""
    if reexpress:
        _matmul_tn(r_d, r_ref, work)
        _matvec(work, v, out)
    else:
        for j in range(3):
            out[j] = v[j]


@jitable
def _command(kind, i, k, t, x, v, r, omega, tab_p, tab_v, tab_a, tab_yaw, tab_att, tab_w, tab_dw, tab_thrust,
             duration, end_att, tab_dt, gains, flags, reals, inertia, gravity, normal, point, a_inv, lo, hi, stage,
             t_switch, memory, first, out, w3, w33, w333, w4):
    """One flight's ``command`` of the tracker ``kind`` at reference tick ``k`` (time ``t``) into out (4,),
    from the measured state (x, v, r, omega). ``stage``, ``t_switch`` (N,) and ``memory`` (3, 3):
    integral, previous rate error, filtered derivative of pd-geometric; ``first``: its first tick.
    Equations: ``trackers/se3.py``, ``trackers/pd_geometric.py``."""
    rate_ff, reexpress, perch_ff, blend, torque_first = flags[0], flags[1], flags[2], flags[3], flags[4]
    epsilon, window, boost_max, mass = reals[0], reals[1], reals[2], reals[3]
    f, w_d, dw_d, plan_w, plan_dw = w3[0], w3[1], w3[2], w3[3], w3[4]
    e_r, w_body, e_w, accel = w3[5], w3[6], w3[7], w3[8]
    r_d, rel, r_p, r_ref, m1 = w33[0], w33[1], w33[2], w33[5], w33[6]
    for a in range(3):
        for b in range(3):
            r_ref[a, b] = tab_att[i, k, a, b]
        plan_w[a] = tab_w[i, k, a] if rate_ff else 0.0
    yaw = tab_yaw[i, k]
    kx, kv, kr = gains[0], gains[1], gains[2]
    # the motor-lag leads of StagedReferenceTracker.motor_lag_lead
    lead_a = w3[16]
    lead_t = 0.0
    for j in range(3):
        lead_a[j] = 0.0
    lag = reals[6]
    if lag > 0.0:
        last = min(int(math.floor(duration[i] / tab_dt + 1e-9)), tab_thrust.shape[1] - 1)
        k_lo, k_hi = min(max(k - 1, 0), last), min(k + 1, last)
        if k_hi > k_lo:
            scale = lag / ((k_hi - k_lo) * tab_dt)
            for j in range(3):
                lead_a[j] = scale * (tab_dw[i, k_hi, j] - tab_dw[i, k_lo, j])
            lead_t = scale * (tab_thrust[i, k_hi] - tab_thrust[i, k_lo])

    if kind == SE3:
        kw = gains[3]
        for j in range(3):
            plan_dw[j] = tab_dw[i, k, j] + lead_a[j] if rate_ff else 0.0
            f[j] = (-kx[j] * (x[j] - tab_p[i, k, j]) - kv[j] * (v[j] - tab_v[i, k, j])
                    + mass * (tab_a[i, k, j] - gravity[j]))
        thrust = f[0] * r[0, 2] + f[1] * r[1, 2] + f[2] * r[2, 2] + lead_t
        _thrust_attitude(f, yaw, r_ref, mass, r_d, w3)
        _in_target_axes(reexpress, r_d, r_ref, plan_w, w_d, rel)
        _in_target_axes(reexpress, r_d, r_ref, plan_dw, dw_d, rel)
        if _stage(i, t, x, normal, point, epsilon, window, duration, stage, t_switch):
            _rotation_from_thrust_axis(normal, yaw, r_p, w3[13:15])
            _perch_reference(i, t, r_p, r_ref, plan_w, plan_dw, duration, end_att, tab_dt, perch_ff, blend,
                             t_switch, r_d, w_d, dw_d, w3, w33, w333)
        _matmul_tn(r_d, r, m1)   # R_d^T R
        _matmul_tn(r, r_d, rel)  # R^T R_d
        e_r[0] = 0.5 * (0.5 * ((m1[2, 1] - rel[2, 1]) - (m1[1, 2] - rel[1, 2])))
        e_r[1] = 0.5 * (0.5 * ((m1[0, 2] - rel[0, 2]) - (m1[2, 0] - rel[2, 0])))
        e_r[2] = 0.5 * (0.5 * ((m1[1, 0] - rel[1, 0]) - (m1[0, 1] - rel[0, 1])))
        _matvec(rel, w_d, w_body)
        for j in range(3):
            e_w[j] = omega[j] - w_body[j]
        _matvec(rel, dw_d, accel)
        _cross(omega, w_body, w3[12])
        for j in range(3):
            accel[j] = accel[j] - w3[12][j]
        tau = _body_torque(inertia, omega, accel, w3)
        for j in range(3):
            w3[15][j] = -kr[j] * e_r[j] - kw[j] * e_w[j] + tau[j]
        _motor_thrusts(a_inv, w3[15], thrust, lo, hi, torque_first, boost_max, out, w4)
        return

    # pd-geometric
    kp, ki, kd, limit = gains[3], gains[4], gains[5], gains[6]
    from_plan, projected, accel_ff = flags[5], flags[6], flags[7]
    alpha, h = reals[4], reals[5]
    integral, prev, deriv = memory[0], memory[1], memory[2]
    for j in range(3):
        a_c = kx[j] * (tab_p[i, k, j] - x[j]) + kv[j] * (tab_v[i, k, j] - v[j]) + tab_a[i, k, j] + 0.0
        f[j] = mass * (a_c - gravity[j])
    thrust = _norm(f)
    if from_plan:
        if thrust > 1e-9:
            _tilt_to_thrust_axis(r_ref, f, r_d, w333)
        else:
            for j in range(3):
                w3[10][j] = r_ref[j, 2]
            _tilt_to_thrust_axis(r_ref, w3[10], r_d, w333)
    else:
        _thrust_attitude(f, yaw, r_ref, mass, r_d, w3)
    _in_target_axes(reexpress, r_d, r_ref, plan_w, w_d, rel)
    perch = _stage(i, t, x, normal, point, epsilon, window, duration, stage, t_switch)
    if perch:
        if from_plan:
            _tilt_to_thrust_axis(r_ref, normal, r_p, w333)
        else:
            _rotation_from_thrust_axis(normal, yaw, r_p, w3[13:15])
        for j in range(3):
            plan_dw[j] = tab_dw[i, k, j] + lead_a[j]
        _perch_reference(i, t, r_p, r_ref, plan_w, plan_dw, duration, end_att, tab_dt, perch_ff, blend,
                         t_switch, r_d, w_d, dw_d, w3, w33, w333)
        if projected:  # what the body axis can make of f: none of a pull towards the wall
            thrust = max(f[0] * r[0, 2] + f[1] * r[1, 2] + f[2] * r[2, 2], 0.0)
    _matmul_tn(r_d, r, m1)   # R_c^T R
    _matmul_tn(r, r_d, rel)  # R^T R_c
    e_r[0] = -0.5 * (0.5 * ((m1[2, 1] - rel[2, 1]) - (m1[1, 2] - rel[1, 2])))
    e_r[1] = -0.5 * (0.5 * ((m1[0, 2] - rel[0, 2]) - (m1[2, 0] - rel[2, 0])))
    e_r[2] = -0.5 * (0.5 * ((m1[1, 0] - rel[1, 0]) - (m1[0, 1] - rel[0, 1])))
    for j in range(3):
        w_body[j] = kr[j] * e_r[j] + w_d[j]  # omega_c
    _matvec(rel, w_body, e_w)
    for j in range(3):
        e_w[j] = -omega[j] + e_w[j]
        integral[j] = min(max(integral[j] + h * e_w[j], -limit[j]), limit[j])
        if first:
            prev[j] = e_w[j]
        deriv[j] = deriv[j] + alpha * ((e_w[j] - prev[j]) / h - deriv[j])
        prev[j] = e_w[j]
        accel[j] = kp[j] * e_w[j] + ki[j] * integral[j] + kd[j] * deriv[j]
    if accel_ff:
        if perch:
            if not (perch_ff and t < duration[i]):
                for j in range(3):
                    dw_d[j] = 0.0
        else:
            for j in range(3):
                plan_dw[j] = tab_dw[i, k, j] + lead_a[j]
            _in_target_axes(reexpress, r_d, r_ref, plan_dw, dw_d, m1)
        _matvec(rel, dw_d, w3[12])
        for j in range(3):
            accel[j] = accel[j] + w3[12][j]
    tau = _body_torque(inertia, omega, accel, w3)
    for j in range(3):
        w3[15][j] = tau[j]
    _motor_thrusts(a_inv, w3[15], thrust + lead_t, lo, hi, torque_first, boost_max, out, w4)


# ------------------------------------------------------------------------------------ the loop
@compiled
def fly_staged(kind, x0, end_time, n_steps, ratio, dt, rk4, p_plant, lo, hi, hover_n, delay_steps, thrust_scale,
               ref_tick, noise, noise_rot, has_force, wind, gust, drag,
               tab_p, tab_v, tab_a, tab_yaw, tab_att, tab_w, tab_dw, tab_thrust, duration, end_att, tab_dt, tab_len,
               gains, flags, reals, inertia, gravity, normal, point, floor_z, a_inv, t_lo, t_hi,
               diverge_distance, diverge_rate, record_slot, log_x, log_u, log_stage, log_len,
               outcome, event_step, x_before, x_after, sq_err, n_err):
    """Fly N flights from x0 (N, 22) with the tracker ``kind`` (SE3 or PD_GEOMETRIC, its parameters
    packed as above); see the module docstring.

    Per flight i: ``outcome[i]`` (a code above), ``event_step[i]`` (the plant step k of the event, at
    t = k dt), the states before and after that step ``x_before[i]``, ``x_after[i]`` (22,), and the
    tracking error sums ``sq_err[i]``, ``n_err[i]``. A flight with ``record_slot[i] = j >= 0`` writes its
    trace (t = row * dt, state, applied thrusts, stage) into ``log_x[j]``, ``log_u[j]``, ``log_stage[j]``,
    ``log_len[j]`` rows. ``noise`` (N, ticks, 12) or (0, 0, 12) without sensor noise, ``noise_rot`` the
    attitude noise's rotations; ``gust`` (N, n_steps + 1, 3) or (0, 0, 3)."""
    n = x0.shape[0]
    stage = np.full(n, STAGE_PATH)
    t_switch = np.full(n, np.inf)
    x = np.empty(STATE_SIZE)
    x_new = np.empty(STATE_SIZE)
    scratch = np.empty((5, STATE_SIZE))
    memory = np.empty((3, 3))
    w3 = np.empty((17, 3))
    w33 = np.empty((8, 3, 3))
    w333 = np.empty((3, 3, 3))
    w4 = np.empty((3, 4))
    pos = np.empty(3)
    vel = np.empty(3)
    rot = np.empty((3, 3))
    rot_n = np.empty((3, 3))
    om = np.empty(3)
    command = np.empty(4)
    applied = np.empty(4)
    raw = np.empty(4)
    line = np.empty((max(delay_steps, 1), 4))
    noisy = noise.shape[0] > 0
    gusty = gust.shape[0] > 0
    for i in range(n):
        for j in range(STATE_SIZE):
            x[j] = x0[i, j]
        for j in range(4):
            command[j] = hover_n
        for s in range(delay_steps):
            for j in range(4):
                line[s, j] = hover_n
        for a in range(3):
            for b in range(3):
                memory[a, b] = 0.0
        first = True
        head = 0
        slot = record_slot[i]
        rows = 0
        outcome[i] = RUNNING
        for k in range(n_steps):
            t = k * dt
            if k % ratio == 0:
                tick = k // ratio
                for j in range(3):
                    pos[j] = x[j]
                    vel[j] = x[3 + j]
                    om[j] = x[15 + j]
                for a in range(3):
                    for b in range(3):
                        rot[a, b] = x[6 + 3 * a + b]
                if noisy:
                    for j in range(3):
                        pos[j] += noise[i, tick, j]
                        vel[j] += noise[i, tick, 3 + j]
                        om[j] += noise[i, tick, 9 + j]
                    _matmul(rot, noise_rot[i, tick], rot_n)
                    for a in range(3):
                        for b in range(3):
                            rot[a, b] = rot_n[a, b]
                kt = int(min(max(round(t / tab_dt), 0), tab_len - 1))
                _command(kind, i, kt, t, pos, vel, rot, om, tab_p, tab_v, tab_a, tab_yaw, tab_att, tab_w, tab_dw,
                         tab_thrust, duration, end_att, tab_dt, gains, flags, reals, inertia, gravity, normal, point,
                         a_inv, t_lo, t_hi, stage, t_switch, memory, first, raw, w3, w33, w333, w4)
                first = False
                for j in range(4):
                    command[j] = min(max(raw[j], lo), hi)
                e0 = x[0] - ref_tick[i, tick, 0]
                e1 = x[1] - ref_tick[i, tick, 1]
                e2 = x[2] - ref_tick[i, tick, 2]
                err = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
                sq_err[i] += err ** 2
                n_err[i] += 1
            if delay_steps > 0:
                for j in range(4):
                    applied[j] = line[head, j]
                    line[head, j] = command[j]
                head = (head + 1) % delay_steps
            else:
                for j in range(4):
                    applied[j] = command[j]
            if thrust_scale != 1.0:
                for j in range(4):
                    applied[j] = applied[j] * thrust_scale
            if slot >= 0:
                for j in range(STATE_SIZE):
                    log_x[slot, rows, j] = x[j]
                for j in range(4):
                    log_u[slot, rows, j] = applied[j]
                log_stage[slot, rows] = stage[i]
                rows += 1
            f0, f1, f2 = 0.0, 0.0, 0.0  # no aerodynamics: a zero force (x + 0 is x: the step is the free one)
            if has_force:
                f0, f1, f2 = wind[0], wind[1], wind[2]
                if gusty:
                    f0, f1, f2 = f0 + gust[i, k, 0], f1 + gust[i, k, 1], f2 + gust[i, k, 2]
                f0, f1, f2 = drag * (f0 - x[3]), drag * (f1 - x[4]), drag * (f2 - x[5])
            numba_backend.step_one(x, applied, dt, rk4, p_plant, (f0, f1, f2), x_new, scratch)
            finite = True
            for j in range(STATE_SIZE):
                if not math.isfinite(x_new[j]):
                    finite = False
            d_old = (x[0] - point[0]) * normal[0] + (x[1] - point[1]) * normal[1] + (x[2] - point[2]) * normal[2]
            d_new = ((x_new[0] - point[0]) * normal[0] + (x_new[1] - point[1]) * normal[1]
                     + (x_new[2] - point[2]) * normal[2])
            code = RUNNING
            if finite and d_old > 0.0 and d_new <= 0.0:
                code = CONTACT
            elif finite and x_new[2] <= floor_z:
                code = FLOOR
            else:
                far = math.sqrt((x_new[0] - point[0]) ** 2 + (x_new[1] - point[1]) ** 2
                                + (x_new[2] - point[2]) ** 2) > diverge_distance
                if not finite or far:
                    code = DIVERGED
                elif math.sqrt(x_new[15] ** 2 + x_new[16] ** 2 + x_new[17] ** 2) > diverge_rate:
                    code = SPIN
                elif t + dt >= end_time[i] - 1e-12:
                    code = TIMEOUT
            if code != RUNNING:
                outcome[i] = code
                event_step[i] = k
                for j in range(STATE_SIZE):
                    x_before[i, j] = x[j]
                    x_after[i, j] = x_new[j]
                if slot >= 0:
                    for j in range(STATE_SIZE):
                        log_x[slot, rows, j] = x_new[j] if finite else x[j]
                    for j in range(4):
                        log_u[slot, rows, j] = applied[j]
                    log_stage[slot, rows] = stage[i]
                    rows += 1
                break
            for j in range(STATE_SIZE):
                x[j] = x_new[j]
        if slot >= 0:
            log_len[slot] = rows


# ------------------------------------------------------------------------------------ from fly()
def flies(tracker_class) -> bool:
    """Whether flights of this tracker class can run compiled (``se3`` and ``pd-geometric`` themselves)."""
    from perchbench.trackers.pd_geometric import PDGeometricTracker
    from perchbench.trackers.se3 import SE3Tracker

    return tracker_class in (SE3Tracker, PDGeometricTracker)


def is_compiled() -> bool:
    """True when :func:`fly_staged` has machine code cached on disk (loading it takes a fraction of a
    second; compiling it ~25 s)."""
    from perchbench.model.compile import is_cached

    return is_cached(fly_staged)


TRACE_BYTES_MAX = 512 * 2 ** 20
"""The most memory the traces of a batch's recorded flights may take in the compiled loop, which holds
room for every plant step of the horizon up front (the numpy loop grows them as the flights go)."""


def supports(tracker, replanner, n_recorded: int = 0, n_steps: int = 0) -> bool:
    """Whether :func:`fly_batch` flies this batch exactly as the numpy loop would: the ``se3`` or
    ``pd-geometric`` tracker itself (not a subclass, which may change ``command``), no replanning, and
    the traces of the ``n_recorded`` flights over ``n_steps`` plant steps within :data:`TRACE_BYTES_MAX`."""
    trace_bytes = n_recorded * (n_steps + 1) * (STATE_SIZE + 4 + 1) * 8
    return replanner is None and flies(type(tracker)) and trace_bytes <= TRACE_BYTES_MAX


def _parameters(tracker) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """(kind, gains (8, 3), flags (9,), reals (7,)) of a supported tracker (the packing above)."""
    from perchbench.trackers.se3 import SE3Tracker

    c = tracker.config
    gains = np.zeros((8, 3))
    flags = np.zeros(9, dtype=np.bool_)
    flags[:5] = (tracker.use_rate_feedforward, tracker.reexpress, bool(c["perch_rate_feedforward"]),
                 c["perch_turn"] == "blend", c["saturation_priority"] == "torque")
    reals = np.zeros(7)
    reals[:4] = (float(c["epsilon_m"]), float(c["switch_window_s"]), float(c["thrust_boost_max"]),
                 float(tracker.vehicle.mass_kg))
    reals[6] = tracker.lag_s
    if type(tracker) is SE3Tracker:
        gains[:4] = tracker.k_x, tracker.k_v, tracker.k_R, tracker.k_W
        return SE3, gains, flags, reals
    gains[:7] = (tracker.k_x, tracker.k_v, tracker.k_R, tracker.k_p, tracker.k_i, tracker.k_d,
                 tracker.integrator_limit)
    flags[5:8] = tracker.attitude_from_plan, tracker.project_perch_thrust, tracker.use_accel_feedforward
    reals[4:6] = tracker._alpha, 1.0 / tracker.rate_hz
    return PD_GEOMETRIC, gains, flags, reals


def fly_batch(tracker, plant_vehicle, scenario, target, state, end_time, n_steps: int, ratio: int, dt: float,
              delay_steps: int, disturbance, ref_tick, record: list[int], ref_log: dict, config):
    """The flights of :func:`perchbench.simulation.fly` after its set-up (tracker reset, initial state,
    end times, disturbances, reference positions), flown by :func:`fly_staged`; returns the same
    :class:`~perchbench.simulation.FlightResult` list."""
    from perchbench.problem.contact import interpolate_crossing
    from perchbench.rotations import expm_so3
    from perchbench.simulation import FlightLog, FlightResult

    tab, veh = tracker.table, tracker.vehicle
    n = state.array.shape[0]
    x0 = np.ascontiguousarray(state.array, dtype=float)
    if disturbance.noise is not None:
        noise = np.ascontiguousarray(disturbance.noise)
        noise_rot = np.ascontiguousarray(expm_so3(noise[:, :, 6:9]))
    else:
        noise, noise_rot = np.zeros((0, 0, 12)), np.zeros((0, 0, 3, 3))
    has_force = bool(scenario.has_aerodynamics)
    gust = np.ascontiguousarray(disturbance.gust) if disturbance.gust is not None else np.zeros((0, 0, 3))
    slots = np.full(n, -1, dtype=np.int64)
    for j, i in enumerate(record):
        slots[i] = j
    n_rec = len(record)
    log_x = np.zeros((n_rec, n_steps + 1, STATE_SIZE))
    log_u = np.zeros((n_rec, n_steps + 1, 4))
    log_stage = np.zeros((n_rec, n_steps + 1), dtype=np.int64)
    log_len = np.zeros(n_rec, dtype=np.int64)
    outcome = np.zeros(n, dtype=np.int64)
    event_step = np.zeros(n, dtype=np.int64)
    x_before, x_after = np.zeros((n, STATE_SIZE)), np.zeros((n, STATE_SIZE))
    sq_err, n_err = np.zeros(n), np.zeros(n)
    kind, gains, flags, reals = _parameters(tracker)
    fly_staged(kind, x0, np.asarray(end_time, dtype=float), int(n_steps), int(ratio), float(dt),
               config.integrator == "rk4", plant_vehicle.model_parameters, float(plant_vehicle.thrust_min_n),
               float(plant_vehicle.thrust_max_n), float(plant_vehicle.hover_thrust_n / 4), int(delay_steps),
               float(scenario.thrust_scale), np.ascontiguousarray(ref_tick), noise, noise_rot, has_force,
               np.asarray(scenario.wind_mps, dtype=float), gust, float(scenario.drag_coefficient_nspm),
               tab.position_m, tab.velocity_mps, tab.acceleration_mps2, tab.yaw_rad, tab.attitude,
               tab.body_rate_radps, tab.body_accel_radps2, tab.thrust_n, np.asarray(tab.duration_s, dtype=float),
               tab.end_attitude, float(tab.dt_s), len(tab.t_s), gains, flags, reals,
               np.ascontiguousarray(veh.inertia_kgm2, dtype=float), np.asarray(veh.gravity_vector, dtype=float),
               np.asarray(target.normal, dtype=float), np.asarray(target.point_m, dtype=float),
               float(target.floor_z_m), np.ascontiguousarray(veh.inverse_allocation_matrix, dtype=float),
               float(veh.thrust_min_n), float(veh.thrust_max_n), float(config.diverge_distance_m),
               float(config.diverge_body_rate_radps), slots, log_x, log_u, log_stage, log_len, outcome,
               event_step, x_before, x_after, sq_err, n_err)
    if np.any(outcome == RUNNING):
        raise RuntimeError("compiled flight: a flight neither ended nor timed out")
    rms = np.sqrt(sq_err / np.maximum(n_err, 1))
    results = []
    for i in range(n):
        t = event_step[i] * dt
        if outcome[i] == CONTACT:
            ct = interpolate_crossing(x_before[i], x_after[i], t, dt, target)
            results.append(FlightResult(Outcome.CONTACT.label, ct.time_s, ct.position_m, ct.velocity_mps, ct.rotation,
                                        ct.body_rate_radps, float(rms[i])))
        else:
            xs = x_after[i] if np.all(np.isfinite(x_after[i])) else x_before[i]
            results.append(FlightResult(Outcome(int(outcome[i])).label, t + dt, xs[0:3].copy(), xs[3:6].copy(),
                                        xs[6:15].reshape(3, 3).copy(), xs[15:18].copy(), float(rms[i])))
    for j, i in enumerate(record):
        rows = int(log_len[j])
        times = np.arange(rows) * dt
        times[-1] = event_step[i] * dt + dt  # the final state, logged at the event (t + dt, as fly() does)
        x_log, u_log = log_x[j, :rows].copy(), log_u[j, :rows].copy()
        produced = x_log[:, 18:22] if plant_vehicle.motor_time_constant_s > 0 else u_log
        results[i].log = FlightLog(times, x_log, u_log, ref_log[i][:rows], log_stage[j, :rows].copy(), produced,
                                   np.zeros(rows, dtype=int))
    return results
