"""The quadrotor's equations of motion (the paper's eq. rotor_dynamic), written once::

    dp/dt     = v
    dv/dt     = (T / m) R e3 + g + f_ext / m
    dR/dt     = R hat(Omega)                         (or dq/dt = 1/2 q (x) (0, Omega) for a quaternion)
    dOmega/dt = J^-1 (tau - Omega x J Omega)
    dT_i/dt   = (u_i - T_i) / tau_m                  (first-order motor lag; T_i = u_i when tau_m = 0)

with ``[tau; T] = A [T_1..T_4]`` (the allocation matrix), ``u`` the commanded motor thrusts and the
inverse (flatness, trackers, feasibility) ``tau = J dOmega/dt + Omega x J Omega``.

**One definition, every backend.** Each function takes and returns plain tuples of *components* and
uses nothing but ``+ - * /`` and Python ``if`` on parameters (never on states). The same source is
therefore

* compiled by numba, the components being floats (:mod:`perchbench.model.numba_backend`);
* evaluated on numpy arrays, one array per component, for a batch (:mod:`perchbench.model.numpy_backend`);
* evaluated on CasADi symbols, giving the optimiser's model (:mod:`perchbench.model.casadi_backend`).

A new model term (drag, a motor model) goes here, in :func:`state_derivative` and the
function it needs; the backends pick it up without edits.

Conventions: ``x`` is the flat state of :data:`perchbench.model.state.STATE_LAYOUT` (22 components: p,
v, R row-major, Omega, motor thrusts), ``u`` the 4 motor commands, ``p`` a
:class:`perchbench.model.parameters.ModelParameters`; matrices are indexed ``m[i, j]`` (numpy arrays in
every backend), vectors ``v[i]``. SI units throughout.
"""

from __future__ import annotations

from perchbench.model.compile import jitable


@jitable
def cross(a, b):
    """a x b of two 3-component vectors."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@jitable
def matvec3(m, v):
    """m v for a 3 x 3 matrix and a 3-component vector."""
    return (m[0, 0] * v[0] + m[0, 1] * v[1] + m[0, 2] * v[2],
            m[1, 0] * v[0] + m[1, 1] * v[1] + m[1, 2] * v[2],
            m[2, 0] * v[0] + m[2, 1] * v[1] + m[2, 2] * v[2])


@jitable
def matvec4(m, v):
    """m v for a 4 x 4 matrix and a 4-component vector."""
    return (m[0, 0] * v[0] + m[0, 1] * v[1] + m[0, 2] * v[2] + m[0, 3] * v[3],
            m[1, 0] * v[0] + m[1, 1] * v[1] + m[1, 2] * v[2] + m[1, 3] * v[3],
            m[2, 0] * v[0] + m[2, 1] * v[1] + m[2, 2] * v[2] + m[2, 3] * v[3],
            m[3, 0] * v[0] + m[3, 1] * v[1] + m[3, 2] * v[2] + m[3, 3] * v[3])


@jitable
def wrench(allocation, thrusts):
    """``[tau_x, tau_y, tau_z, T] = A [T_1..T_4]``: body torques (N m) and collective thrust (N)."""
    return matvec4(allocation, thrusts)


@jitable
def motor_commands(allocation_inverse, wrench_):
    """``[T_1..T_4] = A^-1 [tau; T]``: the motor thrusts (N) that produce a wrench (no limits)."""
    return matvec4(allocation_inverse, wrench_)


@jitable
def gyroscopic_torque(inertia, omega):
    """``Omega x J Omega`` (N m)."""
    return cross(omega, matvec3(inertia, omega))


@jitable
def angular_acceleration(inertia, inertia_inverse, omega, torque):
    """Euler's equation ``dOmega/dt = J^-1 (tau - Omega x J Omega)`` (rad/s^2)."""
    gyro = gyroscopic_torque(inertia, omega)
    return matvec3(inertia_inverse, (torque[0] - gyro[0], torque[1] - gyro[1], torque[2] - gyro[2]))


@jitable
def body_torque(inertia, omega, omega_dot):
    """The inverse of :func:`angular_acceleration`: ``tau = J dOmega/dt + Omega x J Omega`` (N m).

    For a diagonal J (symmetric, so the upper entries decide) the products are written out,
    ``tau_x = J_x dOmega_x + (J_z - J_y) Omega_y Omega_z`` and cyclically: the same equation with a third
    of the operations (it runs on long arrays along whole trajectories)."""
    if inertia[0, 1] == 0.0 and inertia[0, 2] == 0.0 and inertia[1, 2] == 0.0:
        jx, jy, jz = inertia[0, 0], inertia[1, 1], inertia[2, 2]
        return (jx * omega_dot[0] + (jz - jy) * omega[1] * omega[2],
                jy * omega_dot[1] + (jx - jz) * omega[2] * omega[0],
                jz * omega_dot[2] + (jy - jx) * omega[0] * omega[1])
    j_dot = matvec3(inertia, omega_dot)
    gyro = gyroscopic_torque(inertia, omega)
    return (j_dot[0] + gyro[0], j_dot[1] + gyro[1], j_dot[2] + gyro[2])


@jitable
def translational_acceleration(mass, gravity, thrust_axis, collective, external_force=None):
    """``dv/dt = (T / m) b_z + g + f_ext / m`` (m/s^2), ``b_z = R e3`` the thrust axis (world frame)."""
    a = collective / mass
    acc = (thrust_axis[0] * a + gravity[0], thrust_axis[1] * a + gravity[1], thrust_axis[2] * a + gravity[2])
    if external_force is None:
        return acc
    return (acc[0] + external_force[0] / mass, acc[1] + external_force[1] / mass, acc[2] + external_force[2] / mass)


