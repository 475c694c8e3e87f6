"""``rl``: the paper's RL planner (Sections II-C and III). The trained policy, which commands the four
motor thrusts, is rolled out deterministically (mean action) in the nominal model from the launch state
until the centre of mass crosses the wall; the rollout is the plan.

The rollout uses :func:`perchbench.dynamics.step` with the control period and integrator the policy was
trained with (its file's metadata, ``env.dt_s`` and ``env.integrator``), motors starting at hover
thrust as in training. Every control step is one knot of a :class:`~perchbench.trajectory.SampledTrajectory`:

* position and velocity of the rollout;
* acceleration from the model, ``a = R e3 T / m + g`` (not by differentiating positions), with T the
  knot's collective thrust: the mean of the commands held over the steps before and after the knot;
* jerk from the body rates and the thrust rate, ``j = R (Omega x e3) T / m + R e3 dT/dt / m``, with
  ``dT/dt`` the change of the commanded collective thrust across the knot over one step;
* the attitude, body rates and collective thrust the rollout assumed (Stage III trackers use them).

The last knot is the wall crossing, integrated with the model inside the step that crosses (the knot
before it is dropped when the crossing falls in the first half of a step, so that no segment is much
shorter than a step). A rollout that hits the floor, leaves the box, spins up, times out, or whose
contact misses the success criteria in ``rl.toml`` raises :class:`~perchbench.planning.PlanFailed`.
No torch: the policy runs through :mod:`perchbench.learning.numpy_policy`.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from functools import lru_cache
from pathlib import Path

import numpy as np

from perchbench.config import POSITIVE, Range
from perchbench.dynamics import State, step
from perchbench.errors import UserInputError
from perchbench.launches import Launch
from perchbench.learning.numpy_policy import observation_np, thrust_from_action_np
from perchbench.learning.policy_file import PolicyFile, check_vehicle, load_policy
from perchbench.planning import PlanFailed, Planner
from perchbench.rotations import pitch_deg, thrust_axis_heading
from perchbench.trajectory import SampledTrajectory
from perchbench.vehicle import vehicle_from_dict
from planners import rl_rollout

SHIPPED_POLICY = Path(__file__).with_name("rl_policy.npz")


@lru_cache(maxsize=8)
def _cached_policy(path: str, mtime: float) -> PolicyFile:
    return load_policy(path)


def resolve_policy(path_text: str, vehicle, warn: bool = True) -> tuple[PolicyFile, Path]:
    """The policy named by a config value ("" = the shipped one), checked against ``vehicle`` (warns
    unless ``warn`` is false)."""
    path = Path(path_text) if path_text else SHIPPED_POLICY
    mtime = path.stat().st_mtime if path.exists() else 0.0
    policy = _cached_policy(str(path), mtime)
    if warn:
        check_vehicle(policy, vehicle, path)
    return policy, path


def policy_vehicle(policy: PolicyFile, path: Path):
    """The vehicle a policy was trained for, from its metadata."""
    data = dict(policy.metadata["vehicle"])
    gravity = data.pop("gravity_mps2", None)
    vehicle = vehicle_from_dict(data, f"vehicle in the metadata of policy {path}")
    return vehicle if gravity is None else dataclasses.replace(vehicle, gravity_mps2=float(gravity))


@dataclasses.dataclass(frozen=True)
class PlanningLimits:
    """The planning margins a rollout keeps (the ``rl`` settings of the same names; SI).

    Attributes:
        thrust_margin: each motor command stays in ``[T_min + m span, T_max - m span]`` (fraction of the span).
        body_rate_max_radps: bound on |Omega| (inf: none).
        angular_acceleration_max_radps2: bound on |dOmega/dt| (inf: none).
    """

    thrust_margin: float = 0.0
    body_rate_max_radps: float = math.inf
    angular_acceleration_max_radps2: float = math.inf

    @property
    def active(self) -> bool:
        return (self.thrust_margin > 0 or math.isfinite(self.body_rate_max_radps)
                or math.isfinite(self.angular_acceleration_max_radps2))

    def as_tuple(self) -> tuple[float, float, float]:
        return (float(self.thrust_margin), float(self.body_rate_max_radps), float(self.angular_acceleration_max_radps2))


def trained_limits(env: dict) -> PlanningLimits:
    """The action limits a policy was trained under (its ``env`` metadata; none for older policies)."""
    rate = float(env.get("action_body_rate_max_radps", 0.0))
    accel = float(env.get("action_angular_acceleration_max_radps2", 0.0))
    return PlanningLimits(float(env.get("action_thrust_margin", 0.0)), rate if rate > 0 else math.inf,
                          accel if accel > 0 else math.inf)


def tighter(a: PlanningLimits, b: PlanningLimits) -> PlanningLimits:
    """Each margin at the stricter of ``a`` and ``b``."""
    return PlanningLimits(max(a.thrust_margin, b.thrust_margin), min(a.body_rate_max_radps, b.body_rate_max_radps),
                          min(a.angular_acceleration_max_radps2, b.angular_acceleration_max_radps2))


def limit_commands(vehicle, x: np.ndarray, u: np.ndarray, dt: float, limits: PlanningLimits) -> np.ndarray:
    """The policy's motor commands ``u`` (N, 4) in states ``x`` (N, 22), changed as little as this
    construction allows to keep the planning margins over the next step of length ``dt``.

    With the wrench ``[tau; T] = A u`` and ``dOmega = J^-1 (tau - Omega x J Omega)``:

    1. ``|dOmega| <= alpha_max`` (scaled down along itself);
    2. ``|Omega + dt dOmega| <= Omega_max``: where the one-step prediction leaves the ball, dOmega is
       replaced by the one that lands on its surface along the predicted direction, then 1. again;
    3. ``u = A^-1 [J dOmega + Omega x J Omega; T]`` (the collective thrust is kept), clipped to the
       thrust margin.

    The clip of step 3 can undo a little of 1. and 2. when a motor saturates; with the margins off
    (``limits.active`` false) this is the identity.
    """
    lo = vehicle.thrust_min_n + limits.thrust_margin * (vehicle.thrust_max_n - vehicle.thrust_min_n)
    hi = vehicle.thrust_max_n - limits.thrust_margin * (vehicle.thrust_max_n - vehicle.thrust_min_n)
    rate_max, accel_max = limits.body_rate_max_radps, limits.angular_acceleration_max_radps2
    if math.isfinite(rate_max) or math.isfinite(accel_max):
        wrench = u @ vehicle.allocation_matrix.T
        omega = x[:, 15:18]
        j = vehicle.inertia_kgm2
        gyro = np.cross(omega, omega @ j.T)
        accel = (wrench[:, 0:3] - gyro) @ vehicle.inverse_inertia_kgm2.T

        def cap(a):
            norm = np.linalg.norm(a, axis=1, keepdims=True)
            return a * np.minimum(1.0, accel_max / np.maximum(norm, 1e-300))

        accel = cap(accel)
        ahead = omega + dt * accel
        speed = np.linalg.norm(ahead, axis=1, keepdims=True)
        over = speed > rate_max
        accel = np.where(over, cap((ahead * (rate_max / np.maximum(speed, 1e-300)) - omega) / dt), accel)
        wrench = np.concatenate([accel @ j.T + gyro, wrench[:, 3:4]], axis=1)
        u = wrench @ vehicle.inverse_allocation_matrix.T
    return np.clip(u, lo, hi)


def rollout(policy: PolicyFile, vehicle, target, state0: np.ndarray, max_time_s: float, box: dict | None = None,
            aim: np.ndarray | None = None, limits: PlanningLimits = PlanningLimits()):
    """Deterministic rollout of ``policy`` from flat states (N, 22) in the nominal model.

    ``aim`` (3,) or (N, 3): the point the policy is told to perch at (default the target's perch
    point); its x must be the wall's. ``limits``: the planning margins the commands are held to
    (:func:`limit_commands`).

    Returns (states (K+1, N, 22), commands (K, N, 4), outcome (N,) str, crossing step (N,) int, fraction (N,)).
    Vehicles stop being integrated after their episode ended (their states are then frozen).
    """
    env = policy.env
    dt, integ = float(env["dt_s"]), env["integrator"]
    box = box or env
    net = policy.numpy_policy()
    perch = np.asarray(target.point_m if aim is None else aim, dtype=float)
    lo, hi = vehicle.thrust_min_n, vehicle.thrust_max_n
    n = state0.shape[0]
    x = state0.copy()
    states, commands = [x.copy()], []
    outcome = np.array(["running"] * n, dtype=object)
    cross_k = np.full(n, -1)
    frac = np.zeros(n)
    active = np.ones(n, dtype=bool)
    n_steps = int(math.ceil(max_time_s / dt))
    floor_z = target.floor_z_m
    for k in range(n_steps):
        u = thrust_from_action_np(net.mean_action(observation_np(x, perch)), lo, hi)
        if limits.active:
            u = limit_commands(vehicle, x, u, dt, limits)
        x_new = step(vehicle, State(x), u, dt, integ).array
        wall = perch[..., 0]
        crossed = active & (x[:, 0] < wall) & (x_new[:, 0] >= wall)
        bad = active & ~crossed & (~np.all(np.isfinite(x_new), axis=1) | (x_new[:, 2] <= floor_z)
                                   | (x_new[:, 0] < float(box.get("box_x_min", -3.0)))
                                   | np.any(np.abs(x_new[:, 1:3] - perch[..., 1:3]) > float(box.get("box_yz_max", 1.6)), axis=1)
                                   | (np.linalg.norm(x_new[:, 15:18], axis=1) > float(box.get("max_body_rate_radps", 30.0))))
        for i in np.flatnonzero(crossed):
            outcome[i], cross_k[i] = "contact", k
            frac[i] = (np.broadcast_to(wall, (n,))[i] - x[i, 0]) / (x_new[i, 0] - x[i, 0])
        for i in np.flatnonzero(bad):
            xi = x_new[i]
            outcome[i] = ("floor" if xi[2] <= floor_z else "diverged")
        commands.append(u)
        x_new[~active] = x[~active]
        active &= ~(crossed | bad)
        states.append(x_new.copy())
        x = x_new
        if not active.any():
            break
    outcome[active] = "timeout"
    return np.array(states), np.array(commands), outcome, cross_k, frac


def crossing_state(vehicle, x_k: np.ndarray, u_k: np.ndarray, dt: float, integrator: str, frac: float,
                   wall_x: float) -> tuple[np.ndarray, float]:
    """The state on the wall inside step k, integrated with the model from ``x_k`` (22,) under ``u_k`` for
    ``s dt``; ``s`` starts from the linear-interpolation fraction and is refined by secant steps so that
    the crossing is consistent with the model (linear interpolation of p is off by ~a dt^2 / 8, which a
    Hermite segment of a few ms turns into km/s^3 of jerk)."""
    def at(s):
        return step(vehicle, State(x_k[None]), u_k[None], s * dt, integrator).array[0]
    s0, s1 = max(frac, 1e-6), min(1.0, max(frac, 1e-6) * 1.01 + 1e-4)
    f0, f1 = at(s0)[0] - wall_x, at(s1)[0] - wall_x
    for _ in range(4):
        if abs(f1) < 1e-12 or f1 == f0:
            break
        s0, s1, f0 = s1, float(np.clip(s1 - f1 * (s1 - s0) / (f1 - f0), 1e-6, 1.0)), f1
        f1 = at(s1)[0] - wall_x
    xc = at(s1)
    xc[0] = wall_x
    return xc, s1


def trajectory_from_rollout(vehicle, dt: float, integrator: str, states: np.ndarray, commands: np.ndarray,
                            k_cross: int, frac: float, wall_x: float = 0.0,
                            crossing: tuple[np.ndarray, float] | None = None) -> tuple[SampledTrajectory, np.ndarray]:
    """Knots 0..k_cross and the crossing of one vehicle's rollout (states (K+1, 22), commands (K, 4)).

    The commands are held over each step, so the model's acceleration jumps at every knot; a knot takes
    the mean of the collective thrusts on either side, ``T_k = (T_cmd[k-1] + T_cmd[k]) / 2``, and the
    thrust rate ``(T_cmd[k] - T_cmd[k-1]) / dt`` (at the first knot the command, rate 0). On the crossing
    knot (inside a step) the thrust is that step's command, rate 0. ``crossing``: the crossing state and
    step fraction when already known (the compiled rollout finds them), else :func:`crossing_state`.
    """
    if crossing is None:
        crossing = crossing_state(vehicle, states[k_cross], commands[k_cross], dt, integrator, frac, wall_x)
    xc, s = crossing
    # drop the knot before the crossing when the crossing falls early in the step: no segment much
    # shorter than a step
    keep = k_cross + 1 if (s >= 0.5 or k_cross == 0) else k_cross
    xs = np.concatenate([states[:keep], xc[None]], axis=0)
    t = np.concatenate([dt * np.arange(keep), [dt * (k_cross + s)]])
    t_cmd = commands[: k_cross + 1].sum(axis=1)
    thrust = np.empty(keep + 1)
    t_rate = np.zeros(keep + 1)
    thrust[0] = t_cmd[0]
    if keep > 1:
        thrust[1:keep] = 0.5 * (t_cmd[0:keep - 1] + t_cmd[1:keep])
        t_rate[1:keep] = (t_cmd[1:keep] - t_cmd[0:keep - 1]) / dt
    thrust[keep] = t_cmd[k_cross]
    rot = xs[:, 6:15].reshape(-1, 3, 3)
    omega = xs[:, 15:18]
    m = vehicle.mass_kg
    bz = rot[:, :, 2]
    acc = bz * (thrust / m)[:, None] + vehicle.gravity_vector
    bz_dot = np.einsum("kij,kj->ki", rot, np.cross(omega, np.array([0.0, 0.0, 1.0])))
    jerk = bz_dot * (thrust / m)[:, None] + bz * (t_rate / m)[:, None]
    yaw = np.unwrap(thrust_axis_heading(rot))
    traj = SampledTrajectory(t, xs[:, 0:3], xs[:, 3:6], acc, jerk, yaw_rad=yaw, attitude=rot,
                             body_rate_radps=omega, thrust_n=thrust)
    return traj, xc


class RLPlanner(Planner):
    """The trained policy's deterministic rollout in the nominal model (parameters in ``rl.toml``)."""

    name = "rl"
    config_file = Path(__file__).with_name("rl.toml")
    config_ranges = {"aim_corrections": Range(0, 100), "max_time_s": Range(1e-3, 1e3), "contact_error_max_cm": POSITIVE,
                     "pitch_error_max_deg": Range(0.0, 180.0, low_open=True), "normal_speed_max_mps": POSITIVE}

    def __init__(self, vehicle, target, config=None):
        super().__init__(vehicle, target, config)
        self._rollout_mode()
        resolve_policy(str(self.config["policy"]), vehicle, warn=False)  # a bad file fails before any work
        self.planning_limits()  # bad margins are one-line errors before any work

    def needs_compiling(self) -> bool:
        from perchbench.kernels import cache_is_warm
        return bool(self.config["compiled"]) and rl_rollout.AVAILABLE and not cache_is_warm("rollout_one")

    def _rollout_mode(self) -> str:
        mode = str(self.config["rollout_vehicle"])
        if mode not in ("policy", "run"):
            raise UserInputError(f"planner 'rl': parameter 'rollout_vehicle' must be 'policy' or 'run', got {mode!r}")
        return mode

    def setup(self) -> None:
        mode = self._rollout_mode()
        self.policy, self.policy_path = resolve_policy(str(self.config["policy"]), self.vehicle, warn=mode == "run")
        self.model_vehicle = policy_vehicle(self.policy, self.policy_path) if mode == "policy" else self.vehicle
        other_vehicle = self.model_vehicle != self.vehicle
        lag = float(self.config["model_motor_time_constant_s"])
        if lag > 0:
            self.model_vehicle = self.model_vehicle.scaled(motor_time_constant_s=lag)
        self.limits = self.planning_limits()
        self._compiled = None
        if bool(self.config["compiled"]) and rl_rollout.AVAILABLE and len(self.policy.weights) == 3:
            self._compiled = rl_rollout.CompiledRollout(self.policy.weights, self.model_vehicle, self.policy.env,
                                                        self.limits)
            rl_rollout.warm_up(self._compiled)
        if other_vehicle:
            warnings.warn(f"planner 'rl': the plans are the policy's rollouts on its own vehicle "
                          f"'{self.model_vehicle.name}', flown on '{self.vehicle.name}'; --retime toppra fits "
                          "them to the flown vehicle's thrust limits", UserWarning, stacklevel=2)

    def _ensure(self) -> None:
        if not hasattr(self, "policy"):
            self.setup()

    def planning_limits(self) -> PlanningLimits:
        """The margins of ``rl.toml`` for the rollout vehicle (settings checked here, one-line errors), each
    at least as strict as the action limits the policy was trained under (``trained_limits``)."""
        c = self.config
        where = "planner 'rl'"
        margin = float(c["thrust_margin"])
        if not 0 <= margin < 0.5:
            raise UserInputError(f"{where}: thrust_margin must be in [0, 0.5), got {c['thrust_margin']}")
        rate = float(c["body_rate_max_radps"])
        if not (math.isfinite(rate) and rate > 0):
            raise UserInputError(f"{where}: body_rate_max_radps must be a positive number, got {c['body_rate_max_radps']}")
        accel = float(c["angular_acceleration_max_radps2"])
        if not (math.isfinite(accel) and accel >= 0):
            raise UserInputError(f"{where}: angular_acceleration_max_radps2 must be >= 0 (rad/s^2; 0: no limit), "
                                 f"got {c['angular_acceleration_max_radps2']}")
        lag = float(c["model_motor_time_constant_s"])
        if not (math.isfinite(lag) and lag >= 0):
            raise UserInputError(f"{where}: model_motor_time_constant_s must be >= 0 (s), got {c['model_motor_time_constant_s']}")
        vehicle = getattr(self, "model_vehicle", self.vehicle)
        limits = PlanningLimits(margin, min(rate, vehicle.body_rate_max_radps), accel if accel > 0 else math.inf)
        return limits if not hasattr(self, "policy") else tighter(limits, trained_limits(self.policy.env))

    def _initial_state(self, launches: list[Launch]) -> np.ndarray:
        x0 = np.zeros((len(launches), 22))
        for i, la in enumerate(launches):
            x0[i, 0:3], x0[i, 3:6] = la.position_m, la.velocity_mps
            x0[i, 6:15], x0[i, 15:18] = np.asarray(la.rotation).reshape(9), la.body_rate_radps
        x0[:, 18:22] = self.model_vehicle.hover_thrust_n / 4
        return x0

    def _rollout_one(self, x0: np.ndarray, aim: np.ndarray):
        """One rollout aiming at ``aim``: (outcome, crossing state or None, a function building its trajectory)."""
        dt, integ = float(self.policy.env["dt_s"]), self.policy.env["integrator"]
        wall_x = float(self.target.point_m[0])
        max_time = float(self.config["max_time_s"])
        if self._compiled is not None:
            states, commands, outcome, k_cross, frac = self._compiled.run(x0, aim, self.target.floor_z_m, max_time)
            if outcome != "contact":
                return outcome, None, None
            crossing = self._compiled.crossing(states[k_cross], commands[k_cross], frac, wall_x)
            return outcome, crossing[0], lambda: trajectory_from_rollout(
                self.model_vehicle, dt, integ, states, commands, k_cross, frac, wall_x, crossing=crossing)[0]
        states, commands, outcome, k_cross, frac = rollout(self.policy, self.model_vehicle, self.target, x0[None],
                                                           max_time, aim=aim, limits=self.limits)
        if outcome[0] != "contact":
            return str(outcome[0]), None, None
        k, f = int(k_cross[0]), float(frac[0])
        crossing = crossing_state(self.model_vehicle, states[k, 0], commands[k, 0], dt, integ, f, wall_x)
        return "contact", crossing[0], lambda: trajectory_from_rollout(
            self.model_vehicle, dt, integ, states[:, 0], commands[:, 0], k, f, wall_x, crossing=crossing)[0]

    def plan(self, launch: Launch) -> SampledTrajectory:
        """The policy's rollout from ``launch``, re-aimed ``aim_corrections`` times (see rl.toml)."""
        self._ensure()
        x0 = self._initial_state([launch])[0]
        perch = np.asarray(self.target.point_m, dtype=float)
        aim = perch.copy()
        outcome, xc, build = self._rollout_one(x0, aim)
        if xc is None:
            raise PlanFailed(f"policy rollout ended with {outcome} before reaching the wall")
        best_aim, miss = aim.copy(), xc[1:3] - perch[1:3]
        for _ in range(int(self.config["aim_corrections"])):
            aim[1:3] -= miss
            _, x2, build2 = self._rollout_one(x0, aim)
            if x2 is None or np.hypot(*(x2[1:3] - perch[1:3])) >= np.hypot(*miss):
                break  # keep the best rollout so far
            xc, build, best_aim, miss = x2, build2, aim.copy(), x2[1:3] - perch[1:3]
        err_cm = 100 * float(np.hypot(*miss))
        pitch = float(pitch_deg(xc[6:15].reshape(3, 3)))
        if err_cm > self.config["contact_error_max_cm"]:
            raise PlanFailed(f"policy rollout misses the perch point by {err_cm:.1f} cm")
        if abs(pitch - 90.0) > self.config["pitch_error_max_deg"]:
            raise PlanFailed(f"policy rollout reaches the wall at pitch {pitch:.1f} deg")
        if xc[3] > self.config["normal_speed_max_mps"]:
            raise PlanFailed(f"policy rollout hits the wall at {xc[3]:.2f} m/s")
        traj = build()
        traj.aim_point_m = best_aim
        return traj

    def plan_batch(self, launches: list[Launch]) -> list[SampledTrajectory | None]:
        """Plan many launches in batched rollouts (the numpy model), re-aimed like :meth:`plan`; None where
        no rollout perched. (The success criteria of ``rl.toml`` are not applied here.)"""
        self._ensure()
        n = len(launches)
        x0 = self._initial_state(launches)
        perch = np.asarray(self.target.point_m, dtype=float)
        aims = np.tile(perch, (n, 1))
        best: list[SampledTrajectory | None] = [None] * n
        best_err = np.full(n, np.inf)
        dt, integ = float(self.policy.env["dt_s"]), self.policy.env["integrator"]
        for _ in range(1 + int(self.config["aim_corrections"])):
            states, commands, outcome, k_cross, frac = rollout(self.policy, self.model_vehicle, self.target, x0,
                                                               float(self.config["max_time_s"]), aim=aims,
                                                               limits=self.limits)
            improved = np.zeros(n, dtype=bool)
            for i in range(n):
                if outcome[i] != "contact":
                    continue
                traj, xc = trajectory_from_rollout(self.model_vehicle, dt, integ, states[:, i], commands[:, i],
                                                   int(k_cross[i]), float(frac[i]), float(perch[0]))
                miss = xc[1:3] - perch[1:3]
                if np.hypot(*miss) < best_err[i]:
                    traj.aim_point_m = aims[i].copy()
                    best[i], best_err[i], improved[i] = traj, np.hypot(*miss), True
                    aims[i, 1:3] -= miss
            if not improved.any():
                break
        return best
