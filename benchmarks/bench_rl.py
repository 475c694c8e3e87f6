"""Planning time of the ``rl`` planner: one rollout per launch (not batched), and one batched rollout.

    python benchmarks/bench_rl.py [--n 50] [--seed 0]

Prints the median and 90th percentile of ``RLPlanner.plan`` over ``--n`` paper launches, and the time of
``RLPlanner.plan_batch`` over all of them at once. No torch is imported.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from perchbench.errors import PlanFailed
from perchbench.launches import load_launch_set
from perchbench.vehicle import load_vehicle
from planners.rl import RLPlanner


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
    t0 = time.perf_counter()
    planner.plan_batch(launches)
    batch_ms = 1e3 * (time.perf_counter() - t0)
    print(f"rl plan (one launch): median {np.median(times):.2f} ms, p90 {np.percentile(times, 90):.2f} ms "
          f"over {args.n} launches ({failed} plan_failed)")
    print(f"rl plan_batch ({args.n} launches at once): {batch_ms:.1f} ms total, {batch_ms / args.n:.3f} ms per launch")
    assert "torch" not in sys.modules, "the rl planner imported torch"


if __name__ == "__main__":
    main()
