"""Summary statistics of a results table, per planner x tracker x scenario (the paper's Table I).

Contact statistics (mean and SD of contact y, z in cm and pitch in degrees) are over the perched
flights, as in the paper's table where every flight perched; the success count says how many those
are. SD is the sample standard deviation (ddof = 1). Planning-time median and p95 are over every
launch the planner was called on.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np


def _floats(rows: list[dict], key: str) -> np.ndarray:
    vals = [r.get(key, "") for r in rows]
    return np.array([float(v) for v in vals if v not in ("", None)], dtype=float)


def _is_true(value) -> bool:
    return value is True or str(value) == "True"


@dataclass(frozen=True)
class GroupSummary:
    planner: str
    tracker: str
    scenario: str
    n: int
    perched: int
    reasons: dict
    contact_y_mean_cm: float
    contact_y_sd_cm: float
    contact_z_mean_cm: float
    contact_z_sd_cm: float
    pitch_mean_deg: float
    pitch_sd_deg: float
    contact_error_mean_cm: float
    plan_time_median_ms: float
    plan_time_p95_ms: float
    feasible: int
    tracking_rms_mean_cm: float

    @property
    def label(self) -> str:
        return f"{self.planner} + {self.tracker} / {self.scenario}"


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval (low, high) of a success rate ``successes / n`` (95 % for z = 1.96)::

        (p + z^2 / 2n  -/+  z sqrt(p (1 - p) / n + z^2 / 4n^2)) / (1 + z^2 / n),   p = successes / n

    Unlike the normal approximation it stays inside [0, 1] and is not empty at 0/n or n/n (1000/1000
    gives [0.9962, 1]). ``n = 0`` gives (nan, nan)."""
    if n <= 0:
        return float("nan"), float("nan")
    p = successes / n
    denom = 1 + z * z / n
    centre = p + z * z / (2 * n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return float(max(0.0, (centre - half) / denom)), float(min(1.0, (centre + half) / denom))


def _mean_sd(x: np.ndarray) -> tuple[float, float]:
    if x.size == 0:
        return float("nan"), float("nan")
    return float(np.mean(x)), float(np.std(x, ddof=1)) if x.size > 1 else 0.0


def summarize(rows: list[dict]) -> list[GroupSummary]:
    """One :class:`GroupSummary` per (planner, tracker, scenario), in first-seen order."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["planner"], r["tracker"], r["scenario"]), []).append(r)
    out = []
    for (p, t, s), g in groups.items():
        ok = [r for r in g if _is_true(r["success"])]
        y = _mean_sd(_floats(ok, "contact_y_cm"))
        z = _mean_sd(_floats(ok, "contact_z_cm"))
        pitch = _mean_sd(_floats(ok, "pitch_deg"))
        times = _floats(g, "plan_time_ms")
        err = _floats(ok, "contact_error_cm")
        rms = _floats(g, "tracking_rms_cm")
        out.append(GroupSummary(
            planner=p, tracker=t, scenario=s, n=len(g), perched=len(ok),
            reasons=dict(Counter(r["reason"] for r in g)),
            contact_y_mean_cm=y[0], contact_y_sd_cm=y[1], contact_z_mean_cm=z[0], contact_z_sd_cm=z[1],
            pitch_mean_deg=pitch[0], pitch_sd_deg=pitch[1],
            contact_error_mean_cm=float(np.mean(err)) if err.size else float("nan"),
            plan_time_median_ms=float(np.median(times)) if times.size else float("nan"),
            plan_time_p95_ms=float(np.percentile(times, 95)) if times.size else float("nan"),
            feasible=sum(1 for r in g if _is_true(r.get("feasible"))),
            tracking_rms_mean_cm=float(np.mean(rms)) if rms.size else float("nan"),
        ))
    return out


def _fmt(x: float, digits: int = 2) -> str:
    return "-" if x != x else f"{x:.{digits}f}"


def summary_table(summaries: list[GroupSummary]) -> list[list[str]]:
    """Header + one row per group: the comparison table (terminal and Markdown)."""
    header = ["planner", "tracker", "scenario", "perched", "y mean ± SD (cm)", "z mean ± SD (cm)",
              "pitch mean ± SD (deg)", "plan median / p95 (ms)", "feasible", "failures"]
    rows = [header]
    for s in summaries:
        failures = ", ".join(f"{k} {v}" for k, v in sorted(s.reasons.items()) if k != "perched") or "-"
        rows.append([
            s.planner, s.tracker, s.scenario, f"{s.perched}/{s.n}",
            f"{_fmt(s.contact_y_mean_cm)} ± {_fmt(s.contact_y_sd_cm)}",
            f"{_fmt(s.contact_z_mean_cm)} ± {_fmt(s.contact_z_sd_cm)}",
            f"{_fmt(s.pitch_mean_deg)} ± {_fmt(s.pitch_sd_deg)}",
            f"{_fmt(s.plan_time_median_ms, 3)} / {_fmt(s.plan_time_p95_ms, 3)}",
            f"{s.feasible}/{s.n}", failures,
        ])
    return rows


def format_text_table(rows: list[list[str]]) -> str:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def format_markdown_table(rows: list[list[str]]) -> str:
    out = ["| " + " | ".join(rows[0]) + " |", "|" + "|".join("---" for _ in rows[0]) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows[1:]]
    return "\n".join(out)
