"""``summary.md``: the paper's Table I per planner x tracker x scenario, success counts, planning
times, and the figures, rebuilt from a results folder alone (``results.csv``, ``config.json``,
``flights/``). Both files are read through :mod:`perchbench.results_schema`: a torn, edited or
wrongly-typed file is refused with its line, not reported."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from perchbench.errors import UserInputError
from perchbench.results_schema import read_config, read_results
from perchbench.reports.figures import make_figures
from perchbench.reports.tables import format_markdown_table, percent_interval, summarize, summary_table

PAPER_TABLE = (
    "| | mean | SD |\n|---|---|---|\n| y | -0.47 cm | 0.2 cm |\n| z | -1.74 cm | 0.21 cm |\n"
    "| pitch | 88.83° | 0.62° |"
)


def _with_unit(x: float, unit: str) -> str:
    """``x`` with two decimals and its unit, or "-" for a statistic of no flights."""
    return "-" if x != x else f"{x:.2f}{unit}"


def build_report(out_dir: str | Path) -> Path:
    """Write ``summary.md`` and the figures into ``out_dir``; returns the summary path."""
    out_dir = Path(out_dir)
    results = out_dir / "results.csv"
    if not results.is_file():
        raise UserInputError(f"not a results folder (no results.csv): {out_dir}")
    rows = read_results(results)
    config = read_config(out_dir / "config.json", required=False)
    point = np.array(config.get("launch_set", {}).get("target", {}).get("point", [0.0, 0.0, 0.0]))
    summaries = summarize(rows)
    criterion = (config.get("criteria") or {}).get("contact_error_max_cm", 5.0)
    figures = make_figures(out_dir, rows, point, float(criterion))

    lines = ["# perchbench summary", ""]
    if config:
        ls = config.get("launch_set", {})
        lines += [
            f"- command: `{config.get('command', '')}`",
            f"- launch set `{ls.get('name', '?')}`, n = {config.get('n')}, seed = {config.get('seed')}; "
            f"vehicle `{config.get('vehicle', {}).get('name', '?')}`",
            f"- success: contact error ≤ {config['criteria']['contact_error_max_cm']} cm, "
            f"|pitch − 90| ≤ {config['criteria']['pitch_error_max_deg']}°, normal speed ≤ "
            f"{config['criteria']['normal_speed_max_mps']} m/s" if "criteria" in config else "",
        ]
        retime = config.get("retime") or {"method": "none"}
        if retime.get("method", "none") != "none":
            params = ", ".join(f"{k} {v}" for k, v in (retime.get("config") or {}).items())
            lines.append(f"- plans retimed: `{retime['method']}` for vehicle "
                         f"`{config.get('vehicle', {}).get('name', '?')}` ({params}); docs/retime.md")
            for planner in dict.fromkeys(r["planner"] for r in rows):
                times = np.array([float(r["retime_ms"]) for r in rows
                                  if r["planner"] == planner and r.get("retime_ms") not in ("", None)])
                if times.size:
                    lines.append(f"- retime time, {planner}: median {np.median(times):.2f} ms, "
                                 f"p95 {np.percentile(times, 95):.2f} ms (not in the planning time)")
        timing = config.get("timing") or {}
        if timing:
            load = f"{timing.get('load_average_1min')}" + (f" → {timing['load_average_1min_end']}"
                                                            if timing.get("load_average_1min_end") is not None else "")
            lines.append(f"- timing: {timing.get('workers')} worker(s) × {timing.get('threads_per_worker')} thread(s) on "
                         f"{timing.get('cpu_count')} × {timing.get('cpu_model')}; load average (1 min) {load}; "
                         "planning times are wall time (`plan_time_ms`), CPU time in `plan_cpu_ms`")
        builds = {k: v.get("build_time_ms") for k, v in config.get("planners", {}).items()}
        if builds:
            lines.append("- planner build (one-off set-up) time: " + ", ".join(
                f"{k} {v:.1f} ms" if isinstance(v, (int, float)) else f"{k} -" for k, v in builds.items()))
        lines.append("")
    lines += ["## Results", "", format_markdown_table(summary_table(summaries)), "",
              "Contact means and SDs are over the perched flights; planning times over every launch.", ""]
    lines += ["## Table I per combination (the paper's format)", ""]
    for s in summaries:
        lines += [
            f"### {s.label}", "",
            f"{s.perched} of {s.n} perched (95 % Wilson interval of the success rate "
            f"{percent_interval(s.success_ci_low, s.success_ci_high)}).", "",
            "| | mean | SD |", "|---|---|---|",
            f"| {s.in_plane_axes[0]}-axis | {_with_unit(s.contact_y_mean_cm, ' cm')} | {_with_unit(s.contact_y_sd_cm, ' cm')} |",
            f"| {s.in_plane_axes[1]}-axis | {_with_unit(s.contact_z_mean_cm, ' cm')} | {_with_unit(s.contact_z_sd_cm, ' cm')} |",
            f"| pitch angle | {_with_unit(s.pitch_mean_deg, '°')} | {_with_unit(s.pitch_sd_deg, '°')} |", "",
        ]
    lines += ["The paper (RL planner + PD/geometric tracker, 50 launches, all perched):", "", PAPER_TABLE, ""]
    lines += ["## Figures", ""]
    for f in figures:
        lines += [f"![{f.stem}]({f.name})", ""]
    if "sweep" in config:
        from perchbench.reports.sweep import build_sweep_report
        sweep_md = build_sweep_report(out_dir, rows, config["sweep"])
        lines[2:2] = [f"- robustness sweep: [{sweep_md.name}]({sweep_md.name}) (success and contact error "
                      f"against the swept parameters, first)"]
    path = out_dir / "summary.md"
    path.write_text("\n".join(line for line in lines if line is not None) + "\n", encoding="utf-8")
    return path
