"""Planning time of the ``rl`` planner: one compiled rollout (and its re-aimed repeat) per launch.

    python benchmarks/bench_rl.py [--n 50] [--seed 0] [--policy PATH ...] [--settings K=V,K=V ...] [--repeats 1]
        [--surface PRESET|FILE]

Prints the median and 90th percentile of ``RLPlanner.plan`` over ``--n`` paper launches, per policy
(``--policy``, repeatable; default the shipped one) and per set of ``rl.toml`` settings (``--settings``,
repeatable, e.g. ``--settings "" --settings thrust_margin=0,body_rate_max_radps=20``; default: rl.toml),
the planners taking turns launch by launch, ``--repeats`` passes, in one process, so that their times
compare under the same load (a ratio to the first planner is printed). ``--surface`` (default the wall)
draws the launches in front of another surface, where the surface-conditioned policy flies
(``--policy`` then names the wall's, unused). No torch is imported.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from perchbench.errors import PlanFailed, UserInputError
from perchbench.problem.surface import load_surface
from perchbench.problem.launches import load_launch_set
from perchbench.problem.vehicle import load_vehicle
from perchbench.planners.rl import RLPlanner


def time_plans(planner: RLPlanner, launches) -> tuple[list[float], int]:
    """Wall time of ``planner.plan`` per launch (ms) and the number of plan_failed."""
    times, failed = [], 0
    for la in launches:
        t0 = time.perf_counter()
        try:
            planner.plan(la)
        except PlanFailed:
            failed += 1
        times.append(1e3 * (time.perf_counter() - t0))
    return times, failed


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--policy", action="append", default=None, help="policy .npz (repeatable; default: shipped)")
    ap.add_argument("--settings", action="append", default=None,
                    help="comma-separated rl settings KEY=VALUE (repeatable; default: rl.toml as it is)")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--surface", default="wall", help="surface preset or TOML file (default: wall)")
    args = ap.parse_args()
    try:
        ls = load_launch_set("paper").on_surface(load_surface(args.surface))
    except UserInputError as err:
        ap.exit(2, f"bench_rl.py: error: {err}\n")
    launches = ls.generate(args.n, args.seed)
    planners = {}
    for path in args.policy or [""]:
        for text in args.settings or [""]:
            items = [item for item in text.split(",") if item]
            if any("=" not in item for item in items):
                ap.exit(2, f"bench_rl.py: error: --settings {text!r}: expected KEY=VALUE,KEY=VALUE (rl.toml keys)\n")
            config = {"policy": path, **dict(item.split("=", 1) for item in items)}  # checked by the planner
            name = (path or "shipped") + (f" [{text}]" if text else "")
            try:
                planners[name] = RLPlanner(load_vehicle("default"), ls.target, config)
            except UserInputError as err:
                ap.exit(2, f"bench_rl.py: error: {err}\n")
            planners[name].setup()
    for repeat in range(args.repeats):
        times = {name: [] for name in planners}
        failed = dict.fromkeys(planners, 0)
        for la in launches:
            for name, planner in planners.items():
                t, f = time_plans(planner, [la])
                times[name] += t
                failed[name] += f
        first = np.median(times[next(iter(planners))])
        for name in planners:
            med = np.median(times[name])
            print(f"{name}: rl plan (one launch): median {med:.2f} ms, p90 {np.percentile(times[name], 90):.2f} ms "
                  f"over {args.n} launches ({failed[name]} plan_failed), {med / first:.2f}x the first, pass {repeat + 1}")
    assert "torch" not in sys.modules, "the rl planner imported torch"

if __name__ == "__main__":
    main()
