"""Success against surface motion, one-shot and replanned, from the results folders of moving-surface runs.

    for s in wall benchmarks/surfaces/drift-*.toml benchmarks/surfaces/sway-wall.toml moving-1mps moving-3mps heave-deck truck-lid; do
        name=$(basename $s .toml)
        perchbench compare --planners minsnap,collocation,rl --trackers se3,pd-geometric --surface $s \
            --scenarios nominal,perception --n 200 --seed 11 --workers 2 --out runs/moving/once/$name
        perchbench compare --planners minsnap,collocation,rl --trackers se3 --surface $s \
            --scenarios nominal,perception --n 100 --seed 11 --workers 2 --replan 10 \
            --settings benchmarks/settings/replan_moving.toml --out runs/moving/replan10/$name
    done
    python benchmarks/moving_table.py runs/moving/once/* runs/moving/replan10/* --save docs/results/moving/results.csv.gz
    python benchmarks/moving_table.py docs/results/moving/results.csv.gz

Re-flown cases replace theirs in the saved CSV (a later path's rows of a case win), e.g. after a change
that moves only the oscillating surfaces' flights::

    python benchmarks/moving_table.py docs/results/moving/results.csv.gz runs/moving/once/sway-wall \
        runs/moving/once/heave-deck runs/moving/replan10/sway-wall runs/moving/replan10/heave-deck \
        --save docs/results/moving/results.csv.gz

prints two Markdown tables, one column per surface (by median surface speed at contact): perched per planner x
tracker x scenario x replanning (``once``: the launch plan flown to the end; ``replan HZ``: replanned at HZ), then
the perched flights' median contact error (cm) and median relative normal speed (m/s).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import perchbench

COLUMNS = ["replanning", "surface", "planner", "tracker", "scenario", "launch", "success", "reason",
           "surface_speed_mps", "contact_error_cm", "rel_normal_speed_mps"]
"""The columns the tables read, and each flight's reason (what ``--save`` keeps, numbers to 5 digits)."""


def _replanning(folder: Path) -> str:
    config = json.loads((folder / "config.json").read_text(encoding="utf-8"))
    hz = float(((config.get("replanning") or {}).get("hz")) or 0.0)
    return "once" if hz == 0 else f"replan {hz:g}"


KEY = ["replanning", "surface", "planner", "tracker", "scenario"]
"""A case of the tables: a later path's rows of a case replace an earlier path's."""


def rows(paths: list[Path]):
    """The results of results folders (tagged with their replanning rate) and of CSVs (``.csv`` or
    ``.csv.gz``) that ``--save`` wrote, in order: the rows of a case (:data:`KEY`) come from the last
    path that has it, so that re-flown cases replace theirs in a saved CSV."""
    import pandas as pd

    frames = []
    for path in paths:
        if path.name.endswith((".csv", ".csv.gz")):
            df = pd.read_csv(path)
        else:
            df = perchbench.load(path)
            df.insert(0, "replanning", _replanning(path))
            df = df[COLUMNS]
        if frames:
            cases = pd.MultiIndex.from_frame(df[KEY].drop_duplicates())
            frames = [f[~pd.MultiIndex.from_frame(f[KEY]).isin(cases)] for f in frames]
        frames.append(df)
    return pd.concat(frames, ignore_index=True)


def table(df) -> str:
    """The two Markdown tables of the module docstring."""
    speed = df.groupby("surface")["surface_speed_mps"].median().fillna(0.0)
    surfaces = sorted(dict.fromkeys(df["surface"]), key=lambda s: (round(float(speed.get(s, 0.0)), 3), s))
    head = " | ".join(surfaces)
    keys = ["planner", "tracker", "scenario", "replanning"]
    out = [f"| planner | tracker | scenario | replanning | {head} |", "|---|---|---|---|" + "---|" * len(surfaces)]
    for key, g in df.groupby(keys):
        cells = []
        for s in surfaces:
            c = g[g["surface"] == s]
            cells.append(f"{int(c['success'].sum())}/{len(c)}" if len(c) else "")
        out.append(f"| {' | '.join(key)} | {' | '.join(cells)} |")
    out += ["", f"| planner | tracker | scenario | replanning | {head} |", "|---|---|---|---|" + "---|" * len(surfaces)]
    for key, g in df[df["success"]].groupby(keys):
        cells = []
        for s in surfaces:
            c = g[g["surface"] == s]
            cells.append("-" if not len(c) else
                         f"{c['contact_error_cm'].median():.2f} cm, {c['rel_normal_speed_mps'].median():.2f} m/s")
        out.append(f"| {' | '.join(key)} | {' | '.join(cells)} |")
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("paths", nargs="+", type=Path,
                        help="results folders and CSVs written by --save; a later path's cases replace an earlier's")
    parser.add_argument("--save", type=Path, default=None, help="write the rows the tables read to this CSV")
    args = parser.parse_args(argv)
    df = rows(args.paths)
    if args.save is not None:
        args.save.parent.mkdir(parents=True, exist_ok=True)
        df.to_csv(args.save, index=False, float_format="%.5g")
        df = rows([args.save])  # the tables of the saved rows (rounded as saved), as the docs show them
    sys.stdout.write(table(df))
    return 0


if __name__ == "__main__":
    sys.exit(main())
