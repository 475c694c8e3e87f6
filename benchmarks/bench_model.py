"""Speed of the model's users, this tree against a baseline checkout, in one script run.

    git worktree add /tmp/perchbench-base <commit>
    python benchmarks/bench_model.py --baseline /tmp/perchbench-base [--repeats 3]

Each measurement runs in a fresh process with one thread (``OMP_NUM_THREADS=1``, torch one thread; the
environment's compiled transition uses numba's threads as in training), alternating baseline and this
tree, ``--repeats`` times. Printed: each side's best (the machine is shared: the best run is the one
least disturbed) and median, the ratio this/baseline as a speed (> 1: faster) of the bests and the
median of the ratios of neighbouring runs (which share the machine's state), and the load average
before and after.

* ``env-4096``, ``env-1024``: vehicle-steps per second of the batched environment with the policy in
  the loop (actor sample, transition, resets), 300 steps after 100 of warm-up (the first steps after
  the environment's start run slower than its steady state: first allocations, synchronised episode ends);
* ``plant-step-1``, ``plant-step-50``: one plant step (RK4, 1 ms) of a batch of 1 and 50 vehicles;
* ``rl-plan``: median ``RLPlanner.plan`` over 50 paper launches (one compiled rollout and its re-aim);
* ``minsnap-plan``: median ``MinSnapPlanner.plan`` over 50 paper launches;
* ``run-50``: wall time of ``perchbench run --n 50 --workers 1`` (minsnap + pd-geometric, nominal),
  interpreter start included (the same on both sides).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ENV = """
import time, torch
torch.set_num_threads(1)
from perchbench.learning.env import EnvConfig, PerchEnv, action_from_thrust
from perchbench.learning.networks import Actor
from perchbench.problem.vehicle import load_vehicle
n = {n}
v = load_vehicle("default")
env = PerchEnv(v, n, EnvConfig(), seed=0)
actor = Actor(action_from_thrust(v.hover_thrust_n / 4, 0.0, v.thrust_max_n))
gen = torch.Generator().manual_seed(0)
with torch.inference_mode():
    obs = env.reset()
    for _ in range(100):
        obs, *_ = env.step(actor.sample(obs, gen)[0])
    t = time.perf_counter()
    for _ in range(300):
        z, _ = actor.sample(obs, gen)
        obs, *_ = env.step(z)
    print(n * 300 / (time.perf_counter() - t))
"""

PLAN = """
import time, numpy as np
from perchbench.problem.launches import load_launch_set
from perchbench.planning import PlanFailed
from perchbench.problem.vehicle import load_vehicle
import importlib.util, os
spec = importlib.util.find_spec("perchbench.planners")
if spec is not None and spec.origin.startswith(os.environ["PYTHONPATH"].split(os.pathsep)[0]):
    from perchbench.planners.{module} import {cls}
else:  # a tree that installs the planners as a top-level package
    from planners.{module} import {cls}
ls = load_launch_set("paper")
p = {cls}(load_vehicle("default"), ls.target)
p.setup()
times = []
for la in ls.generate(50, 0):
    t = time.perf_counter()
    try:
        p.plan(la)
    except PlanFailed:  # a failed plan is timed like the others
        pass
    times.append(time.perf_counter() - t)
print(1.0 / float(np.median(times)))
"""

STEP = """
import time, numpy as np
try:  # a tree with the numpy plant step
    from perchbench.dynamics import State, step
except ImportError:
    from perchbench.model import State, step
from perchbench.problem.vehicle import load_vehicle
v = load_vehicle("default")
n = {n}
rng = np.random.default_rng(0)
s = State.hover(v, rng.normal(size=(n, 3)))
s.array[:, 15:18] = rng.normal(size=(n, 3))
u = rng.uniform(1.0, 4.0, size=(n, 4))
step(v, s, u, 0.001)
t = time.perf_counter()
for _ in range(2000):
    step(v, s, u, 0.001)
print(2000 / (time.perf_counter() - t))
"""

RUN = """
import subprocess, sys, time, tempfile
out = tempfile.mkdtemp()
t = time.perf_counter()
subprocess.run([sys.executable, "-c", "import sys; from perchbench.cli import main; sys.exit(main(sys.argv[1:]))",
                "run", "--planner", "minsnap", "--n", "50", "--workers", "1", "--quiet", "--out", out + "/r"], check=True)
