"""The ``rl`` planner's single-launch rollout: the policy and the planning model packed for the compiled
kernels :func:`perchbench.kernels.rollout_one` and :func:`perchbench.kernels.crossing_one`.

The model step is :func:`perchbench.model.numba_backend.step_one` (the equations of
:mod:`perchbench.model.equations`, Euler or RK4, R projected onto SO(3)); the policy is three linear
layers with ReLU and ``T = T_min + (tanh z + 1)/2 (T_max - T_min)``; the episode ends by the rules of
:mod:`perchbench.problem.task` (contact when x crosses the wall, by default the aim point's x; floor, box, spin;
timeout), and the crossing state is found inside the crossing step by secant iterations on the model.
:func:`warm_up` compiles the kernels (seconds, the first time only; cached on disk) so that the
planner's ``setup`` and not its first plan pays for it.
"""

from __future__ import annotations

import numpy as np

from perchbench.kernels import crossing_one, rollout_one
from perchbench.problem.task import OBS_SIZE, TRAINING_BOUNDS, Bounds, Outcome


class CompiledRollout:
    """A policy and a vehicle model packed for :func:`perchbench.kernels.rollout_one` (float64, contiguous).

    Args:
        weights: the policy's three (W, b) layers, W of shape (out, in).
        vehicle: the planning model.
        env: the policy's environment metadata (control period, integrator, box).
        limits: the planning margins (:class:`perchbench.command_limits.PlanningLimits`) or None.
        dt_s: the control period (s): each command is held this long, one integrator step; None: the
            period the policy was trained at (``env["dt_s"]``).
        up: world up (3,) in the frame the rollout flies in (a surface's,
            :attr:`perchbench.problem.surface.Surface.up_in_frame`): the model's gravity is ``-g up`` and
            the floor a height along ``up``; None: the world's frame (the wall's). A surface-conditioned
            policy (its first layer takes more than the state's 18 numbers) observes ``up`` after them
            (``condition``); a wall policy observes the state alone.
    """

    def __init__(self, weights: list[tuple[np.ndarray, np.ndarray]], vehicle, env: dict, limits=None,
                 dt_s: float | None = None, up: np.ndarray | None = None):
        if len(weights) != 3:
            raise ValueError(f"the rollout needs a 3-layer policy, got {len(weights)} layers")
        self.weights = tuple(a for w, b in weights for a in (np.ascontiguousarray(np.asarray(w, float).T),
                                                                np.ascontiguousarray(b, dtype=float)))
        self.model = vehicle.model_parameters
        self.up = (0.0, 0.0, 1.0)
        if up is not None and not np.array_equal(up, self.up):
            self.up = tuple(float(c) for c in up)
            g = float(np.linalg.norm(self.model.gravity_mps2))
            self.model = self.model._replace(gravity_mps2=np.array([-g * c + 0.0 for c in self.up]))
        conditioned = self.weights[0].shape[0] > OBS_SIZE
        self.condition = np.array(self.up if conditioned else (), dtype=float)
        self.lo, self.hi = float(vehicle.thrust_min_n), float(vehicle.thrust_max_n)
        self.dt = float(env["dt_s"] if dt_s is None else dt_s)
        self.rk4 = env["integrator"] == "rk4"
        default = TRAINING_BOUNDS
        self.box = (float(env.get("box_x_min", default.x_min_m)), float(env.get("box_yz_max", default.yz_half_width_m)),
                    float(env.get("max_body_rate_radps", default.body_rate_max_radps)))
        lo, hi = self.lo, self.hi
        if limits is not None and limits.active:
            margin, rate, accel = limits.as_tuple()
            self.margins = np.array([lo + margin * (hi - lo), hi - margin * (hi - lo), rate, accel, 1.0])
        else:
            self.margins = np.array([lo, hi, np.inf, np.inf, 0.0])

    def run(self, x0: np.ndarray, aim: np.ndarray, floor_z: float, max_time_s: float, wall_x: float | None = None,
            trim: tuple[float, float] = (0.0, 0.0)):
        """Rollout from x0 (22,) aiming at ``aim`` (3,) until it crosses the wall ``x = wall_x`` (None: the
        aim point's x, as in training), with the pitch trim ``trim`` = (alpha rad/s^2, within distance m of
        the wall; :func:`perchbench.kernels.pitch_trim_one`); ``floor_z`` the floor's height along ``up``
        in the rollout's frame. Returns (states (k+2, 22), commands (k+1, 4), outcome name, k, crossing
        fraction)."""
        n_steps = int(np.ceil(max_time_s / self.dt))
        states = np.empty((n_steps + 1, 22))
        commands = np.empty((n_steps, 4))
        bounds = Bounds(float(floor_z), *self.box)
        aim = np.ascontiguousarray(aim, dtype=float)
        wall = float(aim[0]) if wall_x is None else float(wall_x)
        code, k, frac = rollout_one(np.ascontiguousarray(x0, dtype=float), aim, wall,
                                    (float(trim[0]), float(trim[1])), self.weights, self.lo, self.hi, self.dt,
                                    self.rk4, n_steps, bounds, self.model,
                                    self.margins, states, commands, self.condition, self.up)
        return states[: k + 2], commands[: k + 1], Outcome(code).label, int(k), float(frac)

    def crossing(self, x_k: np.ndarray, u_k: np.ndarray, frac: float, wall_x: float):
        """The state on the wall inside the step from x_k and the step fraction; see
        :func:`perchbench.kernels.crossing_one`."""
        xc, s = crossing_one(np.ascontiguousarray(x_k, dtype=float), np.ascontiguousarray(u_k, dtype=float), self.dt,
                             self.rk4, float(frac), float(wall_x), self.model)
        return xc, float(s)


def warm_up(compiled: CompiledRollout) -> None:
    """Compile (or load from the cache) the kernels with a 2-step rollout from hover."""
    x0 = np.zeros(22)
    x0[0] = -1.0
    x0[6:15] = np.eye(3).reshape(9)
    compiled.run(x0, np.zeros(3), -10.0, 2 * compiled.dt)
    compiled.crossing(x0, np.zeros(4), 0.5, -1.0)


def is_compiled() -> bool:
    """Whether the rollout kernels have fresh machine code on disk (else the first plan compiles them)."""
    from perchbench.model.compile import is_cached

    return is_cached(rollout_one) and is_cached(crossing_one)
