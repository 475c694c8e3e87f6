"""Success and tracking RMS per planner x tracker x scenario from a run's results.csv (the table of Sun
et al., T-RO 2022, for perching).

    python benchmarks/tracker_table.py RUN_DIR/results.csv

Each cell: perched share (%) and the median tracking RMS (cm; RMS position error against the plan in
effect over the control ticks flown) of the flights that were flown (plan failures left out).
"""

from __future__ import annotations

import argparse

import pandas as pd


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", help="a run's results.csv")
    args = ap.parse_args()
    rows = pd.read_csv(args.results)
    flown = rows[rows["reason"] != "plan_failed"]
    scenarios = list(dict.fromkeys(flown["scenario"]))
    print("| planner | tracker | " + " | ".join(f"{s}: perched, RMS (cm)" for s in scenarios) + " |")
    print("|---|---|" + "---|" * len(scenarios))
    for (planner, tracker), group in flown.groupby(["planner", "tracker"], sort=False):
        cells = []
        for s in scenarios:
            g = group[group["scenario"] == s]
            if g.empty:
                cells.append("-")
                continue
            ok = g["success"].astype(str) == "True"
            cells.append(f"{100 * ok.mean():.1f} %, {g['tracking_rms_cm'].median():.2f}")
        print(f"| {planner} | {tracker} | " + " | ".join(cells) + " |")
    print(f"\n{len(flown)} flights ({len(rows) - len(flown)} plan failures left out)")


if __name__ == "__main__":
    main()
