"""From a flight's end to a result row: contact error, pitch at contact, speeds, and the reason.

``reason`` is one of ``perched, missed, bad_attitude, too_fast, floor, diverged, spin, timeout, plan_failed``.
A contact is ``perched`` when all three success criteria hold; otherwise the first failed one in the
order contact error (``missed``), attitude (``bad_attitude``), normal speed (``too_fast``).
Defaults (``SuccessCriteria``): contact error <= 5 cm, |pitch - 90| <= 10 deg, normal speed <= 2 m/s;
override with ``--set criteria.KEY=VALUE``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from perchbench.config import merge_config
from perchbench.errors import UserInputError
from perchbench.launches import Target
from perchbench.rotations import attitude_error_deg, pitch_deg
from perchbench.replanning import NO_REPLANS
from perchbench.simulation import FlightResult
from perchbench.task import Outcome, Verdict, judge_contact

REASONS = (tuple(v.label for v in Verdict)
           + tuple(o.label for o in Outcome if o not in (Outcome.RUNNING, Outcome.CONTACT)) + ("plan_failed",))
"""Every ``reason`` a result row may have: a contact's :class:`perchbench.task.Verdict`, how a flight without
contact ended (:class:`perchbench.task.Outcome`), or a plan that failed."""


@dataclass(frozen=True)
class SuccessCriteria:
    """Thresholds a contact must meet to count as perched."""

    contact_error_max_cm: float = 5.0
    pitch_error_max_deg: float = 10.0
    normal_speed_max_mps: float = 2.0

    def __post_init__(self) -> None:
        for key, high in (("contact_error_max_cm", 1e4), ("pitch_error_max_deg", 180.0), ("normal_speed_max_mps", 1e3)):
            value = getattr(self, key)
            if not (isinstance(value, (int, float)) and 0 < value <= high):
                raise UserInputError(f"criteria: '{key}' must be a number in (0, {high:g}], got {value!r:.40}")

    @classmethod
    def from_overrides(cls, overrides: dict | None) -> "SuccessCriteria":
        merged = merge_config(asdict(cls()), overrides, "criteria")
        return cls(**merged)

    def to_dict(self) -> dict:
        return asdict(self)


CONTACT_COLUMNS = ("time_to_contact_s", "contact_y_cm", "contact_z_cm", "contact_error_cm", "pitch_deg",
                   "attitude_error_deg", "normal_speed_mps", "tangential_speed_mps", "body_rate_radps")


def flight_metrics(result: FlightResult, target: Target, criteria: SuccessCriteria) -> dict:
    """Columns ``success, reason`` and the contact columns (None where there was no contact), plus
    ``tracking_rms_cm`` and the replan columns (:meth:`perchbench.replanning.ReplanRecord.columns`)."""
    row = {c: None for c in CONTACT_COLUMNS}
    row["tracking_rms_cm"] = 100.0 * result.tracking_rms_m
    row.update(NO_REPLANS if result.replans is None else result.replans.columns())
    if result.outcome != "contact":
        row.update(success=False, reason=result.outcome)
        return row
    dy, dz = (result.position_m[1:] - target.point_m[1:])
    error_cm = 100.0 * float(np.hypot(dy, dz))
    pitch = float(pitch_deg(result.rotation))
    normal = float(result.velocity_mps[0])
    row.update(
        time_to_contact_s=result.time_s,
        contact_y_cm=100.0 * float(dy),
        contact_z_cm=100.0 * float(dz),
        contact_error_cm=error_cm,
        pitch_deg=pitch,
        attitude_error_deg=float(attitude_error_deg(result.rotation)),
        normal_speed_mps=normal,
        tangential_speed_mps=float(np.hypot(result.velocity_mps[1], result.velocity_mps[2])),
        body_rate_radps=float(np.linalg.norm(result.body_rate_radps)),
    )
    reason = Verdict(judge_contact(error_cm, pitch, normal, criteria.contact_error_max_cm, criteria.pitch_error_max_deg,
                                   criteria.normal_speed_max_mps)).label
    row.update(success=reason == "perched", reason=reason)
    return row


