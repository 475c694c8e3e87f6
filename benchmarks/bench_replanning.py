"""Closed-loop replanning, measured: success, contact error and replan compute against the replan rate, per
planner and scenario (docs/replanning.md).

    python benchmarks/bench_replanning.py --planners minsnap,rl --n 200 --seed 7 --out runs/replan
    python benchmarks/bench_replanning.py --planners collocation --n 50 --rates 0,10,25 --out runs/replan-col

Runs ``perchbench compare --replan HZ`` once per rate (every planner, tracker and scenario of the run on the
same launches), then prints a Markdown table and writes ``replanning.png`` (success with its Wilson 95 %
interval, and the median contact error, against the rate; one panel per scenario) and ``table.md`` into
``--out``. ``--start measured,reference`` repeats the whole grid for each start state. Timings are only
comparable at ``--workers 1`` on an otherwise idle machine; the launch plan median is the cold planning
time of the same run (``plan_time_ms``), the replan median that of the warm replans.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from perchbench.results_schema import load
from perchbench.cli import main
from perchbench.reports.tables import wilson_interval


def run() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--planners", default="minsnap,rl,collocation")
    parser.add_argument("--trackers", default="pd-geometric")
    parser.add_argument("--scenarios", default="mismatch,wind,severe")
    parser.add_argument("--rates", default="0,10,25,50,100", help="replans per second, comma-separated")
    parser.add_argument("--start", default="measured", help="start states, comma-separated (measured, reference)")
    parser.add_argument("--n", type=int, default=200)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--workers", default="1")
    parser.add_argument("--set", action="append", default=[], dest="assignments")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    frames = []
    for start in args.start.split(","):
        for rate in args.rates.split(","):
            out = args.out / f"{start}-{rate}Hz"
            extra = [a for text in args.assignments for a in ("--set", text)]
            if not (out / "results.csv").is_file():
                status = main(["compare", "--planners", args.planners, "--trackers", args.trackers,
                               "--scenarios", args.scenarios, "--n", str(args.n), "--seed", str(args.seed),
                               "--replan", rate, "--set", f"replan.start={start}", "--workers", args.workers,
                               "--out", str(out), "--quiet", "--force", *extra])
                if status != 0:
                    raise SystemExit(status)
            frame = load(out)
            frame["replan_hz"] = float(rate)
            frame["start"] = start
            frames.append(frame)
    import pandas as pd

    rows = pd.concat(frames, ignore_index=True)
    table = summarize(rows)
    text = markdown(table)
    (args.out / "table.md").write_text(text, encoding="utf-8")
    print(text)
    plot(table, args.out / "replanning.png")


def summarize(rows):
    """One row per (start, planner, tracker, scenario, rate): perched with its interval, contact error,
    replan compute."""
    out = []
    keys = ["start", "planner", "tracker", "scenario", "replan_hz"]
    for key, g in rows.groupby(keys, sort=True):
        n, k = len(g), int(g["success"].sum())
        low, high = wilson_interval(k, n)
        perched = g[g["success"]]
        replans = g["replans"].fillna(0)
        out.append({**dict(zip(keys, key)), "n": n, "perched": k, "ci_low": 100 * low, "ci_high": 100 * high,
                    "error_median_cm": float(perched["contact_error_cm"].median()) if len(perched) else np.nan,
                    "replans_mean": float(replans.mean()),
                    "plan_ms_median": float(g["plan_time_ms"].median()),
                    "replan_ms_median": float(g["replan_ms_median"].median()) if g["replan_ms_median"].notna().any() else np.nan,
                    "overruns": int(g["replan_overruns"].fillna(0).sum()),
                    "failures": int(g["replan_failures"].fillna(0).sum()),
                    "reasons": ", ".join(f"{r} {c}" for r, c in g.loc[~g["success"], "reason"].value_counts().items())})
    import pandas as pd

    return pd.DataFrame(out)


def markdown(table) -> str:
    lines = ["| start | planner | tracker | scenario | replan Hz | perched [95 % CI] | contact error median (cm) | "
             "replans / flight | launch plan median (ms) | replan median (ms) | overruns | failed replans | failures |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in table.itertuples():
        lines.append(f"| {r.start} | {r.planner} | {r.tracker} | {r.scenario} | {r.replan_hz:g} | "
                     f"{r.perched}/{r.n} [{r.ci_low:.1f}, {r.ci_high:.1f}] % | {r.error_median_cm:.2f} | "
                     f"{r.replans_mean:.1f} | {r.plan_ms_median:.2f} | {r.replan_ms_median:.2f} | {r.overruns} | "
                     f"{r.failures} | {r.reasons or '-'} |")
    return "\n".join(lines) + "\n"


def plot(table, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenarios = list(dict.fromkeys(table["scenario"]))
    fig, axes = plt.subplots(2, len(scenarios), figsize=(4.2 * len(scenarios), 6.4), squeeze=False, sharex=True)
    for j, sc in enumerate(scenarios):
        part = table[table["scenario"] == sc]
        for (start, planner, tracker), g in part.groupby(["start", "planner", "tracker"], sort=True):
            g = g.sort_values("replan_hz")
            label = f"{planner} + {tracker}" + ("" if start == "measured" else f" ({start})")
            rate = 100 * g["perched"] / g["n"]
            line, = axes[0, j].plot(g["replan_hz"], rate, marker="o", label=label)
            axes[0, j].fill_between(g["replan_hz"], g["ci_low"], g["ci_high"], color=line.get_color(), alpha=0.15)
            axes[1, j].plot(g["replan_hz"], g["error_median_cm"], marker="o", color=line.get_color())
        axes[0, j].set_title(sc)
        axes[0, j].set_ylim(-2, 102)
        axes[1, j].set_xlabel("replans per second (0: one plan)")
    axes[0, 0].set_ylabel("perched (%), 95 % CI")
    axes[1, 0].set_ylabel("contact error, median of perched (cm)")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    run()
