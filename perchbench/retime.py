"""``--retime toppra``: a plan re-parameterised in time, as fast as the flown vehicle's collective thrust
allows and never faster than the plan, before it is tracked (``docs/retime.md``).

Path. The plan's own positions, parameterised by the plan's own time: ``q(s) = p_plan(s)``,
s in [0, T_plan], so ``q' = v_plan(s)``, ``q'' = a_plan(s)``, ``q''' = j_plan(s)`` exactly. (Not by arc
length: a plan that stops or turns back, e.g. a launch moving away from the wall, has a cusp where the
arc-length tangent flips and the curvature is unbounded; by plan time the path is as smooth as the plan.)

toppra (TOPP-RA). With ``x = sd^2`` (sd = ds/dt) and ``u = sdd`` on a grid ``0 = s_0 < ... < s_N = T_plan``
(every ``grid_step_s``, at least ``grid_min_points`` stages, and every break of a piecewise plan), u
constant over stage i and ``x_(i+1) = x_i + 2 D_i u_i`` (D_i = s_(i+1) - s_i), the flown motion has

    v = q' sd,    a = q' u + q'' x,    j = q''' sd^3 + 3 q'' sd u + q' sd du/ds,

and the constraints in toppra's canonical form ``F (a u + b x + c) <= g``, bounds on x:

* collective thrust ``|m (q' u + q'' x - g_vec)| <= F``, ``F = thrust_fraction * 4 thrust_max_n`` of the
  flown vehicle (``--vehicle``; the scenario's mass or thrust error is not known to the tracker either,
  so it is not known here): a = m q', b = m q'', c = (0, 0, m g). The ball is replaced by a polygon of
  ``polygon_sides`` sides *inscribed* in the disc it cuts from the plane ``c + span(q', q'')`` that the
  thrust vector moves in at that gridpoint (:func:`perchbench.toppra_path.make_disc_thrust_constraint`):
  the approximation errs on the safe side (never above F at a gridpoint, giving away at most a factor
  cos(pi / k) of the disc's radius), and it is imposed on both ends of every stage, so the thrust at a
  gridpoint is within F with the u of the stage before and of the stage after;
* path speed never above the plan's at the same point of the path: ``x <= 1`` (with s the plan's time,
  |q' sd| <= |v_plan| is sd <= 1), so a plan the vehicle can fly is left as it is and one it cannot is
  only slowed where it cannot;
* start: ``x_0 = 1``, the launch speed (the vehicle is launched with it; a launch slower than
  ``zero_speed_mps`` may start at any x, its velocity is ~0 either way, and takes the largest);
* end: ``0 <= x_N <= 1``: the contact speed is at most the plan's, the largest the vehicle can reach;
* optionally (``keep_terminal_s > 0``) ``x = 1`` on the plan's last ``keep_terminal_s`` seconds: the
  approach to the wall flown at the plan's own timing (its end velocity and acceleration, so the
  attitude the plan reaches the wall with, are kept).

toppra's backward pass gives the controllable sets K_i; the forward pass here takes the largest
controllable u at every stage (toppra's greedy pass, without its 0.01 % shrink of each x_(i+1), so that
``x_(i+1) = x_i + 2 D_i u_i`` holds exactly and the constraints hold for the (u, x) written out).

Smoothing (``smoothing_s > 0``). The optimum is bang-bang: u jumps where a constraint switches, so the
thrust direction jumps, which no vehicle can follow (its body rate is bounded; toppra's constraints are
second order). :func:`smooth_profile` averages x(s) over a centred window of ``smoothing_s`` (narrowed
to fit inside [0, T_plan], so x_0 and x_N are kept): where x is linear nothing changes, elsewhere the
averaged (u, x) is a blend of feasible ones at nearby s. If it still leaves the bound at a knot, toppra's
bound is tightened by the excess and the profile redone; see ``_SMOOTHING_EXCESS_MAX``.

Output. A :class:`~perchbench.trajectory.SampledTrajectory` with a knot at every gridpoint: time
``t_(i+1) = t_i + 2 D_i / (sd_i + sd_(i+1))`` (exact for constant u), position q(s_i) (on the plan's
path), velocity q' sd, acceleration q' u_k + q'' x with u_k the mean of the u of the stages either side
(a convex combination of two feasible values, so still within F at the knot), jerk from the formula
above with du/ds the central difference of those knot values, yaw the plan's at the same path point.
Between knots the degree-7 Hermite interpolant can exceed F slightly (measured in
``tests/test_retime.py`` and ``docs/retime.md``). The plan's own attitude, body-rate and thrust
references (``rl``'s rollout) belong to its timing: ``plan_references = "tilt"`` turns them with the
change of the thrust direction (:func:`_tilted_references`; unchanged where the timing is kept),
``"drop"`` leaves the trackers to flatness.

No parameterisation (the thrust limit below the weight, the launch speed not sustainable on the path,
no controllable path speed somewhere) raises :class:`~perchbench.errors.PlanFailed` ``"retime: ..."``:
the harness writes a ``plan_failed`` row with that reason.
"""

