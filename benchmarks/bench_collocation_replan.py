"""Warm replans of ``collocation`` against its own cold launch plans, variants side by side in one process.

By default two variants: the replans on their own coarser grid (the defaults, ``replan_intervals = 20``)
and on the launch grid (``replan_intervals = 0``, 40 intervals). For each of ``--n`` launches of the paper
set (``--seed``), every variant

* plans the launch cold (timed: the launch plan, as the harness times it; one untimed plan of another
  launch before the first takes the first call's one-off costs), then
* replans every 0.1 s of flight time until 0.6 s before the plan's end, each replan from the variant's
  own previous plan (a chain, as in a flight), from that plan's state at the replan time pushed off it
  by a seeded offset (position N(0, ``--offset-m``) per axis, velocity N(0, 3 ``--offset-m``) per
  axis: the tracking error of a mismatched plant, the same offsets for every variant), timed.

The variants take turns in a rotating order, so a shared machine's load falls on all of them alike:
compare the ratios, not the absolute times. Prints per variant the cold median, the replan median
(the wall time of ``replan`` and IPOPT's share of it), replan median / cold median, the failed replans
and the histogram of IPOPT iterations per replan.

    OMP_NUM_THREADS=1 python benchmarks/bench_collocation_replan.py [--n 8] [--seed 7] [--offset-m 0.03]
        [--variant NAME=KEY:VALUE,KEY:VALUE ...]

``--variant`` (repeatable) replaces the default pair, e.g. ``--variant coarse=replan_intervals:16``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from perchbench.config import parse_key_values
from perchbench.errors import PlanFailed
from perchbench.problem.launches import load_launch_set
from perchbench.planners.collocation import CollocationPlanner
from perchbench.replanning import reference_state
from perchbench.trajectory import ShiftedTrajectory
from perchbench.problem.vehicle import load_vehicle

DEFAULT_VARIANTS = ("replans-grid-20=", "launch-grid-40=replan_intervals:0")


def parse_variant(text: str) -> tuple[str, dict]:
    """``NAME=KEY:VALUE,KEY:VALUE`` (an empty right side: the defaults) -> (name, overrides)."""
    name, _, rest = text.partition("=")
    if not name:
        raise SystemExit(f"--variant {text!r}: expected NAME=KEY:VALUE,..., e.g. coarse=replan_intervals:16")
    pairs = [item.replace(":", "=", 1) for item in rest.split(",") if item]
    return name, parse_key_values(pairs)


def run() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, default=8)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--offset-m", type=float, default=0.03)
    parser.add_argument("--variant", action="append", default=[])
    args = parser.parse_args()
    vehicle = load_vehicle("default")
    launch_set = load_launch_set("paper")
    planners = {}
    for text in args.variant or DEFAULT_VARIANTS:
        name, overrides = parse_variant(text)
        planners[name] = CollocationPlanner(vehicle, launch_set.target, overrides)
        planners[name].setup()
        planners[name].plan(launch_set.generate(1, args.seed + 1)[0])  # untimed: first-call costs (imports, caches)
    names = list(planners)
    stats = {k: {"cold": [], "wall": [], "ipopt": [], "failed": 0, "iterations": []} for k in names}
    for index, launch in enumerate(launch_set.generate(args.n, args.seed)):
        plans = {}
        for k in names:
            t0 = time.perf_counter()
            plans[k] = ShiftedTrajectory(planners[k].plan(launch), 0.0)
            stats[k]["cold"].append(time.perf_counter() - t0)
        rng = np.random.default_rng([args.seed, index])
        times = np.arange(0.1, plans[names[0]].duration - 0.6, 0.1)
        for j, t in enumerate(times):
            dp, dv = rng.normal(0.0, args.offset_m, 3), rng.normal(0.0, 3 * args.offset_m, 3)
            for k in names[j % len(names):] + names[:j % len(names)]:
                planner, plan = planners[k], plans[k]
                x = reference_state(vehicle, plan, t)
                x[0:3] += dp
                x[3:6] += dv
                t0 = time.perf_counter()
                try:
                    new = ShiftedTrajectory(planner.replan(x, t, plan), t)
                except PlanFailed:
                    new = None
                    stats[k]["failed"] += 1
                stats[k]["wall"].append(time.perf_counter() - t0)
                stats[k]["ipopt"].append(planner._solve_time_s)
                stats[k]["iterations"].append(int(planner.last_stats.get("iter_count", -1)))
                if new is not None:
                    plans[k] = new
    print(f"{args.n} launches of seed {args.seed}, offsets {args.offset_m} m / {3 * args.offset_m} m/s")
    print("| variant | cold median (ms) | replan median (ms) | of it IPOPT (ms) | replan / cold | failed replans | "
          "IPOPT iterations (count per 0, 1, 2, ...) |")
    print("|---|---|---|---|---|---|---|")
    for k in names:
        s = stats[k]
        cold, wall, ipopt = (1e3 * float(np.median(s[key])) for key in ("cold", "wall", "ipopt"))
        hist = np.bincount(np.maximum(s["iterations"], 0)).tolist()
        print(f"| {k} | {cold:.1f} | {wall:.2f} | {ipopt:.2f} | {wall / cold:.3f} | {s['failed']} of {len(s['wall'])} | "
              f"{hist} |")


if __name__ == "__main__":
    run()
