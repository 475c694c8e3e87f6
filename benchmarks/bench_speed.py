"""End-to-end speed, this tree against a baseline checkout, in one script run.

    git worktree add /tmp/perchbench-base <commit>
    python benchmarks/bench_speed.py --baseline /tmp/perchbench-base [--repeats 5] [--cases help,run-1]

Each measurement runs in a fresh process with one BLAS/OpenMP thread, alternating baseline and this
tree, ``--repeats`` times after one warm-up of each (numba's and the gain cache filled, as on an
installed package that has run once). Printed as ``bench_model.py`` does: each side's best and median,
the speed ratio of the bests and the median of the paired ratios, and the load average before and after.

* ``help``: wall time of ``perchbench --help`` (interpreter start included);
* ``run-1``: wall time of ``perchbench run --planner minsnap --n 1`` (pd-geometric, nominal), with the
  designed gains cached from the warm-up (a folder of this script run, ``PERCHBENCH_CACHE_DIR``);
* ``run-1-first``: the same with an empty gain cache every time (the first run on a machine);
* ``fly-64``: simulation of one flight, amortised over a batch of 64 paper launches planned by minsnap,
  for (se3, pd-geometric) x (nominal, mismatch), planning excluded (ms per flight);
* ``minsnap-plan``, ``rl-plan``: median planning time over 50 paper launches (from ``bench_model.py``).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_model  # noqa: E402  (its measure(): one case in a fresh process against a tree)

CLI = """
import subprocess, sys, time, tempfile
out = tempfile.mkdtemp()
t = time.perf_counter()
subprocess.run([sys.executable, "-c", "import sys; from perchbench.cli import main; sys.exit(main(sys.argv[1:]))",
                {args}], check=True, capture_output=True)
print(1.0 / (time.perf_counter() - t))
"""

FLY = """
import time, numpy as np
import importlib.util, os
from perchbench.problem.launches import load_launch_set
from perchbench.problem.scenario import load_scenario
from perchbench.problem.vehicle import load_vehicle
from perchbench.registry import planner_class, tracker_class
from perchbench.simulation import SimulationConfig, fly
ls = load_launch_set("paper")
v = load_vehicle("default")
p = planner_class("minsnap")(v, ls.target)
p.setup()
launches = ls.generate(64, 0)
plans = [p.plan(la) for la in launches]
total = 0.0
for tracker in ("se3", "pd-geometric"):
    for name in ("nominal", "mismatch"):
        sc = load_scenario(name)
        tr = tracker_class(tracker)(v, ls.target)
        t = time.perf_counter()
        fly(tr, sc.plant_vehicle(v), sc, ls.target, plans, launches, SimulationConfig())
        total += time.perf_counter() - t
print(4 * 64 / total)
"""

CASES = {
    "help": CLI.format(args='"--help"'),
    "run-1": CLI.format(args='"run", "--planner", "minsnap", "--n", "1", "--workers", "1", "--quiet", "--out", out + "/r"'),
    "run-1-first": CLI.format(args='"run", "--planner", "minsnap", "--n", "1", "--workers", "1", "--quiet", "--out", out + "/r"'),
    "fly-64": FLY,
    "minsnap-plan": bench_model.CASES["minsnap-plan"],
    "rl-plan": bench_model.CASES["rl-plan"],
}
UNITS = {"help": ("s", 1.0), "run-1": ("s", 1.0), "run-1-first": ("s", 1.0), "fly-64": ("ms per flight", 1e3),
         "minsnap-plan": ("ms per plan", 1e3), "rl-plan": ("ms per plan", 1e3)}


def shown(case: str, rate: float) -> str:
    unit, scale = UNITS[case]
    return f"{scale / rate:.3f} {unit}"


def measure(tree: Path, case: str, cache: Path) -> float:
    """One measurement of ``case`` against ``tree``: a rate (larger is faster)."""
    folder = Path(tempfile.mkdtemp(dir=cache)) if case == "run-1-first" else cache / tree.name
    os.environ["PERCHBENCH_CACHE_DIR"] = str(folder)
    return bench_model.measure(tree, CASES[case])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", type=Path, required=True, help="a checkout of the reference commit")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--cases", default="help,run-1,run-1-first,fly-64,minsnap-plan")
    args = ap.parse_args()
    here = Path(__file__).resolve().parents[1]
    cases = args.cases.split(",")
    unknown = [c for c in cases if c not in CASES]
    if unknown:
        sys.exit(f"bench_speed: unknown case(s) {', '.join(unknown)}; known: {', '.join(CASES)}")
    with tempfile.TemporaryDirectory() as cache:
        cache = Path(cache)
        print(f"load average before: {os.getloadavg()}")
        for case in cases:  # warm numba's caches and the gain cache of both trees
            for tree in (args.baseline, here):
                measure(tree, case, cache)
        rates = {(case, side): [] for case in cases for side in ("baseline", "this")}
        for _ in range(args.repeats):
            for case in cases:
                for side, tree in (("baseline", args.baseline), ("this", here)):
                    rates[case, side].append(measure(tree, case, cache))
        print(f"load average after: {os.getloadavg()}")
    print(f"{'case':14s} {'baseline best':>20s} {'this tree best':>20s}  {'best / best':>11s}  "
          f"{'baseline median':>20s} {'this tree median':>20s}  paired ratio median")
    for case in cases:
        b, t = rates[case, "baseline"], rates[case, "this"]
        paired = statistics.median(y / x for x, y in zip(b, t))
        print(f"{case:14s} {shown(case, max(b)):>20s} {shown(case, max(t)):>20s}  {max(t) / max(b):10.2f}x  "
              f"{shown(case, statistics.median(b)):>20s} {shown(case, statistics.median(t)):>20s}  {paired:.2f}x")


if __name__ == "__main__":
    main()