@jitable
def specific_thrust(gravity, acceleration):
    """The inverse of :func:`translational_acceleration` (no external force) per unit mass: the thrust
    vector ``(T / m) b_z = a - g`` (m/s^2) that gives the world acceleration ``a``."""
    return (acceleration[0] - gravity[0], acceleration[1] - gravity[1], acceleration[2] - gravity[2])


@jitable
def thrust_axis_rate(r, omega):
    """``d b_z / dt = R (Omega x e3)`` (the last column of :func:`rotation_rate`), R row-major (9)."""
    return (r[0] * omega[1] - r[1] * omega[0], r[3] * omega[1] - r[4] * omega[0], r[6] * omega[1] - r[7] * omega[0])


@jitable
def jerk(mass, thrust_axis, thrust_axis_rate_, collective, collective_rate):
    """The time derivative of :func:`translational_acceleration` (no external force):
    ``j = (d b_z/dt T + b_z dT/dt) / m`` (m/s^3)."""
    return ((thrust_axis_rate_[0] * collective + thrust_axis[0] * collective_rate) / mass,
            (thrust_axis_rate_[1] * collective + thrust_axis[1] * collective_rate) / mass,
            (thrust_axis_rate_[2] * collective + thrust_axis[2] * collective_rate) / mass)


@jitable
def rotation_rate(r, omega):
    """``dR/dt = R hat(Omega)`` for R row-major (9 components ``R[i, j] = r[3 i + j]``).

    Column k of ``hat(Omega)`` is ``Omega x e_k``, so row i of the product is
    ``(r_i1 w_z - r_i2 w_y, -r_i0 w_z + r_i2 w_x, r_i0 w_y - r_i1 w_x)``."""
    wx, wy, wz = omega[0], omega[1], omega[2]
    return (r[1] * wz - r[2] * wy, -r[0] * wz + r[2] * wx, r[0] * wy - r[1] * wx,
            r[4] * wz - r[5] * wy, -r[3] * wz + r[5] * wx, r[3] * wy - r[4] * wx,
            r[7] * wz - r[8] * wy, -r[6] * wz + r[8] * wx, r[6] * wy - r[7] * wx)


@jitable
def quaternion_rate(q, omega):
    """``dq/dt = 1/2 q (x) (0, Omega)`` for ``q = (w, x, y, z)`` (body rates in the body frame)."""
    w, qx, qy, qz = q[0], q[1], q[2], q[3]
    ox, oy, oz = omega[0], omega[1], omega[2]
    return (0.5 * (-qx * ox - qy * oy - qz * oz), 0.5 * (w * ox + qy * oz - qz * oy),
            0.5 * (w * oy - qx * oz + qz * ox), 0.5 * (w * oz + qx * oy - qy * ox))


@jitable
def rotation_from_quaternion(q):
    """The homogeneous map ``R(q) = R(q / |q|)`` (9 components, row-major): a rotation for every q != 0."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    n = w * w + x * x + y * y + z * z
    return ((w * w + x * x - y * y - z * z) / n, 2 * (x * y - w * z) / n, 2 * (x * z + w * y) / n,
            2 * (x * y + w * z) / n, (w * w - x * x + y * y - z * z) / n, 2 * (y * z - w * x) / n,
            2 * (x * z - w * y) / n, 2 * (y * z + w * x) / n, (w * w - x * x - y * y + z * z) / n)


@jitable
def motor_rate(time_constant, commands, thrusts):
    """First-order motor lag ``dT_i/dt = (u_i - T_i) / tau_m`` (N/s); zero for ideal motors."""
    if time_constant > 0:
        return ((commands[0] - thrusts[0]) / time_constant, (commands[1] - thrusts[1]) / time_constant,
                (commands[2] - thrusts[2]) / time_constant, (commands[3] - thrusts[3]) / time_constant)
    return (0.0 * thrusts[0], 0.0 * thrusts[1], 0.0 * thrusts[2], 0.0 * thrusts[3])


@jitable
def produced_thrusts(time_constant, thrust_states, commands):
    """The thrust the motors produce now: their lagged states, or the commands for ideal motors."""
    if time_constant > 0:
        return thrust_states
    return commands


@jitable(inline=True)
def state_derivative(x, u, p, external_force=None):
    """dx/dt of the flat state (22 components) under motor commands u (4) and an optional world-frame
    force (3, N) held over the step. Returns 22 components in the order of ``STATE_LAYOUT``."""
    thrusts = produced_thrusts(p.motor_time_constant_s, (x[18], x[19], x[20], x[21]), u)
    w = wrench(p.allocation, thrusts)
    omega = (x[15], x[16], x[17])
    acc = translational_acceleration(p.mass_kg, p.gravity_mps2, (x[8], x[11], x[14]), w[3], external_force)
    r_dot = rotation_rate((x[6], x[7], x[8], x[9], x[10], x[11], x[12], x[13], x[14]), omega)
    omega_dot = angular_acceleration(p.inertia_kgm2, p.inertia_inverse, omega, (w[0], w[1], w[2]))
    t_dot = motor_rate(p.motor_time_constant_s, u, (x[18], x[19], x[20], x[21]))
    return (x[3], x[4], x[5]) + acc + r_dot + omega_dot + t_dot
