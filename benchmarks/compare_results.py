"""Differences between two results folders of the same command (e.g. before and after a change).

    python benchmarks/compare_results.py BEFORE_DIR AFTER_DIR

Rows are matched on (planner, tracker, scenario, seed, launch). Timing columns are skipped. Prints, per
column, the rows that differ: categorical columns by count (with the first few), numeric columns by the
largest absolute difference.
"""

from __future__ import annotations

import sys

import pandas as pd

KEY = ["planner", "tracker", "scenario", "seed", "launch"]
TIMING = {"plan_time_ms", "plan_cpu_ms", "build_time_ms"}


def main(before: str, after: str) -> int:
    a = pd.read_csv(f"{before}/results.csv").set_index(KEY).sort_index()
    b = pd.read_csv(f"{after}/results.csv").set_index(KEY).sort_index()
    if not a.index.equals(b.index):
        print(f"different rows: {len(a.index.symmetric_difference(b.index))}")
        return 1
    same = True
    for col in a.columns:
        if col in TIMING or col not in b.columns:
            continue
        x, y = a[col], b[col]
        if pd.api.types.is_numeric_dtype(x) and pd.api.types.is_numeric_dtype(y) and not pd.api.types.is_bool_dtype(x):
            both = x.notna() & y.notna()
            if not (x.isna() == y.isna()).all():
                same = False
                print(f"{col}: present in one file only on {int((x.isna() != y.isna()).sum())} rows")
            diff = (x[both] - y[both]).abs()
            if len(diff) and diff.max() > 0:
                same = False
                print(f"{col}: max |difference| {diff.max():.3g} ({int((diff > 0).sum())} rows differ)")
        else:
            differ = ~((x == y) | (x.isna() & y.isna()))
            if differ.any():
                same = False
                rows = list(zip(x[differ].index[:3], x[differ].values[:3], y[differ].values[:3]))
                print(f"{col}: {int(differ.sum())} rows differ, e.g. {rows}")
    print("identical (timing columns skipped)" if same else "")
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:3]))
