"""From a flight's end to a result row: contact error, pitch at contact, speeds, and the reason.

``reason`` is one of ``perched, missed, bad_attitude, too_fast, floor, diverged, spin, timeout, plan_failed``.
A contact is ``perched`` when every success criterion holds; otherwise the first failed one in the
order contact error (``missed``), attitude (``bad_attitude``), speeds and body rate (``too_fast``).
Defaults (``SuccessCriteria``): contact error <= 5 cm, |pitch - 90| <= 10 deg, normal speed <= 2 m/s;
the optional ones (attitude error, normal speed floor, tangential speed, body rate) are off; override
with ``--set criteria.KEY=VALUE``.

Everything is measured in the surface's frame (:mod:`perchbench.problem.surface`; n the outward normal,
u and v the in-plane axes, ``b`` the thrust axis at contact):

* ``contact_u_cm, contact_v_cm``: ``(u, v) . (p_c - p*)``; ``contact_error_cm`` their norm (a contact
  outside the surface's plate is ``missed`` whatever its error);
* ``pitch_deg = atan2(b . n, b . v)``: 90 when the thrust axis is on the normal, the wall's pitch
  ``atan2(-b_x, b_z)`` on the wall; ``attitude_error_deg``: the angle between b and n;
* ``normal_speed_mps = -n . v_c`` (towards the surface), ``tangential_speed_mps = |(u, v) . v_c|``;
* ``contact_y_cm, contact_z_cm``: the world y and z of ``p_c - p*`` (on the wall: u and v).

On a moving surface every quantity is relative to the surface at the contact time ``t_c``: ``p*`` is the
perch point ``s(t_c)``, ``(n, u, v)`` its frame then, and the speeds the criteria judge are those of the
velocity relative to the surface, ``v_c - s'(t_c)``: ``rel_normal_speed_mps``, ``rel_tangential_speed_mps``
(``normal_speed_mps`` and ``tangential_speed_mps`` stay the world velocity's, along the same axes);
``surface_speed_mps = |s'(t_c)|``. On a static surface the relative speeds are the world ones and the
surface speed is 0.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from perchbench.config import merge_config
from perchbench.errors import UserInputError
from perchbench.problem.launches import Target
from perchbench.replanning import NO_REPLANS
from perchbench.simulation import FlightResult
from perchbench.problem.task import Outcome, Verdict, judge_contact

TRACKER_COLUMNS = ("mpc_ms_median", "mpc_ms_max", "mpc_overruns")
"""Columns a tracker measures itself (:meth:`perchbench.tracking.Tracker.flight_columns`): ``nmpc``'s solve
times (ms) and its solves slower than the control period; empty for the other trackers."""

REASONS = (tuple(v.label for v in Verdict)
           + tuple(o.label for o in Outcome if o not in (Outcome.RUNNING, Outcome.CONTACT)) + ("plan_failed",))
"""Every ``reason`` a result row may have: a contact's :class:`perchbench.problem.task.Verdict`, how a flight without
contact ended (:class:`perchbench.problem.task.Outcome`), or a plan that failed."""


@dataclass(frozen=True)
class SuccessCriteria:
    """Thresholds a contact must meet to count as perched. The last four are off at their defaults
    (``attitude_error_max_deg = 180``, ``normal_speed_min_mps = 0``, ``tangential_speed_max_mps = 1000``,
    ``body_rate_max_radps = 10000``: no flight reaches them)."""

    contact_error_max_cm: float = 5.0
    pitch_error_max_deg: float = 10.0
    normal_speed_max_mps: float = 2.0
    attitude_error_max_deg: float = 180.0
    normal_speed_min_mps: float = 0.0
    tangential_speed_max_mps: float = 1e3
    body_rate_max_radps: float = 1e4

    def __post_init__(self) -> None:
        for key, high in (("contact_error_max_cm", 1e4), ("pitch_error_max_deg", 180.0), ("normal_speed_max_mps", 1e3),
                          ("attitude_error_max_deg", 180.0), ("tangential_speed_max_mps", 1e3),
                          ("body_rate_max_radps", 1e4)):
            value = getattr(self, key)
            if not (isinstance(value, (int, float)) and not isinstance(value, bool) and 0 < value <= high):
                raise UserInputError(f"criteria: '{key}' must be a number in (0, {high:g}], got {value!r:.40}")
        value = self.normal_speed_min_mps
        if not (isinstance(value, (int, float)) and not isinstance(value, bool) and 0 <= value < self.normal_speed_max_mps):
            raise UserInputError(f"criteria: 'normal_speed_min_mps' must be a number in [0, normal_speed_max_mps = "
                                 f"{self.normal_speed_max_mps:g}), got {value!r:.40}")

    @classmethod
    def from_overrides(cls, overrides: dict | None) -> "SuccessCriteria":
        merged = merge_config(asdict(cls()), overrides, "criteria")
        return cls(**merged)

    def to_dict(self) -> dict:
        return asdict(self)


CONTACT_COLUMNS = ("time_to_contact_s", "contact_y_cm", "contact_z_cm", "contact_error_cm", "pitch_deg",
                   "attitude_error_deg", "normal_speed_mps", "tangential_speed_mps", "body_rate_radps",
                   "contact_u_cm", "contact_v_cm", "rel_normal_speed_mps", "rel_tangential_speed_mps",
                   "surface_speed_mps")


def flight_metrics(result: FlightResult, target: Target, criteria: SuccessCriteria) -> dict:
    """Columns ``success, reason`` and the contact columns (None where there was no contact), plus
    ``tracking_rms_cm`` and the replan columns (:meth:`perchbench.replanning.ReplanRecord.columns`)."""
    row = {c: None for c in CONTACT_COLUMNS}
    row["tracking_rms_cm"] = 100.0 * result.tracking_rms_m
    row.update(NO_REPLANS if result.replans is None else result.replans.columns())
    row.update(dict.fromkeys(TRACKER_COLUMNS), **{k: v for k, v in (result.tracker_columns or {}).items()
                                                  if k in TRACKER_COLUMNS})
    if result.outcome != "contact":
        row.update(success=False, reason=result.outcome)
        return row
    surface = target.surface
    pose = result.surface
    if pose is None:
        n, u, v, point, surface_velocity = surface.normal, surface.tangent_u, surface.tangent_v, target.point_m, None
    else:
        frame = pose.frame[0]
        n, u, v, point, surface_velocity = 0.0 - frame[:, 0], frame[:, 1], frame[:, 2], pose.point_m[0], pose.velocity_mps[0]
    offset = result.position_m - point
    du, dv = _dot(u, offset), _dot(v, offset)
    error_cm = 100.0 * float(np.hypot(du, dv))
    b = np.asarray(result.rotation)[:, 2]
    pitch = float(np.degrees(np.arctan2(np.float64(_dot(n, b)), np.float64(_dot(v, b)))))
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    normal = -_dot(n, result.velocity_mps)
    tangential = float(np.hypot(_dot(u, result.velocity_mps), _dot(v, result.velocity_mps)))
    if surface_velocity is None:
        rel_normal, rel_tangential, surface_speed = normal, tangential, 0.0
    else:
        rel = np.asarray(result.velocity_mps, dtype=float) - surface_velocity
        rel_normal, rel_tangential = -_dot(n, rel), float(np.hypot(_dot(u, rel), _dot(v, rel)))
        surface_speed = float(np.linalg.norm(surface_velocity))
    rate = float(np.linalg.norm(result.body_rate_radps))
    attitude = float(np.degrees(np.arccos(np.clip(np.float64(_dot(n, b)), -1.0, 1.0))))
    row.update(
        time_to_contact_s=result.time_s,
        contact_y_cm=100.0 * float(offset[1]),
        contact_z_cm=100.0 * float(offset[2]),
        contact_error_cm=error_cm,
        pitch_deg=pitch,
        attitude_error_deg=attitude,
        normal_speed_mps=normal,
        tangential_speed_mps=tangential,
        body_rate_radps=rate,
        contact_u_cm=100.0 * du,
        contact_v_cm=100.0 * dv,
        rel_normal_speed_mps=rel_normal,
        rel_tangential_speed_mps=rel_tangential,
        surface_speed_mps=surface_speed,
    )
    on_plate = surface.plate_size_m is None or (2 * abs(du) <= surface.plate_size_m[0]
                                                and 2 * abs(dv) <= surface.plate_size_m[1])
    error_judged = error_cm if on_plate else math.inf
    reason = Verdict(judge_contact(error_judged, pitch, rel_normal, criteria.contact_error_max_cm,
                                   criteria.pitch_error_max_deg, criteria.normal_speed_max_mps)).label
    if reason == "perched" and attitude > criteria.attitude_error_max_deg:
        reason = Verdict.BAD_ATTITUDE.label
    if reason == "perched" and (rel_normal < criteria.normal_speed_min_mps or rel_tangential > criteria.tangential_speed_max_mps
                                or rate > criteria.body_rate_max_radps):
        reason = Verdict.TOO_FAST.label
    row.update(success=reason == "perched", reason=reason)
    return row


def _dot(a: np.ndarray, b: np.ndarray) -> float:
    """``a . b`` of two (3,) vectors, summed in axis order (on the wall's frame, each component exactly)."""
    return float(a[0] * b[0] + a[1] * b[1] + a[2] * b[2])


