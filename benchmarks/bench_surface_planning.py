"""Planning medians per surface, one process, one thread: the surfaces' planning time against the wall's.

    python benchmarks/bench_surface_planning.py [--planners minsnap,rl] [--n 100] [--seed 7] [--repeats 2]

For each planner, each surface preset (floor ... ceiling) is planned on the same ``--n`` launches of
``--seed`` (drawn in front of it), ``--repeats`` times in turn (surfaces interleaved, so that a change
of the machine's load falls on all of them); printed: the median planning time (ms) per surface, the
ratio to the wall's, and how many launches planned.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

from perchbench.errors import PlanFailed  # noqa: E402
from perchbench.problem.launches import load_launch_set  # noqa: E402
from perchbench.problem.surface import load_surface  # noqa: E402
from perchbench.problem.vehicle import load_vehicle  # noqa: E402
from perchbench.registry import planner_class  # noqa: E402
from perchbench.timing import limit_threads  # noqa: E402

SURFACES = ("floor", "incline-30", "incline-60", "wall", "overhang-120", "overhang-150", "ceiling")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--planners", default="minsnap,rl")
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    limit_threads(1)
    vehicle = load_vehicle("default")
    print(f"load average before: {os.getloadavg()}")
    for name in args.planners.split(","):
        planners, launches = {}, {}
        for s in SURFACES:
            ls = load_launch_set("paper").on_surface(load_surface(s))
            planners[s] = planner_class(name)(vehicle, ls.target)
            planners[s].setup()
            launches[s] = ls.generate(args.n, args.seed)
        times = {s: [] for s in SURFACES}
        planned = {s: 0 for s in SURFACES}
        for rep in range(args.repeats):
            for s in SURFACES:
                for la in launches[s]:
                    t = time.perf_counter()
                    try:
                        planners[s].plan(la)
                        planned[s] += rep == 0
                    except PlanFailed:
                        pass  # a failed plan is timed like the others
                    times[s].append(time.perf_counter() - t)
        wall = statistics.median(times["wall"])
        print(f"\n{name}: median planning time (ms), ratio to the wall's, planned of {args.n}")
        print("| surface | median (ms) | / wall | planned |\n|---|---|---|---|")
        for s in SURFACES:
            med = statistics.median(times[s])
            print(f"| {s} | {med * 1e3:.2f} | {med / wall:.2f} | {planned[s]} |")
    print(f"\nload average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
