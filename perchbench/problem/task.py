"""The perching task, written once: what a flight's end is called, when a contact counts as perched,
where the wall is crossed, what the policy observes and where an episode leaves its box.

The simulation (:mod:`perchbench.simulation`), the metrics (:mod:`perchbench.metrics`), the RL
environment and the compiled rollout and transition kernels (:mod:`perchbench.kernels`) all use these
definitions; the functions marked ``jitable`` run both from Python (floats or numpy arrays) and inside
compiled kernels.
"""

from __future__ import annotations

import math
from enum import IntEnum
from typing import NamedTuple

import numpy as np

from perchbench.model.compile import jitable


class Outcome(IntEnum):
    """How a flight, a rollout or a training episode ends (the code kernels return)."""

    RUNNING = 0
    CONTACT = 1
    """The centre of mass crossed the wall plane."""
    FLOOR = 2
    """``z <= floor_z`` before any contact."""
    DIVERGED = 3
    """A non-finite state or out of the bounds (box or distance)."""
    SPIN = 4
    """Body rate above the bound."""
    TIMEOUT = 5
    """No contact within the time allowed."""

    @property
    def label(self) -> str:
        """The name written in results and logs (``"contact"``, ``"floor"``, ...)."""
        return self.name.lower()


class Verdict(IntEnum):
    """The judgement of a contact by :func:`judge_contact`, in the order the rules are tried."""

    PERCHED = 0
    MISSED = 1
    BAD_ATTITUDE = 2
    TOO_FAST = 3

    @property
    def label(self) -> str:
        return self.name.lower()


class Bounds(NamedTuple):
    """Where an episode or a rollout is cut short (SI, world frame; the box is around the perch point).

    Attributes:
        floor_z_m: the floor height.
        x_min_m: the box's far side (x below it: :attr:`Outcome.DIVERGED`).
        yz_half_width_m: the box's half width in y and z about the perch point.
        body_rate_max_radps: above it, :attr:`Outcome.SPIN`.
    """

    floor_z_m: float
    x_min_m: float
    yz_half_width_m: float
    body_rate_max_radps: float


TRAINING_BOUNDS = Bounds(floor_z_m=-1.5, x_min_m=-3.0, yz_half_width_m=1.6, body_rate_max_radps=30.0)
"""The bounds a training episode (and so the ``rl`` planner's rollout) is cut short at, by default; a
policy file records the ones it was trained with."""


# ---------------------------------------------------------------------------------- observation
OBS_SIZE = 18
POS_SCALE_M = 1.0
VEL_SCALE_MPS = 2.0
RATE_SCALE_RADPS = 10.0
"""The policy observes ``[(p - aim) / 1 m, v / 2 m/s, R row-major, Omega / 10 rad/s]`` (18 numbers)."""
CONDITION_SIZE = 3
"""A surface-conditioned policy observes 3 numbers more: world up in the surface's frame,
``R_S^T e_z = (-cos i, 0, sin i)`` for incline i (:attr:`perchbench.problem.surface.Surface.up_in_frame`).
It flies in the surface's frame, where every surface is the wall and only gravity, ``-g R_S^T e_z``, turns
with the incline."""


@jitable
def observe_one(x, aim, out):
    """The observation (18,) of one flat state x (22,) aiming at ``aim`` (3,), into ``out``."""
    for i in range(3):
        out[i] = (x[i] - aim[i]) / POS_SCALE_M
        out[3 + i] = x[3 + i] / VEL_SCALE_MPS
        out[15 + i] = x[15 + i] / RATE_SCALE_RADPS
    for i in range(9):
        out[6 + i] = x[6 + i]


def observation(x: np.ndarray, aim: np.ndarray) -> np.ndarray:
    """Observations (N, 18) of flat states x (N, 22) aiming at ``aim`` (3,) or (N, 3)."""
    x = np.asarray(x, dtype=float)
    return np.concatenate([(x[:, 0:3] - aim) / POS_SCALE_M, x[:, 3:6] / VEL_SCALE_MPS, x[:, 6:15],
                           x[:, 15:18] / RATE_SCALE_RADPS], axis=1)


@jitable
def thrust_from_action(z, thrust_min, thrust_max):
    """The policy's motor thrust from its pre-squash action: ``T_min + (tanh z + 1) / 2 (T_max - T_min)``
    (element-wise for arrays)."""
    return thrust_min + 0.5 * (np.tanh(z) + 1.0) * (thrust_max - thrust_min)


