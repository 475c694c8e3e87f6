"""Planning time of the ``rl`` planner: one compiled rollout (and its re-aimed repeat) per launch.

    python benchmarks/bench_rl.py [--n 50] [--seed 0]

Prints the median and 90th percentile of ``RLPlanner.plan`` over ``--n`` paper launches. No torch is
imported.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from perchbench.errors import PlanFailed
from perchbench.launches import load_launch_set
from perchbench.vehicle import load_vehicle
from perchbench.planners.rl import RLPlanner


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    ls = load_launch_set("paper")
    planner = RLPlanner(load_vehicle("default"), ls.target)
    planner.setup()
    launches = ls.generate(args.n, args.seed)
    times, failed = [], 0
    for la in launches:
        t0 = time.perf_counter()
        try:
            planner.plan(la)
        except PlanFailed:
            failed += 1
        times.append(1e3 * (time.perf_counter() - t0))
    print(f"rl plan (one launch): median {np.median(times):.2f} ms, p90 {np.percentile(times, 90):.2f} ms "
          f"over {args.n} launches ({failed} plan_failed)")
    assert "torch" not in sys.modules, "the rl planner imported torch"


if __name__ == "__main__":
    main()
