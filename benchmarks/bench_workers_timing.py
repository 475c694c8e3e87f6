"""Planning time against --workers: the same launches planned with 1 and with 2 worker processes, in
one script run, alternating, repeated; the medians of plan_time_ms (wall) and plan_cpu_ms (process CPU)
and their ratio 2 workers / 1 worker per planner. perchbench gives each worker one BLAS / OpenMP /
numba thread (perchbench.timing), so the ratio should stay near 1 on a machine with at least 2 cores.

    python benchmarks/bench_workers_timing.py --n 200 --seed 7 --repeats 2

The load average before and after is printed: on a shared machine, other jobs show up in it.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import perchbench


def run_once(planners: str, n: int, seed: int, workers: int, folder: Path) -> dict[str, tuple[float, float]]:
    out = folder / f"w{workers}"
    cmd = [sys.executable, "-m", "perchbench.cli", "compare", "--planners", planners, "--trackers", "pd-geometric",
           "--n", str(n), "--seed", str(seed), "--workers", str(workers), "--quiet", "--out", str(out), "--force"]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    df = perchbench.load(out)
    return {p: (float(g.plan_time_ms.median()), float(g.plan_cpu_ms.median())) for p, g in df.groupby("planner")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--planners", default="minsnap,collocation")
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    print(f"cores {os.cpu_count()}, load average before {os.getloadavg()[0]:.2f}")
    results: dict[int, list[dict]] = {1: [], 2: []}
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(args.repeats):
            for workers in (1, 2) if rep % 2 == 0 else (2, 1):
                results[workers].append(run_once(args.planners, args.n, args.seed, workers, Path(tmp)))
    print(f"load average after {os.getloadavg()[0]:.2f}")
    print("| planner | workers 1: wall / CPU median (ms) | workers 2: wall / CPU median (ms) | ratio wall | ratio CPU |")
    print("|---|---|---|---|---|")
    for planner in args.planners.split(","):
        w1 = [r[planner] for r in results[1]]
        w2 = [r[planner] for r in results[2]]
        wall1, cpu1 = min(x[0] for x in w1), min(x[1] for x in w1)
        wall2, cpu2 = min(x[0] for x in w2), min(x[1] for x in w2)
        runs = lambda rs: ", ".join(f"{a:.2f}/{b:.2f}" for a, b in rs)  # noqa: E731
        print(f"| {planner} | {runs(w1)} | {runs(w2)} | {wall2 / wall1:.2f} | {cpu2 / cpu1:.2f} |")
    print("(ratios use the lowest median of the repeats of each setting)")


if __name__ == "__main__":
    main()