# ---------------------------------------------------------------------------------- the surface
@jitable
def crosses_surface(d_before, d_after):
    """Whether a step crosses the surface plane, from its signed distances ``n . (p - p*)`` before and
    after (from in front, ``d > 0``, to on or behind it); element-wise for arrays. On the wall
    (``d = x* - x``) this is :func:`crosses_wall`."""
    return (d_before > 0.0) & (d_after <= 0.0)


@jitable
def surface_crossing_fraction(d_before, d_after):
    """The fraction s in [0, 1] of a step at which the signed distance reaches 0 on the straight line."""
    s = d_before / max(d_before - d_after, 1e-300)
    return min(max(s, 0.0), 1.0)


@jitable
def crosses_wall(x_before, x_after, wall_x):
    """Whether the step from x_before to x_after crosses the wall plane ``x = wall_x`` (from in front);
    element-wise for arrays."""
    return (x_before < wall_x) & (x_after >= wall_x)


@jitable
def crossing_fraction(x_before, x_after, wall_x):
    """The fraction s in [0, 1] of a step at which x reaches ``wall_x`` on the straight line between."""
    s = (wall_x - x_before) / max(x_after - x_before, 1e-300)
    return min(max(s, 0.0), 1.0)


@jitable
def interpolate_state(x_before, x_after, s, out):
    """``out = x_before + s (x_after - x_before)`` (22,), the linear contact state (R not projected)."""
    for i in range(x_before.shape[0]):
        out[i] = x_before[i] + s * (x_after[i] - x_before[i])


# ---------------------------------------------------------------------------------- success
@jitable
def pitch_deg_of(thrust_axis_x, thrust_axis_z):
    """Pitch (deg) of a thrust axis b_z = R e3 from its world x and z components: 90 deg = facing the wall."""
    return math.degrees(math.atan2(-thrust_axis_x, thrust_axis_z))


@jitable
def thrust_axis_error_rad(bx, by, bz):
    """Angle (rad) between the thrust axis (bx, by, bz) and -x, the perched thrust axis."""
    n = math.sqrt(bx * bx + by * by + bz * bz)
    return math.acos(min(max(-bx / n, -1.0 + 1e-7), 1.0 - 1e-7))


@jitable
def judge_contact(error, pitch_deg, normal_speed_mps, error_max, pitch_error_max_deg, normal_speed_max_mps):
    """The :class:`Verdict` code of a contact: missed (contact error above the bound), bad attitude (pitch
    farther from 90 deg than the bound), too fast (normal speed above the bound), else perched; the
    bounds are those of :class:`perchbench.metrics.SuccessCriteria` (the error in the unit of its bound)."""
    if error > error_max:
        return 1
    if abs(pitch_deg - 90.0) > pitch_error_max_deg:
        return 2
    if normal_speed_mps > normal_speed_max_mps:
        return 3
    return 0


# ---------------------------------------------------------------------------------- bounds
@jitable
def classify_step(x, perch, bounds, crossed):
    """The :class:`Outcome` code after a step that ended in flat state x (22,): contact when the step
    crossed the wall, else floor, diverged (non-finite or out of the box), spin, or running."""
    return classify_step_up(x, perch, bounds, crossed, 0.0, 0.0, 1.0)


@jitable
def classify_step_up(x, perch, bounds, crossed, up_x, up_y, up_z):
    """:func:`classify_step` in a frame whose world up is ``(up_x, up_y, up_z)`` (a surface's frame,
    :data:`CONDITION_SIZE`): the floor is ``up . p <= bounds.floor_z_m`` (its height along up; with up
    = e_z, ``z <= floor_z`` exactly); the box is that frame's."""
    if crossed:
        return 1
    for i in range(x.shape[0]):
        if not math.isfinite(x[i]):
            return 3
    if up_x * x[0] + up_y * x[1] + up_z * x[2] <= bounds.floor_z_m:
        return 2
    if x[0] < bounds.x_min_m or abs(x[1] - perch[1]) > bounds.yz_half_width_m or abs(x[2] - perch[2]) > bounds.yz_half_width_m:
        return 3
    if math.sqrt(x[15] * x[15] + x[16] * x[16] + x[17] * x[17]) > bounds.body_rate_max_radps:
        return 4
    return 0
