"""Inverse control allocation with saturation: body torques and collective thrust -> motor thrusts.

The allocation matrix ``A`` of :class:`perchbench.problem.vehicle.Vehicle` maps motor thrusts to the wrench,
``[tau_x, tau_y, tau_z, T] = A [T1..T4]``. Without limits the inverse is ``u = A^-1 [tau; T]``. With
per-motor limits ``[T_min, T_max]`` the wrench is not always reachable, and :func:`motor_thrusts`
gives up the less important parts first, in the order

1. collective thrust (it keeps the vehicle in the air and on the path),
2. roll/pitch torque (it points the thrust),
3. yaw torque (the weakest axis, and the least important for a perch).

Write the inverse as the sum of its parts, with ``a_k`` the k-th column of ``A^-1``::

    u = a_4 T + (a_1 tau_x + a_2 tau_y) + a_3 tau_z = u_T + r + y.

Because ``A``'s last row is ``[1 1 1 1]``, ``[1 1 1 1] A^-1 = e_4^T``: ``u_T = T/4 (1, 1, 1, 1)`` and the
torque parts ``r`` and ``y`` sum to zero over the motors, so scaling them never changes the collective
thrust. The saturation is then

* ``T' = clip(T, 4 T_min, 4 T_max)``, so that ``u_T = T'/4`` is inside the limits;
* ``s_rp = max { s in [0, 1] : T_min <= T'/4 + s r_i <= T_max  for all i }``
  ``= min(1, min_{r_i > 0} (T_max - T'/4) / r_i, min_{r_i < 0} (T_min - T'/4) / r_i)``;
* with ``u' = T'/4 + s_rp r``:
  ``s_y = max { s in [0, 1] : T_min <= u'_i + s y_i <= T_max  for all i }`` (same formula, per motor
  headroom ``T_max - u'_i`` or ``T_min - u'_i``);
* ``u = u' + s_y y``.

Both factors lie in ``[0, 1]`` and are well defined because each stage starts inside the limits. The
result is exact (``u = A^-1 [tau; T]``) whenever that is inside the limits, keeps the collective thrust
``T'`` exactly, and shrinks each torque group along its own direction (the roll/pitch torque keeps its
direction, so the thrust axis still turns the right way).

**Torque first** (``priority = "torque"``). The order of the first two is swapped: the roll/pitch torque
is kept whole and the collective thrust moves to make room for it. Per motor the collective share ``c``
must satisfy ``T_min <= c + r_i <= T_max``, so

* if ``max r - min r > T_max - T_min`` the roll/pitch torque alone does not fit: ``r <- s r`` with
  ``s = (T_max - T_min) / (max r - min r)``, which keeps its direction;
* ``c = clip(c_T, T_min - min r, T_max - max r)`` with ``c_T = clip(T/4, T_min, T_max)`` (an interval
  inside ``[T_min, T_max]``, since the ``r_i`` sum to zero): the share nearest the request that fits
  the whole torque;
* ``c <- min(c, c_T + b (T_max - T_min))``: the share is raised by at most the fraction ``b``
  (``boost_max``) of the motor span, lowered as far as needed;
* ``u' = c + s_rp r`` with ``s_rp`` the largest scale that fits, as in the thrust-first order but from
  the share ``c`` (1 unless the bound on the rise cut ``c``); then yaw as above.

The result is again exact whenever ``A^-1 [tau; T]`` is inside the limits. ``b >= 1`` is PX4's
"airmode" for roll and pitch, ``b = 0`` its mixer without airmode (the thrust is only ever lowered).
A vehicle whose motors saturate at full thrust then keeps turning as asked and gives up lift for it,
instead of keeping its lift and turning slower than asked: a thrust axis that lags a fast rotation
cannot be steered back on the path, while lost lift is made up by the position loop. The bound on the
rise is for low thrust, where the thrust direction a tracker asks for is ill-conditioned (a small
lateral force error turns it far) and an unbounded rise turns noise into bursts of thrust.
"""

from __future__ import annotations

import numpy as np

from perchbench.problem.vehicle import Vehicle

