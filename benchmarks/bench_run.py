"""Wall time of a whole `perchbench run` (planning + flying + report) for one planner.

    python benchmarks/bench_run.py --planner minsnap --n 50

Prints the wall time and the summary table; the target for minsnap is <= 30 s for 50 launches.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from perchbench.cli import main


def run() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--planner", default="minsnap")
    parser.add_argument("--tracker", default="pd-geometric")
    parser.add_argument("--scenario", default="nominal")
    parser.add_argument("--n", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        t0 = time.perf_counter()
        code = main(["run", "--planner", args.planner, "--tracker", args.tracker, "--scenario", args.scenario,
                     "--n", str(args.n), "--seed", str(args.seed), "--out", str(out), "--quiet"])
        wall = time.perf_counter() - t0
    print(f"\n{args.planner} + {args.tracker} / {args.scenario}, n = {args.n}, seed = {args.seed}: "
          f"wall {wall:.1f} s (exit {code})")


if __name__ == "__main__":
    run()
