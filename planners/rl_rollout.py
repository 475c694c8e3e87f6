"""The ``rl`` planner's single-launch rollout, compiled with numba.

One launch is rolled out ~100 control steps deep; in :func:`planners.rl.rollout` every step is a few
dozen numpy calls on (1, k) arrays (RK4: four :func:`perchbench.dynamics.derivative` calls, the SVD
projection, the MLP), ~100 us of interpreter overhead per step. This module runs the same equations as
one compiled loop (a few us per step):

* dynamics: :func:`perchbench.compiled_dynamics.step_one` (:func:`perchbench.dynamics.step` for one
  vehicle: Euler or RK4, R projected onto SO(3) by the SVD polar factor);
* the policy: :mod:`perchbench.learning.numpy_policy` (observation scaling, three linear layers with ReLU,
  ``T_min + (tanh z + 1)/2 (T_max - T_min)``);
* the episode ends as in :func:`planners.rl.rollout` (contact when x crosses the perch point's x; floor,
  box, spin; timeout), and the crossing state is found inside the crossing step by the same secant
  iteration as :func:`planners.rl.crossing_state`.

``tests/test_rl_planner.py`` checks the compiled rollout against the numpy one to 1e-10. Compiled
functions are cached on disk (``cache=True``); :func:`warm_up` compiles them (seconds, the first time
only) so that the planner's ``setup`` and not its first plan pays for it. Where numba cannot be
imported, ``AVAILABLE`` is false and :mod:`planners.rl` uses the numpy rollout.
"""

from __future__ import annotations

import numpy as np

from perchbench.kernels import AVAILABLE, OUTCOME_CODES, crossing_one, model_arrays, rollout_one

class CompiledRollout:
    """A policy and a vehicle model packed for :func:`rollout_one` (arrays contiguous, float64)."""

    def __init__(self, weights: list[tuple[np.ndarray, np.ndarray]], vehicle, env: dict, limits=None):
        if len(weights) != 3:
            raise ValueError(f"the compiled rollout needs a 3-layer policy, got {len(weights)} layers")
        (w1, b1), (w2, b2), (w3, b3) = [(np.ascontiguousarray(np.asarray(w, float).T), np.asarray(b, float))
                                        for w, b in weights]
        self.weights = (w1, b1, w2, b2, w3, b3)
        self.model = model_arrays(vehicle)
        self.limits = (float(vehicle.thrust_min_n), float(vehicle.thrust_max_n))
        self.dt = float(env["dt_s"])
        self.rk4 = env["integrator"] == "rk4"
        self.box = (float(env.get("box_x_min", -3.0)), float(env.get("box_yz_max", 1.6)),
                    float(env.get("max_body_rate_radps", 30.0)))
        # planning margins (planners.rl.PlanningLimits): command range, |Omega| and |dOmega/dt| bounds, on/off
        lo, hi = self.limits
        if limits is not None and limits.active:
            margin, rate, accel = limits.as_tuple()
            self.margins = np.array([lo + margin * (hi - lo), hi - margin * (hi - lo), rate, accel, 1.0])
        else:
            self.margins = np.array([lo, hi, np.inf, np.inf, 0.0])
        self.alloc_inv = np.ascontiguousarray(vehicle.inverse_allocation_matrix, dtype=float)

    def run(self, x0: np.ndarray, perch: np.ndarray, floor_z: float, max_time_s: float):
        """Rollout from x0 (22,). Returns (states (k+2, 22), commands (k+1, 4), outcome str, k, fraction)."""
        n_steps = int(np.ceil(max_time_s / self.dt))
        states = np.empty((n_steps + 1, 22))
        commands = np.empty((n_steps, 4))
        code, k, frac = rollout_one(np.ascontiguousarray(x0, dtype=float), np.asarray(perch, float), *self.weights,
                                    *self.limits, self.dt, self.rk4, n_steps, float(floor_z), *self.box, *self.model,
                                    states, commands, self.margins, self.alloc_inv)
        return states[: k + 2], commands[: k + 1], OUTCOME_CODES[code], int(k), float(frac)

    def crossing(self, x_k: np.ndarray, u_k: np.ndarray, frac: float, wall_x: float):
        """The state on the wall inside the step from x_k; see :func:`crossing_one`."""
        xc, s = crossing_one(np.ascontiguousarray(x_k), np.ascontiguousarray(u_k), self.dt, self.rk4, float(frac),
                             float(wall_x), *self.model)
        return xc, float(s)


def warm_up(compiled: CompiledRollout) -> None:
    """Compile (or load from the cache) the kernels with a 2-step rollout from hover."""
    x0 = np.zeros(22)
    x0[0] = -1.0
    x0[6:15] = np.eye(3).reshape(9)
    compiled.run(x0, np.zeros(3), -10.0, 2 * compiled.dt)
    compiled.crossing(x0, np.zeros(4), 0.5, -1.0)
