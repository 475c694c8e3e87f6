"""Success and precision against incline, from the results folders of a surface sweep.

    for s in wall floor incline-30 incline-60 overhang-120 overhang-150 ceiling; do
        perchbench compare --planners minsnap,collocation --trackers pd-geometric,se3 \\
            --scenarios nominal,mismatch --surface $s --n 100 --seed 7 --workers 1 --out runs/surfaces/$s
    done
    python benchmarks/surface_table.py runs/surfaces/*

prints one Markdown row per planner x tracker x scenario x incline: perched, attitude error at contact
(mean), in-plane error (mean and SD of u and v, cm) and the planning median (ms).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import perchbench


def table(folders: list[Path]) -> str:
    import pandas as pd

    df = pd.concat([perchbench.load(f) for f in folders], ignore_index=True)
    lines = ["| planner | tracker | scenario | incline (deg) | perched | attitude error (deg) | u mean ± SD (cm) "
             "| v mean ± SD (cm) | plan median (ms) |", "|---|---|---|---|---|---|---|---|---|"]
    keys = ["planner", "tracker", "scenario", "incline_deg"]
    for (planner, tracker, scenario, incline), g in df.sort_values(keys).groupby(keys, sort=False):
        ok = g[g["success"]]
        cell = (lambda c: f"{ok[c].mean():.2f} ± {ok[c].std(ddof=0):.2f}") if len(ok) else (lambda c: "-")
        attitude = f"{ok['attitude_error_deg'].mean():.2f}" if len(ok) else "-"
        lines.append(f"| {planner} | {tracker} | {scenario} | {incline:g} | {int(g['success'].sum())}/{len(g)} "
                     f"| {attitude} | {cell('contact_u_cm')} | {cell('contact_v_cm')} "
                     f"| {g['plan_time_ms'].median():.1f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="+", type=Path, help="results folders (one per surface)")
    args = parser.parse_args(argv)
    print(table(args.folders))
    return 0


if __name__ == "__main__":
    sys.exit(main())