from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from perchbench.model import numpy_backend

from perchbench.config import load_defaults, merge_config
from perchbench.errors import PlanFailed, UserInputError
from perchbench.rotations import rotation_from_thrust_axis, tilt_to_thrust_axis, vee
from perchbench.toppra_path import (make_disc_thrust_constraint, make_speed_bound, plan_time_path_class,
                                    toppra_modules)
from perchbench.trajectory import SampledTrajectory, Trajectory
from perchbench.problem.vehicle import Vehicle

CONFIG_FILE = Path(__file__).with_name("retime.toml")
RETIME_METHODS = ("none", "toppra")
"""Values of ``--retime`` (``RunSpec.retime``)."""


@dataclass(frozen=True)
class RetimeConfig:
    """Parameters of :func:`retime_toppra`; defaults in ``retime.toml``, ``--set retime.KEY=VALUE``."""

    thrust_fraction: float
    grid_step_s: float
    grid_min_points: int
    polygon_sides: int
    zero_speed_mps: float
    keep_terminal_s: float
    plan_references: str
    smoothing_s: float

    @classmethod
    def from_overrides(cls, overrides: dict | None = None) -> "RetimeConfig":
        """The defaults of ``retime.toml`` updated by ``overrides`` (unknown keys, bad values: UserInputError)."""
        cfg = cls(**merge_config(load_defaults(CONFIG_FILE), overrides, "retime"))
        checks = (("thrust_fraction", 0 < cfg.thrust_fraction <= 1, "in (0, 1]"),
                  ("grid_step_s", cfg.grid_step_s > 0, "> 0"),
                  ("grid_min_points", cfg.grid_min_points >= 2, ">= 2"),
                  ("polygon_sides", cfg.polygon_sides >= 8, ">= 8"),
                  ("zero_speed_mps", cfg.zero_speed_mps >= 0, ">= 0"),
                  ("keep_terminal_s", cfg.keep_terminal_s >= 0, ">= 0"),
                  ("plan_references", cfg.plan_references in ("tilt", "drop"), "'tilt' or 'drop'"),
                  ("smoothing_s", cfg.smoothing_s >= 0, ">= 0"))
        for key, ok, rule in checks:
            if not ok:
                raise UserInputError(f"retime: parameter '{key}' must be {rule}, got {getattr(cfg, key)!r}")
        return cfg

    def to_dict(self) -> dict:
        return asdict(self)


_TIGHTEN_ITERATIONS = 4
_SMOOTHING_EXCESS_MAX = 0.02
"""While the smoothed profile exceeds the bound at a knot by at most this much (relative), toppra's
bound is tightened by the excess and the new optimum smoothed (at most _TIGHTEN_ITERATIONS times).
Beyond it (the plan's own acceleration jumps inside a window, where averaging the speed is no longer a
blend of feasible accelerations), or when the iterations run out, the unsmoothed optimum is used."""


def smooth_profile(s: np.ndarray, x: np.ndarray, u_knot: np.ndarray, width: float) -> tuple[np.ndarray, np.ndarray]:
    """The squared path speed x(s) averaged over a window of ``width`` (in s) centred on each knot, the
    window narrowed to fit inside [0, T] (so x(0) and x(T) are kept); u = dx/ds / 2 of the average.
    x is piecewise linear (stage u constant), so the average is exact; where x is linear over the
    window it is unchanged."""
    stage_u = np.diff(x) / (2.0 * np.diff(s))
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (x[:-1] + x[1:]) * np.diff(s))])

    def at(sigma):
        j = np.clip(np.searchsorted(s, sigma, side="right") - 1, 0, len(stage_u) - 1)
        tau = sigma - s[j]
        return x[j] + 2 * stage_u[j] * tau, cum[j] + x[j] * tau + stage_u[j] * tau * tau

    total = s[-1]
    h = np.minimum(np.minimum(0.5 * width, s), total - s)
    dh = np.where(0.5 * width <= np.minimum(s, total - s), 0.0, np.where(s < total - s, 1.0, -1.0))
    x_hi, c_hi = at(s + h)
    x_lo, c_lo = at(s - h)
    inside = h > 1e-12
    hh = np.where(inside, h, 1.0)
    x_s = np.where(inside, (c_hi - c_lo) / (2 * hh), x)
    dx = np.where(inside, (x_hi * (1 + dh) - x_lo * (1 - dh)) / (2 * hh) - dh * (c_hi - c_lo) / (2 * hh * hh), 2 * u_knot)
    return x_s, 0.5 * dx


