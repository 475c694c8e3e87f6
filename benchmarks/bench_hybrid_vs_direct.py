"""The paper's claim, measured: the RL plan flown by a classical tracker (hybrid: rl + pd-geometric, rl + se3)
against the policy flying the motors itself (direct: rl + policy), on the nominal plant, each `mismatch`
factor alone, the full preset, `latency`, `noise`, `wind`, and on other vehicles.

    python benchmarks/bench_hybrid_vs_direct.py --n 1000 --seed 7 [--set rl.policy=PATH] [--settings FILE] --out runs/hybrid

Runs `perchbench compare` once per vehicle (the scenarios as TOML files in the output folder) and prints a
Markdown table: perched / n with its Wilson 95 % interval, per tracker, scenario and vehicle.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

from perchbench.cli import main
from perchbench.reports.tables import wilson_interval

FACTORS = {  # scenario names: letters, digits and _ . + = ; : , @ - (perchbench.problem.scenario)
    "mass+15pct": "mass_scale = 1.15\n",
    "inertia+20pct": "inertia_scale = 1.20\n",
    "lag-30ms": "motor_time_constant_s = 0.03\n",
    "delay-10ms": "actuation_delay_s = 0.01\n",
}
PRESETS = ("nominal", "mismatch", "latency", "noise", "wind")
VEHICLES = {"default": "default", "crazyflie": "crazyflie",
            "default_low_margin": str(Path(__file__).with_name("vehicles") / "default_low_margin.toml")}


def run() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--n", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--trackers", default="pd-geometric,se3,policy")
    parser.add_argument("--vehicles", default=",".join(VEHICLES))
    parser.add_argument("--set", action="append", default=[], dest="assignments")
    parser.add_argument("--settings", action="append", default=[], metavar="FILE", help="as perchbench compare's")
    parser.add_argument("--workers", default="2")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    files = []
    for name, body in FACTORS.items():
        path = args.out / f"{name}.toml"
        path.write_text(f'[scenario]\nname = "{name}"\n{body}')
        files.append(str(path))
    scenarios = ["nominal", *files, *PRESETS[1:]]
    table = []
    for vehicle in args.vehicles.split(","):
        out = args.out / vehicle
        extra = ([a for path in args.settings for a in ("--settings", path)]
                 + [a for text in args.assignments for a in ("--set", text)])
        status = main(["compare", "--planners", "rl", "--trackers", args.trackers, "--scenarios", ",".join(scenarios),
                       "--vehicle", VEHICLES.get(vehicle, vehicle), "--n", str(args.n), "--seed", str(args.seed),
                       "--workers", args.workers, "--out", str(out), "--quiet", "--force", *extra])
        if status != 0:
            raise SystemExit(status)
        with (out / "results.csv").open(newline="", encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
        groups: dict[tuple, list[bool]] = {}
        for r in rows:
            groups.setdefault((r["tracker"], r["scenario"]), []).append(r["success"] == "True")
        for (tracker, scenario), ok in groups.items():
            table.append((vehicle, scenario, tracker, sum(ok), len(ok)))
    print("| vehicle | scenario | tracker | perched | 95 % interval |")
    print("|---|---|---|---|---|")
    for vehicle, scenario, tracker, k, n in table:
        lo, hi = wilson_interval(k, n)
        print(f"| {vehicle} | {scenario} | {tracker} | {k}/{n} | {100 * lo:.1f}–{100 * hi:.1f} % |")


if __name__ == "__main__":
    run()
