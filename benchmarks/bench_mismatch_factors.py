"""Which part of the `mismatch` scenario breaks a tracker: each plant deviation alone, then all together.

    python benchmarks/bench_mismatch_factors.py --planner minsnap --trackers pd-geometric,se3 --n 50

Writes one scenario TOML per factor into a temporary folder and runs `perchbench compare` on them.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from perchbench.cli import main

FACTORS = {
    "mass-inertia": "mass_scale = 1.15\ninertia_scale = 1.20\n",
    "motor-lag-15ms": "motor_time_constant_s = 0.015\n",
    "motor-lag-30ms": "motor_time_constant_s = 0.03\n",
    "delay-10ms": "actuation_delay_s = 0.01\n",
}


def run() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--planner", default="minsnap")
    parser.add_argument("--trackers", default="pd-geometric,se3")
    parser.add_argument("--n", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        files = []
        for name, body in FACTORS.items():
            path = Path(tmp) / f"{name}.toml"
            path.write_text(f'[scenario]\nname = "{name}"\n{body}')
            files.append(str(path))
        main(["compare", "--planners", args.planner, "--trackers", args.trackers,
              "--scenarios", ",".join(["nominal"] + files + ["mismatch"]), "--n", str(args.n),
              "--seed", str(args.seed), "--out", str(Path(tmp) / "out"), "--quiet"])


if __name__ == "__main__":
    run()