def prepare() -> None:
    """Import toppra now (about 0.5 s, mostly matplotlib), so that the first retiming is not timed with it."""
    toppra_modules()
    logging.getLogger("toppra").setLevel(logging.ERROR)  # its per-call warnings would flood a run


def check_method(method: str) -> str:
    """``method`` if it is one of :data:`RETIME_METHODS`, else UserInputError."""
    if method not in RETIME_METHODS:
        raise UserInputError(f"unknown retime method '{method}'; allowed: {', '.join(RETIME_METHODS)}")
    return method


_K_SLACK = (0.0, 1e-9, 1e-7, 1e-5)
"""Relative (and absolute) widenings of the next controllable set tried in turn by the forward pass: the
backward pass puts the edge of K_i exactly where the extreme u reaches the edge of K_(i+1), which the LP
then misses by round-off. Only the controllable set is widened, never the thrust or speed rows, and
x_(i+1) is then put back inside K_(i+1) (u_i recomputed: a change of order 1e-9 / D_i)."""


_X_SHRINK = (1e-12, 1e-10, 1e-8)
"""Relative reductions of x_i tried when the stage LP at x_i is infeasible (x_i on the edge of the
feasible set, missed by round-off); u_(i-1) is recomputed (a change of order 1e-8 x / D)."""


def _stage(wrapper, i: int, cost: np.ndarray, x_i: float, lo: float, hi: float):
    """The stage-i LP at x = x_i with x_(i+1) in [lo, hi], widened in turn by _K_SLACK; None if infeasible."""
    for slack in _K_SLACK:
        var = wrapper.solve_stagewise_optim(i, None, cost, x_i, x_i, lo * (1 - slack) - slack, hi * (1 + slack) + slack)
        if not np.isnan(var[0]):
            return var
    return None


def _forward_pass(algo, controllable: np.ndarray, x0: float) -> tuple[np.ndarray, np.ndarray]:
    """(x (N + 1,), u (N,)): from x_0, the largest controllable u at every stage, x_(i+1) = x_i + 2 D_i u_i."""
    wrapper = algo.solver_wrapper
    deltas = np.asarray(wrapper.get_deltas(), float)
    n = len(deltas)
    x = np.empty(n + 1)
    u = np.empty(n)
    x[0] = x0
    cost = np.zeros(wrapper.get_no_vars())
    cost[1] = -1.0
    wrapper.setup_solver()
    for i in range(n):
        cost[0] = -2.0 * deltas[i]
        lo, hi = controllable[i + 1]
        var = _stage(wrapper, i, cost, x[i], lo, hi)
        if var is None and i > 0:
            # x_i exactly on the edge of the feasible set: the LP can miss it by round-off; step inside
            for shrink in _X_SHRINK:
                var = _stage(wrapper, i, cost, x[i] * (1 - shrink), lo, hi)
                if var is not None:
                    x[i] *= 1 - shrink
                    u[i - 1] = (x[i] - x[i - 1]) / (2.0 * deltas[i - 1])
                    break
        if var is None:
            wrapper.close_solver()
            raise PlanFailed(f"retime: no feasible path acceleration at stage {i} of {n} (numerical)")
        # back inside K_(i+1) (its upper edge can be the edge of the feasible set), u to match
        x[i + 1] = min(max(x[i] + 2.0 * deltas[i] * var[0], lo, 0.0), hi)
        u[i] = (x[i + 1] - x[i]) / (2.0 * deltas[i])
    wrapper.close_solver()
    return x, u


def _grid(trajectory: Trajectory, duration: float, cfg: RetimeConfig) -> np.ndarray:
    """Gridpoints in plan time: uniform (``grid_step_s``, at least ``grid_min_points`` stages) and every
    break of a piecewise polynomial plan (a SampledTrajectory's knots), so that where the timing is kept
    each output segment lies inside one plan segment and the degree-7 Hermite reproduces it exactly."""
    n = max(int(cfg.grid_min_points), int(math.ceil(duration / cfg.grid_step_s - 1e-9)))
    uniform = np.linspace(0.0, duration, n + 1)
    breaks = getattr(trajectory, "breaks_s", None)
    if breaks is None:
        return uniform
    breaks = np.asarray(breaks, float)
    step = duration / n
    near = np.min(np.abs(uniform[:, None] - breaks[None, :]), axis=1) < 0.25 * step
    near[[0, -1]] = False
    return np.unique(np.concatenate([uniform[~near], breaks]))


