"""Sweep report: success rate and contact error against each swept parameter, one curve per
planner x tracker (PNG), and the table behind them (``sweep.csv``, ``sweep.md``).

With several parameters (a grid), each figure shows one parameter on the x axis with the others at
the first value of their range. Curves of the hybrid (a planner + a feedback tracker) and of the
direct policy (``policy`` tracker) are drawn first, so the first figure is the comparison the paper
argues from when both are in the run.
"""

from __future__ import annotations

import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from perchbench.reports.tables import format_markdown_table, percent_interval, summarize  # noqa: E402

SWEEP_COLUMNS = ("planner", "tracker", "point", "n", "perched", "success_rate", "success_ci_low", "success_ci_high",
                 "contact_error_mean_cm",
                 "contact_z_mean_cm", "pitch_mean_deg", "pitch_sd_deg", "time_to_contact_mean_s", "attitude_error_mean_deg")


def sweep_table(rows: list[dict], sweep: dict) -> list[dict]:
    """One row per (planner, tracker, grid point) with the swept values as extra columns."""
    by_scenario = {p["scenario"]: p["values"] for p in sweep["points"]}
    contact_times: dict[tuple, list[float]] = {}
    attitude_errors: dict[tuple, list[float]] = {}
    for r in rows:
        key = (r["planner"], r["tracker"], r["scenario"])
        if r.get("time_to_contact_s") not in ("", None):
            contact_times.setdefault(key, []).append(float(r["time_to_contact_s"]))
        if str(r.get("success")) == "True" and r.get("attitude_error_deg") not in ("", None):
            attitude_errors.setdefault(key, []).append(float(r["attitude_error_deg"]))
    out = []
    for s in summarize(rows):
        if s.scenario not in by_scenario:
            continue
        out.append({
            "planner": s.planner, "tracker": s.tracker, "point": s.scenario, **by_scenario[s.scenario],
            "n": s.n, "perched": s.perched, "success_rate": s.perched / s.n,
            "success_ci_low": s.success_ci_low, "success_ci_high": s.success_ci_high,
            "contact_error_mean_cm": s.contact_error_mean_cm, "contact_z_mean_cm": s.contact_z_mean_cm,
            "pitch_mean_deg": s.pitch_mean_deg, "pitch_sd_deg": s.pitch_sd_deg,
            "time_to_contact_mean_s": _mean(contact_times.get((s.planner, s.tracker, s.scenario), [])),
            "attitude_error_mean_deg": _mean(attitude_errors.get((s.planner, s.tracker, s.scenario), [])),
            "second_axis": s.in_plane_axes[1],
        })
    return out


def _pair_order(pairs: list[tuple[str, str]]) -> list[tuple[str, str]]:
    def rank(pair):
        planner, tracker = pair
        return (0 if tracker == "policy" or planner == "rl" else 1, pair)
    return sorted(pairs, key=rank)


def sweep_figures(out_dir: Path, table: list[dict], sweep: dict) -> list[Path]:
    params = sweep["params"]
    firsts = {p["name"]: p["values"][0] for p in params}
    pairs = _pair_order(sorted({(r["planner"], r["tracker"]) for r in table}))
    paths = []
    for p in params:
        name = p["name"]
        fig, (ax1, ax2, ax3) = plt.subplots(1, 3, figsize=(14, 4))
        for planner, tracker in pairs:
            sel = [r for r in table if r["planner"] == planner and r["tracker"] == tracker
                   and all(abs(r[k] - v) < 1e-12 for k, v in firsts.items() if k != name)]
            sel.sort(key=lambda r: r[name])
            x = [r[name] for r in sel]
            label = f"{planner} + {tracker}"
            line, = ax1.plot(x, [100 * r["success_rate"] for r in sel], "o-", label=label)
            ax1.fill_between(x, [100 * r["success_ci_low"] for r in sel], [100 * r["success_ci_high"] for r in sel],
                             color=line.get_color(), alpha=0.15, linewidth=0)
            ax2.plot(x, [r["contact_error_mean_cm"] for r in sel], "o-", label=label)
            ax3.plot(x, [r["attitude_error_mean_deg"] for r in sel], "o-", label=label)
        n = max((r["n"] for r in table), default=0)
        ax1.set_ylabel(f"perched (%), band: 95 % Wilson interval, n = {n}")
        ax1.set_ylim(-5, 105)
        ax2.set_ylabel("mean contact error of perched flights (cm)")
        ax3.set_ylabel("mean attitude error of perched flights (deg)")
        for ax in (ax1, ax2, ax3):
            ax.set_xlabel(p.get("label", name))
            ax.grid(alpha=0.3)
        ax1.legend(fontsize=8)
        fig.suptitle(f"sweep of {name} (base scenario {sweep.get('base_scenario', '?')})", fontsize=10)
        fig.tight_layout()
        path = out_dir / f"sweep-{name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def build_sweep_report(out_dir: Path, rows: list[dict], sweep: dict) -> Path:
    """Write ``sweep.csv``, ``sweep.md`` and the figures; returns the Markdown path."""
    out_dir = Path(out_dir)
    table = sweep_table(rows, sweep)
    names = [p["name"] for p in sweep["params"]]
    columns = ["planner", "tracker", *names, *SWEEP_COLUMNS[3:]]
    with (out_dir / "sweep.csv").open("w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=columns, extrasaction="ignore")
        w.writeheader()
        w.writerows(table)
    figures = sweep_figures(out_dir, table, sweep)
    axis = "z" if all(r.get("second_axis", "z") == "z" for r in table) else "v"  # v: the surface's up-slope axis
    md_rows = [["planner", "tracker", *names, "perched [95 % CI]", "mean contact error (cm)", f"mean {axis} (cm)",
                "pitch (deg)", "time to contact (s)"]]
    for r in table:
        md_rows.append([r["planner"], r["tracker"], *(f"{r[k]:g}" for k in names),
                        f"{r['perched']}/{r['n']} {percent_interval(r['success_ci_low'], r['success_ci_high'])}",
                        _f(r["contact_error_mean_cm"]), _f(r["contact_z_mean_cm"]),
                        f"{_f(r['pitch_mean_deg'])} ± {_f(r['pitch_sd_deg'])}", _f(r["time_to_contact_mean_s"])])
    lines = ["# perchbench sweep", "", f"Base scenario `{sweep.get('base_scenario', '?')}`; swept: "
             + ", ".join(f"`{p['name']}` ({p.get('label', '')}) = {', '.join(f'{v:g}' for v in p['values'])}"
                         for p in sweep["params"]), ""]
    lines += [f"![{f.stem}]({f.name})" for f in figures] + [""]
    lines += [format_markdown_table(md_rows), "", "Contact statistics are over the perched flights; time to contact "
              "is the mean over every flight that reached the surface.", ""]
    path = out_dir / "sweep.md"
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


def _mean(values: list[float]) -> float:
    return float(sum(values) / len(values)) if values else float("nan")


def _f(x: float) -> str:
    return "-" if x != x else f"{x:.2f}"