print(1.0 / (time.perf_counter() - t))
"""

CASES = {"env-4096": ENV.format(n=4096), "env-1024": ENV.format(n=1024),
         "plant-step-1": STEP.format(n=1), "plant-step-50": STEP.format(n=50),
         "rl-plan": PLAN.format(module="rl", cls="RLPlanner"),
         "minsnap-plan": PLAN.format(module="minsnap", cls="MinSnapPlanner"), "run-50": RUN}
UNITS = {"env-4096": ("M vehicle-steps/s", 1e-6), "env-1024": ("M vehicle-steps/s", 1e-6),
         "plant-step-1": ("us per step", None), "plant-step-50": ("us per step", None),
         "rl-plan": ("ms per plan", None), "minsnap-plan": ("ms per plan", None), "run-50": ("s per run", None)}


def entry_points_shim(tree: Path) -> Path:
    """A folder with a ``perchbench`` dist-info holding ``tree``'s own entry points (from its
    pyproject.toml). On the path before site-packages it makes the registry load ``tree``'s plug-ins
    rather than those of the installed perchbench (importlib.metadata keeps the first distribution of a
    name on the path)."""
    import hashlib
    import tomllib

    project = tomllib.loads((tree / "pyproject.toml").read_text())["project"]
    shim = Path(tempfile.gettempdir()) / f"perchbench-entry-points-{hashlib.sha1(str(tree.resolve()).encode()).hexdigest()[:12]}"
    info = shim / "perchbench-0.0.0.dist-info"
    info.mkdir(parents=True, exist_ok=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: perchbench\nVersion: 0.0.0\n")
    lines = []
    for group, points in project.get("entry-points", {}).items():
        lines += [f"[{group}]"] + [f"{name} = {target}" for name, target in points.items()] + [""]
    (info / "entry_points.txt").write_text("\n".join(lines))
    return shim


def measure(tree: Path, code: str) -> float:
    """One measurement (a rate, larger is faster) of ``code`` run against the package in ``tree``."""
    path = os.pathsep.join([str(tree), str(entry_points_shim(tree))])
    env = dict(os.environ, PYTHONPATH=path, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    with tempfile.TemporaryDirectory() as cwd:  # no stray perchbench on the path but the tree's
        out = subprocess.run([sys.executable, "-c", code], env=env, cwd=cwd, check=True, capture_output=True, text=True)
    return float(out.stdout.strip().splitlines()[-1])


def shown(case: str, rate: float) -> str:
    unit, scale = UNITS[case]
    value = rate * scale if scale else ({"ms": 1e3, "us": 1e6}.get(unit.split()[0], 1.0) / rate)
    return f"{value:.3f} {unit}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", type=Path, required=True, help="a checkout of the reference commit")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--cases", default=",".join(CASES))
    args = ap.parse_args()
    here = Path(__file__).resolve().parents[1]
    cases = args.cases.split(",")
    print(f"load average before: {os.getloadavg()}")
    for case in cases:  # warm the compiled caches of both trees
        for tree in (args.baseline, here):
            measure(tree, CASES[case])
    rates = {(case, side): [] for case in cases for side in ("baseline", "this")}
    for _ in range(args.repeats):
        for case in cases:
            for side, tree in (("baseline", args.baseline), ("this", here)):
                rates[case, side].append(measure(tree, CASES[case]))
    print(f"load average after: {os.getloadavg()}")
    print(f"{'case':14s} {'baseline best':>26s} {'this tree best':>26s}  {'best / best':>11s}  "
          f"{'baseline median':>26s} {'this tree median':>26s}  paired ratio median")
    for case in cases:
        b, t = rates[case, "baseline"], rates[case, "this"]
        paired = statistics.median(y / x for x, y in zip(b, t))  # neighbours in time share the machine's state
        print(f"{case:14s} {shown(case, max(b)):>26s} {shown(case, max(t)):>26s}  {max(t) / max(b):10.2f}x  "
              f"{shown(case, statistics.median(b)):>26s} {shown(case, statistics.median(t)):>26s}  {paired:.2f}x")

if __name__ == "__main__":
    main()
