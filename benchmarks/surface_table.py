"""Success and precision against incline, from the results folders of a surface sweep.

    for s in wall floor incline-30 incline-60 overhang-120 overhang-150 ceiling; do
        perchbench compare --planners minsnap,collocation --trackers pd-geometric,se3 \\
            --scenarios nominal,mismatch --surface $s --n 100 --seed 7 --workers 2 --out runs/surfaces/$s
    done
    for s in wall floor incline-30 incline-60 overhang-120 overhang-150 ceiling; do
        perchbench compare --planners rl --trackers pd-geometric,se3,policy \\
            --scenarios nominal,mismatch --surface $s --n 100 --seed 7 --workers 2 --out runs/surfaces-rl/$s
    done
    python benchmarks/surface_table.py runs/surfaces/* runs/surfaces-rl/* --save docs/results/surfaces/results.csv
    python benchmarks/surface_table.py docs/results/surfaces/results.csv

prints three Markdown tables against incline: perched, then the perched flights' attitude error (mean,
deg) and in-plane error (mean ± SD of u and v, cm), then the planning median (ms).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import perchbench


COLUMNS = ["planner", "tracker", "scenario", "incline_deg", "launch", "success", "reason", "attitude_error_deg",
           "contact_u_cm", "contact_v_cm", "plan_time_ms"]
"""The columns the table reads (what ``--save`` keeps)."""


def rows(paths: list[Path]):
    """The results of results folders, or of a CSV that ``--save`` wrote."""
    import pandas as pd

    if len(paths) == 1 and paths[0].suffix == ".csv":
        return pd.read_csv(paths[0])
    return pd.concat([perchbench.load(f) for f in paths], ignore_index=True)[COLUMNS]


def table(df) -> str:
    """Three Markdown tables against incline: perched per planner x tracker x scenario; the perched
    flights' mean attitude error and in-plane error (mean and SD of u and v) per planner x tracker on
    each scenario; the planning median per planner."""
    inclines = sorted(df["incline_deg"].unique())
    head = " | ".join(f"{i:g}°" for i in inclines)
    keys = ["planner", "tracker", "scenario"]
    out = [f"| planner | tracker | scenario | {head} |", "|---|---|---|" + "---|" * len(inclines)]
    for key, g in df.groupby(keys):
        cells = []
        for i in inclines:
            c = g[g["incline_deg"] == i]
            cells.append(f"{int(c['success'].sum())}/{len(c)}" if len(c) else "")
        out.append(f"| {' | '.join(key)} | {' | '.join(cells)} |")
    out += ["", f"| planner | tracker | scenario | {head} |", "|---|---|---|" + "---|" * len(inclines)]
    for key, g in df[df["success"]].groupby(keys):
        cells = []
        for i in inclines:
            c = g[g["incline_deg"] == i]
            cells.append("-" if not len(c) else (
                f"{c['attitude_error_deg'].mean():.2f}°; u {c['contact_u_cm'].mean():.2f} ± "
                f"{c['contact_u_cm'].std(ddof=0):.2f}, v {c['contact_v_cm'].mean():.2f} ± "
                f"{c['contact_v_cm'].std(ddof=0):.2f}"))
        out.append(f"| {' | '.join(key)} | {' | '.join(cells)} |")
    out += ["", f"| planner | {head} |", "|---|" + "---|" * len(inclines)]
    for planner, g in df.groupby("planner"):
        first = g.drop_duplicates(["incline_deg", "launch"])  # one planning per launch
        cells = [f"{first[first['incline_deg'] == i]['plan_time_ms'].median():.1f}" for i in inclines]
        out.append(f"| {planner} | {' | '.join(cells)} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("paths", nargs="+", type=Path, help="results folders (one per surface), or one saved CSV")
    parser.add_argument("--save", type=Path, default=None, help="also write the columns the table reads to this CSV")
    args = parser.parse_args(argv)
    df = rows(args.paths)
    if args.save is not None:
        args.save.parent.mkdir(parents=True, exist_ok=True)
        df.to_csv(args.save, index=False, float_format="%.5g")
        df = rows([args.save])  # the table of what was saved
    print(table(df))
    return 0


if __name__ == "__main__":
    sys.exit(main())
