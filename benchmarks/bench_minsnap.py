"""Planning time of the ``minsnap`` planner (the target: median <= 2 ms per launch).

The paper launch set, ``load_launch_set("paper").generate(N, seed)``, the default vehicle; the planner's
``setup()`` is timed once (build time), then ``time.perf_counter`` around each ``plan(launch)`` alone.
Prints the build time, median / p95 / max planning time, the chosen durations and how the search went,
and checks every plan with :func:`perchbench.feasibility.check_feasibility` (outside the timing).

    python benchmarks/bench_minsnap.py [--n 50] [--seed 0] [--repeat 3] [--set KEY=VALUE ...]

With ``--repeat R`` every launch is planned R times in a row and its fastest time is kept (a shared
machine's noise only ever adds time); ``--repeat 1`` gives the plain single-shot numbers.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from perchbench.config import parse_key_values
from perchbench.feasibility import check_feasibility
from perchbench.problem.launches import load_launch_set
from perchbench.problem.vehicle import load_vehicle
from perchbench.planners.minsnap import MinSnapPlanner


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=1, help="plan each launch R times, keep the fastest")
    ap.add_argument("--vehicle", default="default")
    ap.add_argument("--set", action="append", metavar="KEY=VALUE", help="planner parameter override")
    ap.add_argument("--quiet", action="store_true", help="no per-launch lines")
    args = ap.parse_args(argv)

    vehicle = load_vehicle(args.vehicle)
    launch_set = load_launch_set("paper")
    launches = launch_set.generate(args.n, seed=args.seed)
    planner = MinSnapPlanner(vehicle, launch_set.target, parse_key_values(args.set))
    t0 = time.perf_counter()
    planner.setup()
    build_ms = 1e3 * (time.perf_counter() - t0)

    times, durations, infos, failed = [], [], [], []
    for launch in launches:
        best = float("inf")
        for _ in range(max(1, args.repeat)):
            t0 = time.perf_counter()
            try:
                traj = planner.plan(launch)
            except Exception as err:  # noqa: BLE001 - report and go on
                traj = None
                failed.append((launch.index, f"{type(err).__name__}: {err}"))
                break
            best = min(best, time.perf_counter() - t0)
        if traj is None:
            continue
        times.append(1e3 * best)
        durations.append(traj.duration)
        info = planner.last_info
        rep = check_feasibility(traj, vehicle, planner.config["feasibility_margin"])
        infos.append((launch.index, info, rep.feasible))
        if not args.quiet:
            br = "-" if info.bracket_s is None else f"{info.bracket_s[0]:.3f}..{info.bracket_s[1]:.3f}"
            print(f"launch {launch.index:3d}  plan {1e3 * best:6.3f} ms  T {traj.duration:6.3f} s  "
                  f"bound {info.lower_bound_s:5.3f} s ({info.lower_bound_source})  bracket {br}  "
                  f"cands {info.candidates:2d} passes {info.passes}  qp {info.qp_status}/{info.qp_iterations}"
                  f"  feasible {rep.feasible}")

    t = np.array(times)
    d = np.array(durations)
    print()
    print(f"minsnap on {len(launches)} paper launches (seed {args.seed}), vehicle '{vehicle.name}', "
          f"margin {planner.config['feasibility_margin']}, segments {planner.config['segments']}, "
          f"repeat {args.repeat}")
    print(f"  setup (build) time     {build_ms:8.2f} ms")
    if len(t):
        print(f"  planning time  median  {np.median(t):8.3f} ms   p95 {np.percentile(t, 95):.3f} ms   "
              f"max {t.max():.3f} ms   mean {t.mean():.3f} ms")
        print(f"  duration (s)   median  {np.median(d):8.3f}      min {d.min():.3f}   max {d.max():.3f}   "
              f"mean {d.mean():.3f}")
        lb = np.array([i.lower_bound_s for _, i, _ in infos])
        print(f"  duration / toppra bound: median {np.median(d / lb):.2f}  min {np.min(d / lb):.2f}  "
              f"max {np.max(d / lb):.2f}")
        print(f"  candidates per plan: median {np.median([i.candidates for _, i, _ in infos]):.0f}, "
              f"passes {np.median([i.passes for _, i, _ in infos]):.0f}; "
              f"lower bound from toppra: {sum(i.lower_bound_source == 'toppra' for _, i, _ in infos)}/{len(infos)}; "
              f"inequalities active: {sum(i.inequalities_active for _, i, _ in infos)}")
        print(f"  feasible (check_feasibility, margin {planner.config['feasibility_margin']}): "
              f"{sum(f for _, _, f in infos)}/{len(infos)}")
    print(f"  PlanFailed / errors: {len(failed)}")
    for idx, msg in failed:
        print(f"    launch {idx}: {msg}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
