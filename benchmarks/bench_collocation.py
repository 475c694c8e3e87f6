"""Planning time of the ``collocation`` planner (the target: median <= 100 ms per launch at N = 40,
cold start from the flatness guess), the warm-started figure beside it, and the one-off build time.

The paper launch set, ``load_launch_set("paper").generate(N, seed)``, the default vehicle. For each mode
a fresh planner is built (``setup()`` timed once: the build time), then ``time.perf_counter`` (wall)
and ``time.process_time`` (CPU) around each ``plan(launch)`` alone, as the harness times it:

* ``cold``: every solve from the minsnap plan mapped through differential flatness (the default);
* ``warm``: ``warm_start = true``, every solve after the first from the previous launch's solution
  (shifted to the new launch state, with its multipliers; a failed warm solve is repeated from the guess,
  and its time counts).

Prints per mode: build time, median / p95 / max planning time (wall and CPU), IPOPT iterations, final
times, and the failures; every plan is checked with
:func:`perchbench.feasibility.check_feasibility` (margin 0.05, as the harness) outside the timing.

    OMP_NUM_THREADS=1 python benchmarks/bench_collocation.py [--n 50] [--seed 0] [--repeat 1]
        [--modes cold,warm] [--set KEY=VALUE ...]

With ``--repeat R`` every launch is planned R times in a row and its fastest time is kept (a shared
machine's noise only adds time; in ``warm`` mode the repeats start from the previous launch, as the
first try does); ``--repeat 1`` gives the plain single-shot numbers.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from perchbench.errors import PlanFailed
from perchbench.config import parse_key_values
from perchbench.feasibility import check_feasibility
from perchbench.problem.launches import load_launch_set
from perchbench.problem.vehicle import load_vehicle
from perchbench.planners.collocation import CollocationPlanner


def run_mode(mode: str, vehicle, launch_set, launches, overrides: dict, repeat: int) -> dict:
    config = dict(overrides)
    config["warm_start"] = mode == "warm"
    planner = CollocationPlanner(vehicle, launch_set.target, config)
    t0 = time.perf_counter()
    planner.setup()
    build_ms = 1e3 * (time.perf_counter() - t0)
    wall, cpu, iters, durations, failed, infeasible, fallbacks = [], [], [], [], [], 0, 0
    for launch in launches:
        best_wall, best_cpu, traj, err = float("inf"), float("inf"), None, None
        previous = planner._previous
        for _ in range(max(1, repeat)):
            planner._previous = previous  # warm mode: every repeat starts from the same previous solution
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                traj = planner.plan(launch)
                err = None
            except PlanFailed as exc:
                err = str(exc)
            best_wall = min(best_wall, 1e3 * (time.perf_counter() - t0))
            best_cpu = min(best_cpu, 1e3 * (time.process_time() - c0))
        if err is not None:
            failed.append((launch.index, err))
            continue
        wall.append(best_wall)
        cpu.append(best_cpu)
        iters.append(planner.last_solution.iterations)
        fallbacks += "(warm start:" in planner.last_solution.guess
        durations.append(planner.last_solution.duration_s)
        if not check_feasibility(traj, vehicle, 0.05).feasible:
            infeasible += 1
    return {"mode": mode, "build_ms": build_ms, "wall": np.array(wall), "cpu": np.array(cpu),
            "iters": np.array(iters), "durations": np.array(durations), "failed": failed,
            "infeasible": infeasible, "fallbacks": fallbacks, "n_var": planner.n_variables, "n_con": planner.n_constraints}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=1, help="plan each launch R times, keep the fastest")
    ap.add_argument("--vehicle", default="default")
    ap.add_argument("--modes", default="cold,warm", help="comma-separated: cold, warm")
    ap.add_argument("--set", action="append", metavar="KEY=VALUE", help="planner parameter override")
    args = ap.parse_args(argv)

    vehicle = load_vehicle(args.vehicle)
    launch_set = load_launch_set("paper")
    launches = launch_set.generate(args.n, seed=args.seed)
    overrides = parse_key_values(args.set)
    print(f"collocation planner, {args.n} paper launches (seed {args.seed}), vehicle {vehicle.name}, "
          f"repeat {args.repeat}, overrides {overrides or 'none'}")
    for mode in [m.strip() for m in args.modes.split(",") if m.strip()]:
        r = run_mode(mode, vehicle, launch_set, launches, overrides, args.repeat)
        w, c = r["wall"], r["cpu"]
        print(f"\n[{mode}] NLP: {r['n_var']} variables, {r['n_con']} constraints; build (setup) "
              f"{r['build_ms']:.0f} ms")
        if len(w):
            print(f"  planning time wall: median {np.median(w):.1f} ms, p95 {np.percentile(w, 95):.1f} ms, "
                  f"max {w.max():.1f} ms")
            print(f"  planning time CPU:  median {np.median(c):.1f} ms, p95 {np.percentile(c, 95):.1f} ms")
            print(f"  IPOPT iterations: median {np.median(r['iters']):.0f}, max {r['iters'].max()}; "
                  f"final time T: median {np.median(r['durations']):.3f} s "
                  f"[{r['durations'].min():.3f}, {r['durations'].max():.3f}]")
        print(f"  solved {len(w)}/{args.n}; infeasible by check_feasibility(margin 0.05): {r['infeasible']}"
              + (f"; warm solves repeated from the minsnap guess: {r['fallbacks']}" if mode == "warm" else ""))
        for index, err in r["failed"]:
            print(f"  launch {index}: {err}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
