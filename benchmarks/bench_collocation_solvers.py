"""collocation with IPOPT against FATROP (``solver = "ipopt" | "fatrop"``), one process, one thread.

    python benchmarks/bench_collocation_solvers.py [--n 200] [--seed 202] [--surface wall] [--vehicle default]

Both planners solve the same ``--n`` launches of ``--seed`` in turn (launch by launch, so a change of
the machine's load falls on both). For each launch: the cold plan from the minsnap guess, then two
replans along it from the plan's reference state, 0.1 s and 0.2 s after launch (the first from the
launch plan, on the replans' grid; the second warm from the first, as a flight at 10 Hz replans).
Printed per solver: planning medians (cold, first replan, warm replan; ms), iterations, the plans whose
cost exceeds IPOPT's by more than 0.5 %, the largest constraint violation (block-ordered NLP) and the
launches where FATROP fell back to IPOPT.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from perchbench.errors import PlanFailed  # noqa: E402
from perchbench.problem.launches import load_launch_set  # noqa: E402
from perchbench.problem.surface import load_surface  # noqa: E402
from perchbench.problem.vehicle import load_vehicle  # noqa: E402
from perchbench.registry import planner_class  # noqa: E402
from perchbench.replanning import reference_state  # noqa: E402
from perchbench.timing import limit_threads  # noqa: E402
from perchbench.trajectory import ShiftedTrajectory  # noqa: E402

SOLVERS = ("ipopt", "fatrop")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--seed", type=int, default=202)
    ap.add_argument("--surface", default="wall")
    ap.add_argument("--vehicle", default="default")
    args = ap.parse_args()
    limit_threads(1)
    vehicle = load_vehicle(args.vehicle)
    launch_set = load_launch_set("paper").on_surface(load_surface(args.surface))
    planners = {}
    for solver in SOLVERS:
        t = time.perf_counter()
        planners[solver] = planner_class("collocation")(vehicle, launch_set.target, {"solver": solver})
        planners[solver].setup()
        print(f"{solver}: setup {time.perf_counter() - t:.1f} s")
    print(f"load average before: {os.getloadavg()}")
    rows = {s: {"cold": [], "first": [], "warm": [], "iters": [], "cost": [], "viol": [], "fallback": 0, "failed": 0}
            for s in SOLVERS}
    for launch in launch_set.generate(args.n, args.seed):
        for solver, planner in planners.items():
            r = rows[solver]
            t = time.perf_counter()
            try:
                plan = ShiftedTrajectory(planner.plan(launch), 0.0)
            except PlanFailed:
                r["failed"] += 1
                r["cost"].append(np.nan)
                continue
            r["cold"].append(time.perf_counter() - t)
            sol = planner.last_solution
            r["iters"].append(sol.iterations)
            r["cost"].append(sol.cost)
            r["viol"].append(sol.max_violation)
            r["fallback"] += "FATROP" in sol.guess
            previous = plan
            for key, t_s in (("first", 0.1), ("warm", 0.2)):
                t = time.perf_counter()
                try:
                    previous = ShiftedTrajectory(planner.replan(reference_state(vehicle, previous, t_s), t_s, previous), t_s)
                except PlanFailed:
                    pass  # a failed replan is timed like the others
                r[key].append(time.perf_counter() - t)
    print(f"load average after: {os.getloadavg()}")
    base = np.array(rows["ipopt"]["cost"])
    print(f"\n{args.n} launches, seed {args.seed}, {args.surface}, {args.vehicle}; medians in ms")
    print("| solver | cold | first replan | warm replan | iterations | cost > IPOPT's + 0.5 % | cost / IPOPT's (min, max) "
          "| max violation | fell back to IPOPT | failed |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for solver in SOLVERS:
        r = rows[solver]
        rel = np.array(r["cost"]) / base
        med = {k: 1e3 * statistics.median(r[k]) if r[k] else float("nan") for k in ("cold", "first", "warm")}
        print(f"| {solver} | {med['cold']:.1f} | {med['first']:.1f} | {med['warm']:.1f} | "
              f"{statistics.median(r['iters']):.0f} | {int(np.nansum(rel > 1.005))} | "
              f"{np.nanmin(rel):.4f}, {np.nanmax(rel):.4f} | {max(r['viol']):.1e} | {r['fallback']} | {r['failed']} |")


if __name__ == "__main__":
    main()