def retime_toppra(trajectory: Trajectory, vehicle: Vehicle, config: RetimeConfig | None = None) -> SampledTrajectory:
    """``trajectory``'s path, time-optimal under ``vehicle``'s collective thrust limit and never faster
    than ``trajectory`` (module docstring). Raises PlanFailed("retime: ...") when there is no such timing."""
    cfg = config or RetimeConfig.from_overrides()
    duration = float(trajectory.duration)
    if not (np.isfinite(duration) and duration > 0):
        raise PlanFailed(f"retime: plan duration {duration} s is not positive")
    m, g = vehicle.mass_kg, vehicle.gravity_mps2
    f_max = cfg.thrust_fraction * 4 * vehicle.thrust_max_n
    if not f_max > m * g:
        raise PlanFailed(f"retime: thrust bound {f_max:.4g} N (thrust_fraction {cfg.thrust_fraction:g} x 4 x "
                         f"{vehicle.thrust_max_n:g} N) does not exceed the weight {m * g:.4g} N")
    s = _grid(trajectory, duration, cfg)
    n = len(s) - 1
    plan = trajectory.sample(s)
    q1, q2, q3 = plan.velocity_mps, plan.acceleration_mps2, plan.jerk_mps3
    if not all(np.all(np.isfinite(a)) for a in (plan.position_m, q1, q2, q3)):
        raise PlanFailed("retime: the plan has non-finite samples")

    x_bounds = np.column_stack([np.zeros(n + 1), np.ones(n + 1)])
    if cfg.keep_terminal_s > 0:
        x_bounds[s >= duration - cfg.keep_terminal_s - 1e-12, 0] = 1.0
    x, u = _time_optimal(trajectory, s, q1, q2, x_bounds, f_max, vehicle, cfg)
    if cfg.smoothing_s > 0:
        x, u = _smoothed(trajectory, s, q1, q2, x_bounds, f_max, vehicle, cfg, x, u)
    return _output(s, plan, x, u, vehicle, cfg, trajectory.aim_point_m)


def _smoothed(trajectory, s, q1, q2, x_bounds, f_max, vehicle, cfg, x_opt, u_opt):
    """The optimum (x_opt, u_opt) smoothed by :func:`smooth_profile`, toppra's bound tightened while the
    average leaves F at a knot (module docstring); the optimum itself where that does not work out."""
    bound = f_max
    x_base, u_base = x_opt, u_opt
    for _ in range(_TIGHTEN_ITERATIONS):
        x, u = smooth_profile(s, x_base, u_base, cfg.smoothing_s)
        thrust = vehicle.mass_kg * np.linalg.norm(numpy_backend.specific_thrust(vehicle.gravity_vector, q1 * u[:, None] + q2 * x[:, None]), axis=1)
        over = float(np.max(thrust)) / f_max
        if over <= 1.0 + 1e-9:
            return x, u
        if over > 1.0 + _SMOOTHING_EXCESS_MAX:  # the plan's own acceleration jumps inside a window
            break
        bound *= (1.0 - 1e-7) / over
        try:
            x_base, u_base = _time_optimal(trajectory, s, q1, q2, x_bounds, bound, vehicle, cfg)
        except PlanFailed:  # e.g. the launch speed not sustainable under the tightened bound
            break
    return x_opt, u_opt


