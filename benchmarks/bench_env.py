"""Vehicle-steps per second of the batched torch perching environment with the policy in the loop.

    python benchmarks/bench_env.py [--batch 4096] [--steps 200] [--threads 1]

Each step: actor forward (sampling, as in training), environment transition (RK4 at the policy's 10 ms,
reward, episode ends, resets). Prints the median over 5 repeats.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from perchbench.learning.env import EnvConfig, PerchEnv, action_from_thrust
from perchbench.learning.networks import Actor
from perchbench.problem.vehicle import load_vehicle


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--integrator", default="rk4")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    vehicle = load_vehicle("default")
    env = PerchEnv(vehicle, args.batch, EnvConfig(integrator=args.integrator), seed=0)
    actor = Actor(action_from_thrust(vehicle.hover_thrust_n / 4, 0.0, vehicle.thrust_max_n))
    gen = torch.Generator().manual_seed(0)
    rates = []
    with torch.inference_mode():
        obs = env.reset()
        for _ in range(10):
            obs, *_ = env.step(actor.sample(obs, gen)[0])
        for _ in range(5):
            t0 = time.perf_counter()
            for _ in range(args.steps):
                z, _ = actor.sample(obs, gen)
                obs, *_ = env.step(z)
            rates.append(args.batch * args.steps / (time.perf_counter() - t0))
    print(f"batch {args.batch}, {args.integrator}, {args.threads} thread(s): "
          f"{np.median(rates) / 1e6:.3f} M vehicle-steps/s (median of 5; min {min(rates) / 1e6:.3f}, max {max(rates) / 1e6:.3f})")


if __name__ == "__main__":
    main()