__all__ = ["PRIORITIES", "motor_thrusts", "largest_scale"]

PRIORITIES = ("thrust", "torque")
"""What :func:`motor_thrusts` keeps first when the motors saturate (module docstring)."""


def largest_scale(base: np.ndarray, delta: np.ndarray, lower: float, upper: float) -> np.ndarray:
    """Largest ``s`` in [0, 1] with ``lower <= base + s delta <= upper`` for every motor.

    Args:
        base: (N, 4) motor thrusts inside ``[lower, upper]``.
        delta: (N, 4) increment.
    Returns:
        (N,) scale factors.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        up = np.where(delta > 0, (upper - base) / delta, np.inf)
        down = np.where(delta < 0, (lower - base) / delta, np.inf)
    s = np.minimum(np.min(up, axis=-1), np.min(down, axis=-1))
    return np.clip(s, 0.0, 1.0)


def motor_thrusts(vehicle: Vehicle, torque_nm: np.ndarray, thrust_n: np.ndarray,
                  priority: str = "thrust", boost_max: float = np.inf) -> np.ndarray:
    """Motor thrusts [T1..T4] (N, 4) in N for desired body torques and collective thrusts.

    See the module docstring for the saturation orders: ``priority = "thrust"`` keeps the collective
    thrust, then roll/pitch, then yaw; ``"torque"`` keeps roll/pitch, then the collective thrust, then yaw,
    raising each motor's collective share by at most ``boost_max`` times the motor span (lowering it as
    far as needed).

    Args:
        vehicle: supplies the allocation matrix and the motor limits ``thrust_min_n``, ``thrust_max_n``.
        torque_nm: (N, 3) desired body torques (N m).
        thrust_n: (N,) desired collective thrust (N).
        priority: one of :data:`PRIORITIES`.
        boost_max: with ``"torque"``, the largest rise of the collective share, as a fraction of
            ``T_max - T_min`` (1 or more: no bound, PX4's airmode; 0: the thrust is only ever lowered).
    Returns:
        (N, 4) motor thrusts within the limits; equal to ``A^-1 [tau; T]`` whenever that is feasible.
    """
    if priority not in PRIORITIES:
        raise ValueError(f"allocation priority must be one of {', '.join(PRIORITIES)}, got {priority!r}")
    torque = np.atleast_2d(np.asarray(torque_nm, dtype=float))
    thrust = np.atleast_1d(np.asarray(thrust_n, dtype=float))
    lo, hi = vehicle.thrust_min_n, vehicle.thrust_max_n
    a_inv = vehicle.inverse_allocation_matrix  # (4, 4): columns tau_x, tau_y, tau_z, T
    # einsum, not a BLAS product: each flight's thrusts then do not depend on how many fly in the batch
    roll_pitch = np.einsum("nk,mk->nm", torque[:, :2], a_inv[:, :2])
    yaw = np.einsum("nk,mk->nm", torque[:, 2:3], a_inv[:, 2:3])
    if priority == "thrust":
        collective = np.clip(thrust, 4 * lo, 4 * hi)
        base = np.repeat((collective / 4.0)[:, None], 4, axis=1)
        s_rp = largest_scale(base, roll_pitch, lo, hi)
        u = base + s_rp[:, None] * roll_pitch
    else:
        spread = roll_pitch.max(axis=1) - roll_pitch.min(axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            s_rp = np.where(spread > hi - lo, (hi - lo) / spread, 1.0)
        roll_pitch = s_rp[:, None] * roll_pitch
        requested = np.clip(thrust / 4.0, lo, hi)
        share = np.clip(requested, lo - roll_pitch.min(axis=1), hi - roll_pitch.max(axis=1))
        share = np.minimum(share, requested + boost_max * (hi - lo))
        base = np.repeat(share[:, None], 4, axis=1)
        u = base + largest_scale(base, roll_pitch, lo, hi)[:, None] * roll_pitch
    s_y = largest_scale(u, yaw, lo, hi)
    u = u + s_y[:, None] * yaw
    # guard against round-off at the limits
    return np.clip(u, lo, hi)
