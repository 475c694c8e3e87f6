"""Summary statistics of a results table, per planner x tracker x scenario (the paper's Table I).

Contact statistics (mean and SD of the contact error along the surface's in-plane axes in cm: world y
and z on the wall, u and v on any other surface; pitch in degrees) are over the perched
flights, as in the paper's table where every flight perched; the success count says how many those
are, with the 95 % Wilson interval of the success rate (``997/1000 [99.1, 99.9] %``). SD is the sample
standard deviation (ddof = 1). Planning-time median and p95 are over every launch the planner was
called on. Computed with pandas from the typed results frame (:func:`perchbench.load`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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
    success_ci_low: float = float("nan")
    success_ci_high: float = float("nan")
    in_plane_axes: tuple[str, str] = ("y", "z")
    """The axes of the ``contact_y``/``contact_z`` statistics: world y, z on the wall, else the surface's u, v."""

    @property
    def label(self) -> str:
        return f"{self.planner} + {self.tracker} / {self.scenario}"

    @property
    def perched_text(self) -> str:
        """``perched/n [low, high] %`` with the 95 % Wilson interval of the success rate."""
        return f"{self.perched}/{self.n} {percent_interval(self.success_ci_low, self.success_ci_high)}"


def percent_interval(low: float, high: float) -> str:
    """A rate interval as ``[99.1, 99.9] %`` (one decimal; "-" when undefined)."""
    return "-" if low != low else f"[{100 * low:.1f}, {100 * high:.1f}] %"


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


def summarize(rows) -> list[GroupSummary]:
    """One :class:`GroupSummary` per (planner, tracker, scenario), in first-seen order. ``rows``: a
    results table (the rows of :func:`perchbench.results_schema.read_results`, or the DataFrame of
    :func:`perchbench.load`); computed with a pandas group-by."""
    import pandas as pd

    from perchbench.results_schema import to_frame
    frame = rows if isinstance(rows, pd.DataFrame) else to_frame(list(rows))
    out = []
    for (p, t, s), g in frame.groupby(["planner", "tracker", "scenario"], sort=False):
        ok = g[g["success"]]
        on_wall = bool((g["surface"] == "wall").all())
        axes = ("y", "z") if on_wall else ("u", "v")
        first, second = (f"contact_{a}_cm" for a in axes)
        n, perched = len(g), len(ok)
        low, high = wilson_interval(perched, n)
        out.append(GroupSummary(
            planner=p, tracker=t, scenario=s, n=n, perched=perched,
            reasons={k: int(v) for k, v in g["reason"].value_counts(sort=False).items()},
            contact_y_mean_cm=_mean(ok[first]), contact_y_sd_cm=_sd(ok[first]),
            contact_z_mean_cm=_mean(ok[second]), contact_z_sd_cm=_sd(ok[second]), in_plane_axes=axes,
            pitch_mean_deg=_mean(ok["pitch_deg"]), pitch_sd_deg=_sd(ok["pitch_deg"]),
            contact_error_mean_cm=_mean(ok["contact_error_cm"]),
            plan_time_median_ms=float(g["plan_time_ms"].median()) if g["plan_time_ms"].notna().any() else float("nan"),
            plan_time_p95_ms=float(g["plan_time_ms"].quantile(0.95)) if g["plan_time_ms"].notna().any() else float("nan"),
            feasible=int(g["feasible"].fillna(False).sum()),
            tracking_rms_mean_cm=_mean(g["tracking_rms_cm"]),
            success_ci_low=low, success_ci_high=high,
        ))
    return out


def _mean(x) -> float:
    x = x.dropna()
    return float(x.mean()) if len(x) else float("nan")


def _sd(x) -> float:
    """Sample SD (ddof = 1); 0 for one value, NaN for none."""
    x = x.dropna()
    return float(x.std(ddof=1)) if len(x) > 1 else (0.0 if len(x) == 1 else float("nan"))


def _fmt(x: float, digits: int = 2) -> str:
    return "-" if x != x else f"{x:.{digits}f}"


def _mean_sd_text(mean: float, sd: float) -> str:
    return "-" if mean != mean else f"{_fmt(mean)} ± {_fmt(sd)}"


def summary_table(summaries: list[GroupSummary]) -> list[list[str]]:
    """Header + one row per group: the comparison table (terminal and Markdown)."""
    axes = ("y", "z") if all(s.in_plane_axes == ("y", "z") for s in summaries) else ("u", "v")
    header = ["planner", "tracker", "scenario", "perched [95 % CI]", f"{axes[0]} mean ± SD (cm)",
              f"{axes[1]} mean ± SD (cm)", "pitch mean ± SD (deg)", "plan median / p95 (ms)", "feasible", "failures"]
    rows = [header]
    for s in summaries:
        failures = ", ".join(f"{k} {v}" for k, v in sorted(s.reasons.items()) if k != "perched") or "-"
        rows.append([
            s.planner, s.tracker, s.scenario, s.perched_text,
            _mean_sd_text(s.contact_y_mean_cm, s.contact_y_sd_cm),
            _mean_sd_text(s.contact_z_mean_cm, s.contact_z_sd_cm),
            _mean_sd_text(s.pitch_mean_deg, s.pitch_sd_deg),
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
