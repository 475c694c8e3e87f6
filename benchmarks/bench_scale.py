"""Wall time of a whole `perchbench compare` at scale, per executor, and whether the results agree.

    python benchmarks/bench_scale.py [--n 1000] [--planners rl,collocation,minsnap]
        [--trackers pd-geometric,se3] [--runs workers2,workers1,ray2] [--out DIR]

Each entry of ``--runs`` is ``workersK`` (local worker processes) or ``rayK`` (a local Ray instance with K
CPUs, started by the run and included in its wall time). Every run writes its folder under ``--out``
(default a temporary folder); the script prints the wall time of each, the speed-ups against the first,
and checks that every ``results.csv`` equals the first one's outside the timing columns.
Targets: 1000 launches x 3 planners x 2 trackers in <= 15 min with ``--workers 2``;
``--workers 2`` >= 1.7x faster than ``--workers 1``; Ray with 2 CPUs within 15 % of ``--workers 2``.
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TIMING_COLUMNS = {"plan_time_ms", "plan_cpu_ms", "retime_ms"}


def rows_without_timing(path: Path) -> list[tuple]:
    with open(path, newline="") as fh:
        return [tuple((k, v) for k, v in row.items() if k not in TIMING_COLUMNS) for row in csv.DictReader(fh)]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--planners", default="rl,collocation,minsnap")
    ap.add_argument("--trackers", default="pd-geometric,se3")
    ap.add_argument("--runs", default="workers2,workers1,ray2")
    ap.add_argument("--out", default="")
    args = ap.parse_args()
    root = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="bench_scale_"))
    walls: dict[str, float] = {}
    for run in args.runs.split(","):
        kind, count = run.rstrip("0123456789"), run[len(run.rstrip("0123456789")):]
        if kind not in ("workers", "ray") or not count:
            sys.exit(f"bench_scale: bad run '{run}'; use workersK or rayK")
        out = root / run
        cmd = [sys.executable, "-m", "perchbench.cli", "compare", "--planners", args.planners, "--trackers",
               args.trackers, "--n", str(args.n), "--seed", str(args.seed), "--out", str(out), "--force", "--quiet",
               "--workers", count]
        if kind == "ray":
            cmd += ["--executor", "ray"]
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        walls[run] = time.perf_counter() - t0
        print(f"{run}: {walls[run]:.1f} s ({walls[run] / 60:.2f} min)", flush=True)
    first = next(iter(walls))
    reference = rows_without_timing(root / first / "results.csv")
    for run, wall in walls.items():
        same = rows_without_timing(root / run / "results.csv") == reference
        print(f"{run}: {wall:.1f} s, {walls[first] / wall:.2f}x of {first}'s speed; results identical to {first}: {same}")
    print(f"folders: {root}")


if __name__ == "__main__":
    main()