def _time_optimal(trajectory, s, q1, q2, x_bounds, f_max, vehicle, cfg):
    """toppra's time-optimal profile: (x (N + 1,), u at the knots (N + 1,))."""
    m, g = vehicle.mass_kg, vehicle.gravity_mps2
    duration = float(s[-1])
    prepare()
    toppra, abstract_path, _ = toppra_modules()
    path = plan_time_path_class(abstract_path)(trajectory)
    constraints = [make_disc_thrust_constraint(toppra, s, q1, q2, f_max, m, g, int(cfg.polygon_sides)),
                   make_speed_bound(toppra, x_bounds)]
    algo = toppra.algorithm.TOPPRA(constraints, path, gridpoints=s, solver_wrapper="seidel")
    controllable = algo.compute_controllable_sets(float(x_bounds[-1, 0]), 1.0)
    if np.isnan(controllable).any() or np.any(controllable[:, 1] < controllable[:, 0] - 1e-9):
        bad = int(np.flatnonzero(np.isnan(controllable).any(axis=1) | (controllable[:, 1] < controllable[:, 0] - 1e-9))[-1])
        what = ("the plan's last {:g} s cannot be flown at its own timing".format(cfg.keep_terminal_s)
                if x_bounds[bad, 0] > 0 else "no path speed keeps the thrust within the bound")
        raise PlanFailed(f"retime: {what} at plan time {s[bad]:.3f} of {duration:.3f} s "
                         f"(thrust bound {f_max:.4g} N)")
    launch_speed = float(np.linalg.norm(q1[0]))
    x_max0 = float(controllable[0, 1])
    if launch_speed > cfg.zero_speed_mps and x_max0 < 1.0 - 1e-5:  # (within 1e-5: toppra's own tolerance)
        raise PlanFailed(f"retime: the launch speed {launch_speed:.3g} m/s cannot be kept on the plan's path "
                         f"within the thrust bound {f_max:.4g} N (at most "
                         f"{math.sqrt(max(x_max0, 0.0)) * launch_speed:.3g} m/s)")
    x0 = min(1.0, x_max0)
    x, u = _forward_pass(algo, controllable, x0)
    n = len(u)
    u_knot = np.empty(n + 1)
    u_knot[0], u_knot[-1] = u[0], u[-1]
    u_knot[1:-1] = 0.5 * (u[:-1] + u[1:])
    return x, u_knot


def _output(s, plan, x, u_knot, vehicle, cfg, aim_point_m=None) -> SampledTrajectory:
    """The retimed SampledTrajectory from the profile (x, u) at the knots; it keeps the plan's
    ``aim_point_m`` (a re-timed path still ends where it aimed)."""
    q1, q2, q3 = plan.velocity_mps, plan.acceleration_mps2, plan.jerk_mps3
    sd = np.sqrt(x)
    speed_sum = sd[:-1] + sd[1:]
    if np.any(speed_sum <= 0):
        i = int(np.flatnonzero(speed_sum <= 0)[0])
        raise PlanFailed(f"retime: the path speed stays zero over a stage at plan time {s[i]:.3f} s")
    t = np.concatenate([[0.0], np.cumsum(2.0 * np.diff(s) / speed_sum)])
    du_ds = np.gradient(u_knot, s)
    vel = q1 * sd[:, None]
    acc = q1 * u_knot[:, None] + q2 * x[:, None]
    jerk = q3 * (sd ** 3)[:, None] + 3.0 * q2 * (sd * u_knot)[:, None] + q1 * (sd * du_ds)[:, None]
    refs = {}
    if cfg.plan_references == "tilt" and plan.attitude is not None:
        refs = _tilted_references(plan.attitude, plan.body_rate_radps, sd, t, acc, q2, vehicle)
    return SampledTrajectory(t, plan.position_m, vel, acc, jerk, yaw_rad=plan.yaw_rad, aim_point_m=aim_point_m, **refs)


def _tilted_references(attitude: np.ndarray, body_rate: np.ndarray | None, sd: np.ndarray, t: np.ndarray,
                       acc: np.ndarray, plan_acc: np.ndarray, vehicle: Vehicle) -> dict:
    """The plan's attitude references carried onto the retimed knots (``plan_references = "tilt"``).

    At each knot the plan's attitude at the same point of the path, turned by the smallest rotation Q
    that takes the plan's thrust direction there (along a_plan - g_vec) onto the retimed one (along
    a - g_vec): R = Q R_plan. Body rates ``w = R_plan^T W_Q + w_plan sd`` (from dR/dt = dQ/dt R_plan +
    Q dR_plan/ds sd), W_Q = vee(Q^T dQ/dt) by central differences of Q over the knots; collective thrust
    ``m |a - g_vec|`` of the flown vehicle. Where the timing is the plan's (sd = 1, u = 0) Q = I, and
    the attitude and rates are the plan's exactly."""
    force = numpy_backend.specific_thrust(vehicle.gravity_vector, acc)
    plan_force = numpy_backend.specific_thrust(vehicle.gravity_vector, plan_acc)
    frame = rotation_from_thrust_axis(plan_force / np.linalg.norm(plan_force, axis=1, keepdims=True),
                                      np.zeros(len(t)))
    q = tilt_to_thrust_axis(frame, force) @ np.swapaxes(frame, 1, 2)
    out = {"attitude": q @ attitude, "thrust_n": vehicle.mass_kg * np.linalg.norm(force, axis=1)}
    if body_rate is not None:
        w_q = vee(np.swapaxes(q, 1, 2) @ np.gradient(q, t, axis=0))
        out["body_rate_radps"] = np.einsum("kji,kj->ki", attitude, w_q) + body_rate * sd[:, None]
    return out
