"""``rl``: the paper's RL planner (Sections II-C and III). The trained policy, which commands the four
motor thrusts, is rolled out deterministically (mean action) in the nominal model from the launch state
until the centre of mass crosses the wall; the rollout is the plan.

The rollout is compiled (:mod:`perchbench.planners.rl_rollout`: the model of :mod:`perchbench.model`)
with the integrator the policy was trained with and its control period (its file's metadata,
``env.integrator`` and ``env.dt_s``; ``rollout_period_s`` replaces the period), motors starting at
hover thrust as in training. Every control step is one knot of a
:class:`~perchbench.trajectory.SampledTrajectory`:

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

The policy is goal-conditioned (it observes its position relative to an aim point), which the planner uses
twice: a rollout that misses the perch point is rolled out again told to perch at (perch point - miss) in
y and z (``aim_corrections``); one that reaches the wall too fast (vehicles weaker than the one the policy
was trained for) is rolled out again told that the wall is ``brake_step_m`` nearer, so that it brakes
earlier, while the rollout still runs to the real wall (``brake_corrections``). The last
``pitch_trim_distance_m`` before the wall are rolled out again with a small constant pitch angular
acceleration added to the policy's commands, found by secant steps, so that the plan reaches the wall
upright (:meth:`RLPlanner._trim_pitch`). The rollout is held to the planning margins of ``rl.toml``;
where they keep it from the contact criteria it is made again as the policy was trained
(``margins_fallback``), and where that fails too, by a second policy (``fallback_policy``, at its own
``fallback_*`` margins), the same way. On a vehicle other than the one the policy was trained for, a
launch no rollout on the flown vehicle's model plans is planned on the policy's own vehicle, flown by
the tracker on the flown one (``policy_vehicle_fallback``). :meth:`RLPlanner.policy_aim` is the same
re-aim, braking and trim for the policy flying the motors itself, without the margins: the ``policy``
tracker calls it before each flight, on a planner whose rollout runs at the tracker's own rate.
On a surface other than the wall every rollout flies in the surface's frame
(:meth:`perchbench.problem.surface.Surface.to_frame`, about the perch point): there the surface is the
wall ``x = x*`` faced from ``x < x*`` and gravity is ``-g R_S^T e_z``, so "the wall", "y, z" and "pitch"
above are the surface, its in-plane axes u, v and the thrust axis's angle from the surface plane; the
rollout is turned back into the world for the plan (the model is equivariant under the turn, so the plan
is a flight of the world's model). A vertical surface of any heading is flown by the wall policies
(``policy``); any other by ``surface_policy``, a policy that observes world up in the surface's frame.
No torch: the policy's weights run in the compiled rollout.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from pathlib import Path

import numpy as np

from perchbench.command_limits import PlanningLimits, tighter, trained_limits
from perchbench.config import POSITIVE, Range, setting
from perchbench.errors import UserInputError
from perchbench.problem.launches import Launch
from perchbench.learning.policy_file import policy_vehicle, resolve_policy
from perchbench.model import numpy_backend
from perchbench.planning import PlanFailed, Planner
from perchbench.rotations import pitch_deg, thrust_axis_heading
from perchbench.trajectory import SampledTrajectory
from perchbench.planners import rl_rollout


@dataclasses.dataclass(frozen=True)
class RLSettings:
    """The settings of ``rl`` (defaults and units in ``rl.toml``). The planning margins (``thrust_margin``
    to ``model_motor_time_constant_s``) are checked by :meth:`RLPlanner.planning_limits`."""

    policy: str = setting()
    surface_policy: str = setting()
    fallback_policy: str = setting()
    rollout_vehicle: str = setting(choices=("policy", "run"))
    policy_vehicle_fallback: bool = setting()
    aim_corrections: int = setting(Range(0, 100))
    aim_tolerance_cm: float = setting(Range(0.0, 100.0))
    brake_corrections: int = setting(Range(0, 100))
    brake_above_mps: float = setting(POSITIVE)
    brake_step_m: float = setting(Range(0.0, 1.0, low_open=True))
    pitch_trim_distance_m: float = setting(Range(0.0, 1.0))
    pitch_tolerance_deg: float = setting(Range(0.0, 90.0))
    pitch_trim_iterations: int = setting(Range(0, 20))
    trim_aim_corrections: int = setting(Range(0, 20))
    trim_aim_tolerance_cm: float = setting(Range(0.0, 100.0))
    trim_distance_fractions: list[float] = setting(Range(0.0, 1.0, low_open=True), any_length=True)
    margins_fallback: bool = setting()
    max_time_s: float = setting(Range(1e-3, 1e3))
    contact_error_max_cm: float = setting(POSITIVE)
    pitch_error_max_deg: float = setting(Range(0.0, 180.0, low_open=True))
    normal_speed_max_mps: float = setting(POSITIVE)
    normal_speed_min_mps: float = setting(Range(0.0, 100.0))
    thrust_margin: float = setting()
    body_rate_max_radps: float = setting()
    angular_acceleration_max_radps2: float = setting()
    model_motor_time_constant_s: float = setting()
    fallback_thrust_margin: float = setting()
    fallback_body_rate_max_radps: float = setting()
    fallback_angular_acceleration_max_radps2: float = setting()
    rollout_period_s: float = setting(Range(0.0, 1.0))


FALLBACK_MARGINS = {"thrust_margin": "fallback_thrust_margin", "body_rate_max_radps": "fallback_body_rate_max_radps",
                    "angular_acceleration_max_radps2": "fallback_angular_acceleration_max_radps2"}
"""The planning margins of the fallback policy's planner: each setting takes the value of its ``fallback_*``."""

INITIAL_TRIM_RADPS2_PER_DEG = 13.0
"""First secant guess of the pitch trim over ``INITIAL_TRIM_DISTANCE_M``: rad/s^2 of trim per degree of pitch
error at the wall (the shipped policy within 8 cm of the wall: about 0.075 deg per rad/s^2). Over a stretch
d the guess is scaled by ``(INITIAL_TRIM_DISTANCE_M / d)^2``: a constant angular acceleration turns the
thrust axis by ``alpha t^2 / 2`` in the time t the stretch takes, about proportional to d."""

INITIAL_TRIM_DISTANCE_M = 0.08


def _or_else(plan, fallback, label: str) -> SampledTrajectory:
    """``plan()``, or where it raises PlanFailed ``fallback()`` (None: re-raise); PlanFailed with both
    reasons, the second under ``label``, where that fails too."""
    try:
        return plan()
    except PlanFailed as failed:
        if fallback is None:
            raise
        try:
            return fallback()
        except PlanFailed as also:
            raise PlanFailed(f"{failed}; {label}: {also}") from None


def _trim_pitch_result(alpha: float, distance_m: float) -> tuple[float, float] | None:
    """A trim as :meth:`RLPlanner.policy_aim` returns it: (alpha rad/s^2, distance m), or None for none."""
    return (float(alpha), float(distance_m)) if alpha != 0.0 else None


class _Rollout:
    """One rollout's states (K+1, 22), commands (K, 4), crossing step and crossing; called, its trajectory.
    ``before``: (states, commands) of the steps of an earlier rollout this one continues (or None);
    ``frame``: (surface, perch point) when the rollout flew in a surface's frame (None: the world's)."""

    def __init__(self, vehicle, dt, states, commands, k_cross, crossing, before=None, frame=None):
        self.vehicle, self.dt, self.k_cross, self.crossing = vehicle, dt, k_cross, crossing
        self._parts = (states, commands, before)
        self._frame = frame

    @property
    def states(self) -> np.ndarray:
        states, _, before = self._parts
        return states if before is None else np.concatenate([before[0], states])

    @property
    def commands(self) -> np.ndarray:
        _, commands, before = self._parts
        return commands if before is None else np.concatenate([before[1], commands])

    def __call__(self) -> SampledTrajectory:
        states, crossing = self.states, self.crossing
        if self._frame is not None:  # flown in a surface's frame: the plan is that flight turned into the world
            surface, perch = self._frame
            states = surface.from_frame(states, perch)
            crossing = (surface.from_frame(crossing[0][None], perch)[0], crossing[1])
        return trajectory_from_rollout(self.vehicle, self.dt, states, self.commands, self.k_cross, crossing)[0]


def trajectory_from_rollout(vehicle, dt: float, states: np.ndarray, commands: np.ndarray, k_cross: int,
                            crossing: tuple[np.ndarray, float]) -> tuple[SampledTrajectory, np.ndarray]:
    """Knots 0..k_cross and the crossing of one vehicle's rollout (states (K+1, 22), commands (K, 4)).

    The commands are held over each step, so the model's acceleration jumps at every knot; a knot takes
    the mean of the collective thrusts on either side, ``T_k = (T_cmd[k-1] + T_cmd[k]) / 2``, and the
    thrust rate ``(T_cmd[k] - T_cmd[k-1]) / dt`` (at the first knot the command, rate 0). On the crossing
    knot (inside a step) the thrust is that step's command, rate 0. ``crossing``: the crossing state and
    its step fraction (:meth:`perchbench.planners.rl_rollout.CompiledRollout.crossing`).
    """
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
    acc = numpy_backend.translational_acceleration(vehicle.mass_kg, vehicle.gravity_vector, rot[:, :, 2], thrust)
    jerk = numpy_backend.jerk(vehicle.mass_kg, rot, omega, thrust, t_rate)
    yaw = np.unwrap(thrust_axis_heading(rot))
    traj = SampledTrajectory(t, xs[:, 0:3], xs[:, 3:6], acc, jerk, yaw_rad=yaw, attitude=rot,
                             body_rate_radps=omega, thrust_n=thrust)
    return traj, xc


class RLPlanner(Planner):
    """The trained policy's deterministic rollout in the nominal model (parameters in ``rl.toml``)."""

    name = "rl"
    config_file = Path(__file__).with_name("rl.toml")
    config_schema = RLSettings

    def __init__(self, vehicle, target, config=None):
        super().__init__(vehicle, target, config)
        self._rollout_mode()
        self._check_policy_covers(resolve_policy(self.policy_name, vehicle, warn=False)[0])  # before any work
        self._fallback_planner()  # a bad fallback policy or margin too
        self.planning_limits()  # bad margins are one-line errors before any work

    @property
    def policy_name(self) -> str:
        """The policy this planner flies: ``policy`` on a vertical surface (incline 90 deg, any heading: in
        the surface's frame it is the wall the policies were trained on), ``surface_policy`` elsewhere."""
        return str(self.config["policy" if self.target.surface.is_wall_orientation else "surface_policy"])

    def _check_policy_covers(self, policy) -> None:
        """A one-line error unless ``policy`` was trained for the target's surface: a wall policy for a
        vertical surface, a surface-conditioned one for an incline inside its training range."""
        surface = self.target.surface
        incline = float(surface.incline_deg)
        inclines = policy.incline_range_deg
        key = "policy" if surface.is_wall_orientation else "surface_policy"
        if inclines is None and incline != 90.0:
            raise UserInputError(f"planner 'rl': {key} {self.policy_name!r} was trained on the wall (incline 90 deg) only; "
                                 f"surface '{surface.name}' has incline {incline:g} deg; allowed: a surface-conditioned "
                                 "policy (e.g. 'surfaces')")
        if inclines is not None and not inclines[0] <= incline <= inclines[1]:
            raise UserInputError(f"planner 'rl': {key} {self.policy_name!r} was trained for inclines "
                                 f"{inclines[0]:g} to {inclines[1]:g} deg; surface '{surface.name}' has incline "
                                 f"{incline:g} deg")

    def needs_compiling(self) -> bool:
        return not rl_rollout.is_compiled()

    def _rollout_mode(self) -> str:
        mode = str(self.config["rollout_vehicle"])
        if mode not in ("policy", "run"):
            raise UserInputError(f"planner 'rl': parameter 'rollout_vehicle' must be 'policy' or 'run', got {mode!r}")
        return mode

    def setup(self) -> None:
        mode = self._rollout_mode()
        self.policy, self.policy_path = resolve_policy(self.policy_name, self.vehicle, warn=mode == "run")
        surface = self.target.surface
        # the rollout flies in the surface's frame (the identity on the wall): there the surface is the wall
        # x = x* faced from x < x*, and gravity is -g R_S^T e_z
        self._surface = None if np.array_equal(surface.frame, np.eye(3)) else surface
        self._up = surface.up_in_frame
        self._floor_level = float(self.target.floor_z_m) if self._surface is None else float(
            self._up @ self.target.point_m + self.target.floor_z_m - self.target.point_m[2])
        self.model_vehicle = policy_vehicle(self.policy, self.policy_path) if mode == "policy" else self.vehicle
        other_vehicle = self.model_vehicle != self.vehicle
        lag = float(self.config["model_motor_time_constant_s"])
        if lag > 0:
            self.model_vehicle = self.model_vehicle.scaled(motor_time_constant_s=lag)
        self.limits = self.planning_limits()
        period = float(self.config["rollout_period_s"]) or None
        self._compiled = rl_rollout.CompiledRollout(self.policy.weights, self.model_vehicle, self.policy.env,
                                                    self.limits, period, self._up)
        rl_rollout.warm_up(self._compiled)
        # the policy as trained (no planning margins): the fallback, and the rollout of policy_aim
        as_trained = tighter(PlanningLimits(0.0, self.model_vehicle.body_rate_max_radps, math.inf),
                             trained_limits(self.policy.env))
        self._as_trained = (rl_rollout.CompiledRollout(self.policy.weights, self.model_vehicle, self.policy.env,
                                                       as_trained, period, self._up) if as_trained != self.limits else None)
        self._fallback = self._fallback_planner()
        if self._fallback is not None:
            with warnings.catch_warnings():  # this planner warns about the vehicle below
                warnings.simplefilter("ignore")
                self._fallback.setup()
        self._on_policy_vehicle = None
        if (mode == "run" and self.config["policy_vehicle_fallback"]
                and policy_vehicle(self.policy, self.policy_path) != self.vehicle):
            self._on_policy_vehicle = RLPlanner(self.vehicle, self.target, dict(self.config, rollout_vehicle="policy"))
            with warnings.catch_warnings():  # its plans are for the policy's vehicle: that is the point
                warnings.simplefilter("ignore")
                self._on_policy_vehicle.setup()
        if other_vehicle:
            warnings.warn(f"planner 'rl': the plans are the policy's rollouts on its own vehicle "
                          f"'{self.model_vehicle.name}', flown on '{self.vehicle.name}'; --retime toppra fits "
                          "them to the flown vehicle's thrust limits", UserWarning, stacklevel=2)

    def _fallback_planner(self) -> "RLPlanner | None":
        """The planner (not set up) of ``fallback_policy``, or None: this planner's settings with that
        policy and the ``fallback_*`` planning margins (``FALLBACK_MARGINS``; margins chosen for one policy
        need not suit another: the nominal policy cannot pitch up in time under an angular-acceleration
        limit)."""
        name = str(self.config["fallback_policy"])
        if name == "none":
            return None
        if not self.target.surface.is_wall_orientation:  # off the wall, a fallback that cannot fly the surface is none
            inclines = resolve_policy(name, self.vehicle, warn=False)[0].incline_range_deg
            if inclines is None or not inclines[0] <= float(self.target.surface.incline_deg) <= inclines[1]:
                return None
        margins = {key: self.config[own] for key, own in FALLBACK_MARGINS.items()}
        try:
            return RLPlanner(self.vehicle, self.target, dict(self.config, policy=name, surface_policy=name,
                                                             fallback_policy="none", policy_vehicle_fallback=False,
                                                             **margins))
        except UserInputError as err:  # name the setting the user gave
            text = str(err)
            for key, own in FALLBACK_MARGINS.items():
                text = text.replace(f"{key} must", f"{own} must")
            raise UserInputError(text.replace("policy file", "fallback_policy: policy file", 1)) from None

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

    def _rollout_one(self, x0: np.ndarray, aim: np.ndarray, compiled=None):
        """One rollout aiming at ``aim`` until it crosses the wall (which the aim point may be in front of),
        under the planning margins (or on ``compiled``): (outcome, crossing state or None, a function building
        its trajectory)."""
        compiled = self._compiled if compiled is None else compiled
        dt = compiled.dt
        wall_x = float(self.target.point_m[0])
        max_time = float(self.config["max_time_s"])
        states, commands, outcome, k_cross, frac = compiled.run(x0, aim, self._floor_level, max_time, wall_x)
        if outcome != "contact":
            return outcome, None, None
        crossing = compiled.crossing(states[k_cross], commands[k_cross], frac, wall_x)
        return outcome, crossing[0], _Rollout(self.model_vehicle, dt, states, commands, k_cross, crossing,
                                              frame=self._world_frame)

    def _trim_pitch(self, best: tuple, compiled, distance_m: float | None = None) -> tuple[tuple, float]:
        """``best`` = (crossing state, rollout, aim) with its last ``pitch_trim_distance_m`` (or
        ``distance_m``) rolled out again
        under a pitch trim (:func:`perchbench.kernels.pitch_trim_one`) whose angular acceleration is found by
        secant steps on the pitch at the wall, so that it reaches the wall within ``pitch_tolerance_deg`` of
        90 deg (or as close as ``pitch_trim_iterations`` steps get); the rollout before that is kept.
        Returns (that ``best``, its trim's angular acceleration in rad/s^2, 0 for none)."""
        distance = float(self.config["pitch_trim_distance_m"] if distance_m is None else distance_m)
        tol = float(self.config["pitch_tolerance_deg"])
        error = float(pitch_deg(best[0][6:15].reshape(3, 3))) - 90.0
        if distance <= 0 or abs(error) <= tol:
            return best, 0.0
        run = best[1]
        run_states, run_commands = run.states, run.commands
        wall_x = float(self.target.point_m[0])
        k0 = int(np.argmax(wall_x - run_states[: run.k_cross + 1, 0] < distance))
        if wall_x - run_states[k0, 0] >= distance:
            return best, 0.0  # the rollout never came that close before its crossing step
        dt = compiled.dt
        kept = 0.0
        alpha_prev, error_prev = 0.0, error
        alpha = -error * INITIAL_TRIM_RADPS2_PER_DEG * (INITIAL_TRIM_DISTANCE_M / distance) ** 2
        for _ in range(int(self.config["pitch_trim_iterations"])):
            states, commands, outcome, k, frac = compiled.run(run_states[k0], best[2], self._floor_level,
                                                              float(self.config["max_time_s"]), wall_x,
                                                              (alpha, distance))
            if outcome != "contact":
                break
            crossing = compiled.crossing(states[k], commands[k], frac, wall_x)
            trimmed = _Rollout(self.model_vehicle, dt, states, commands, k0 + k, crossing,
                               (run_states[:k0], run_commands[:k0]), self._world_frame)
            e = float(pitch_deg(crossing[0][6:15].reshape(3, 3))) - 90.0
            if abs(e) < abs(error):
                best, error, kept = (crossing[0], trimmed, best[2]), e, alpha
            if abs(e) <= tol or e == error_prev:
                break
            alpha, alpha_prev, error_prev = alpha - e * (alpha - alpha_prev) / (e - error_prev), alpha, e
        return best, kept

    def plan(self, launch: Launch) -> SampledTrajectory:
        """The policy's rollout from ``launch``, re-aimed ``aim_corrections`` times, told of a nearer wall up
        to ``brake_corrections`` times when it reaches the wall faster than ``brake_above_mps``, and its last
        ``pitch_trim_distance_m`` trimmed to reach the wall upright (see rl.toml and the module docstring)."""
        self._ensure()
        return self._plan_from(self._in_frame(launch.state(self.model_vehicle)),
                               np.asarray(self.target.point_m, dtype=float))

    @property
    def _world_frame(self):
        """(surface, perch point) that turn the rollout's frame back into the world; None on the wall."""
        return None if self._surface is None else (self._surface, np.asarray(self.target.point_m, dtype=float))

    def _in_frame(self, x: np.ndarray) -> np.ndarray:
        """A world state (22,) in the rollout's frame (the surface's about the perch point)."""
        return x if self._surface is None else self._surface.to_frame(x[None], self.target.point_m)[0]

    def point_in_frame(self, point: np.ndarray, to_world: bool = False) -> np.ndarray:
        """A world point (3,) in the rollout's frame (or, ``to_world``, back)."""
        if self._surface is None:
            return np.asarray(point, dtype=float)
        turn = self._surface.frame if to_world else self._surface.frame.T
        perch = np.asarray(self.target.point_m, dtype=float)
        return perch + turn @ (np.asarray(point, dtype=float) - perch)

    def replan(self, state: np.ndarray, t_s: float, previous) -> SampledTrajectory:
        """The policy's rollout from ``state`` during a flight, first aimed where ``previous`` was aimed
        (then re-aimed as for a launch), so that from a state on the plan it continues the plan. With a
        motor lag in the planning model the motors start at the state's motor entries (the commanded
        thrusts, for a measured state)."""
        self._ensure()
        x0 = self._in_frame(np.array(state, dtype=float))
        if self.model_vehicle.motor_time_constant_s <= 0:
            x0[18:22] = self.model_vehicle.hover_thrust_n / 4
        aim = previous.aim_point_m if previous.aim_point_m is not None else self.target.point_m
        return self._plan_from(x0, self.point_in_frame(aim))

    def _reaim(self, x0: np.ndarray, best: tuple, compiled) -> tuple:
        """Up to ``aim_corrections`` rollouts from x0 told to perch at (aim - last miss) in y, z, from
        ``best`` = (crossing state, trajectory builder, aim); the closest to the perch point is kept."""
        perch = np.asarray(self.target.point_m, dtype=float)
        for _ in range(int(self.config["aim_corrections"])):
            miss = best[0][1:3] - perch[1:3]
            if 100 * np.hypot(*miss) <= self.config["aim_tolerance_cm"]:
                break  # close enough: a replan from a state on its plan, aimed where the plan was, lands here
            aim = best[2].copy()
            aim[1:3] -= miss
            _, x2, build2 = self._rollout_one(x0, aim, compiled)
            if x2 is None or np.hypot(*(x2[1:3] - perch[1:3])) >= np.hypot(*miss):
                break  # keep the best rollout so far
            best = (x2, build2, aim)
        return best

    def _plan_from(self, x0: np.ndarray, aim: np.ndarray) -> SampledTrajectory:
        """The rollout from x0 (22,) first aimed at ``aim``, re-aimed and checked (see :meth:`plan`); under
        the planning margins, or without them where that rollout fails (``margins_fallback``), or the
        fallback policy's plan where both fail (``fallback_policy``), or the plan of all that on the policy's
        own vehicle where every one fails on the flown vehicle's model (``policy_vehicle_fallback``);
        PlanFailed with every reason if it fails too)."""
        other = self._on_policy_vehicle
        return _or_else(lambda: self._plan_on_this_vehicle(x0, aim),
                        None if other is None else lambda: other._plan_on_this_vehicle(x0, aim),
                        "on the policy's vehicle")

    def _plan_on_this_vehicle(self, x0: np.ndarray, aim: np.ndarray) -> SampledTrajectory:
        """:meth:`_plan_from` on this planner's rollout vehicle: its margins, then as trained, then the
        fallback policy."""
        def own() -> SampledTrajectory:
            try:
                return self._checked_plan(x0, aim, self._compiled)
            except PlanFailed:
                if self._as_trained is None or not self.config["margins_fallback"]:
                    raise
                return self._checked_plan(x0, aim, self._as_trained)

        fallback = self._fallback
        return _or_else(own, None if fallback is None else lambda: fallback._plan_from(x0, aim), "fallback policy")

    def policy_aim(self, x0: np.ndarray, aim: np.ndarray) -> tuple[np.ndarray | None, tuple[float, float] | None]:
        """The aim point and pitch trim for the policy flying the motors itself, without planning margins,
        from x0 (22,) first aimed at ``aim`` (3,): what the ``policy`` tracker tells the policy (state and
        points in the world; the trim turns the thrust axis towards the surface's normal, in its frame).

        Rolled out on the policy as trained (this planner's own rollout where it has no margins), at
        ``rollout_period_s``. The aim is ``aim`` less the miss of its rollout aimed there (one re-aim, as
        ``aim_corrections = 1``, not rolled out again), or the aim of :meth:`_aimed_rollout` where that
        rollout reaches the wall too fast; ``aim`` itself with ``aim_corrections = 0``. The trim,
        (alpha rad/s^2, distance m) or None, is :meth:`_trim_pitch`'s for that same rollout, not for one
        rolled out at the re-aimed point (which would cost a rollout more); flown at the rollout's period,
        the policy told this aim and given this trim reaches the wall at 90.01 +- 0.06 deg, 0.02 +- 0.10 cm
        from the perch point in y (1000 held-out launches; docs/rl.md, "--tracker policy"). (None, None) where it does not reach
        the wall."""
        self._ensure()
        found, trim = self._policy_aim_in_frame(self._in_frame(np.asarray(x0, dtype=float)), self.point_in_frame(aim))
        return (None if found is None else self.point_in_frame(found, to_world=True)), trim

    def _policy_aim_in_frame(self, x0: np.ndarray, aim: np.ndarray) -> tuple[np.ndarray | None, tuple[float, float] | None]:
        """:meth:`policy_aim` with x0 and the aim in the rollout's frame (the aim returned in it too)."""
        compiled = self._compiled if self._as_trained is None else self._as_trained
        aim = np.asarray(aim, dtype=float)
        perch = np.asarray(self.target.point_m, dtype=float)
        _, xc, build = self._rollout_one(x0, aim, compiled)
        if xc is None:
            return None, None
        if xc[3] > self.config["brake_above_mps"] and self.config["brake_corrections"] > 0:
            best = self._aimed_rollout(x0, aim, compiled)[1]
            if best is None:
                return None, None
            return best[2], self._trim_of(best, compiled)
        trim = self._trim_of((xc, build, aim), compiled)
        miss = xc[1:3] - perch[1:3]
        if self.config["aim_corrections"] == 0 or 100 * np.hypot(*miss) <= self.config["aim_tolerance_cm"]:
            return aim.copy(), trim
        out = aim.copy()
        out[1:3] -= miss
        return out, trim

    def _trim_of(self, best: tuple, compiled) -> tuple[float, float] | None:
        """(alpha rad/s^2, distance m): the pitch trim :meth:`_trim_pitch` finds for ``best``; None for none."""
        return _trim_pitch_result(self._trim_pitch(best, compiled)[1], float(self.config["pitch_trim_distance_m"]))

    def _aimed_rollout(self, x0: np.ndarray, aim: np.ndarray, compiled) -> tuple:
        """The rollout from x0 aimed at ``aim``, re-aimed in y, z and, when it reaches the wall too fast,
        told of a nearer wall: (outcome of the first rollout, (crossing state, trajectory builder, aim) or
        None if it does not reach the wall)."""
        perch = np.asarray(self.target.point_m, dtype=float)
        outcome, xc, build = self._rollout_one(x0, aim, compiled)
        if xc is None:
            return outcome, None
        best = self._reaim(x0, (xc, build, aim.copy()), compiled)
        braked = False
        for _ in range(int(self.config["brake_corrections"])):
            if best[0][3] <= self.config["brake_above_mps"]:
                break
            # the policy brakes for a wall it is told is nearer; aimed at the last miss's correction too
            aim = best[2].copy()
            aim[0] -= self.config["brake_step_m"]
            aim[1:3] -= best[0][1:3] - perch[1:3]
            _, x2, build2 = self._rollout_one(x0, aim, compiled)
            if x2 is None:
                break
            best, braked = (x2, build2, aim), True
        return outcome, (self._reaim(x0, best, compiled) if braked else best)

    def _aimed_trim(self, x0: np.ndarray, best: tuple, compiled) -> tuple:
        """``best`` = (crossing state, rollout, aim) trimmed (:meth:`_trim_pitch`). Off a vertical surface,
        where the trim moves the landing point by centimetres, a trimmed rollout landing further than
        ``trim_aim_tolerance_cm`` away is first trimmed again over the ``trim_distance_fractions`` of the
        trim's distance (a shorter trim, a larger angular acceleration, moves the landing less), the closest
        landing that meets the pitch and speed criteria kept; if it still lands that far away, it is
        replaced by the untrimmed rollout aimed at its miss's correction
        and trimmed again, up to ``trim_aim_corrections`` times, while that lands closer and meets the pitch
        and speed criteria; and where no trimmed rollout lands within ``contact_error_max_cm`` but the
        untrimmed one does and meets the criteria, the untrimmed one is kept. On a vertical surface, where
        the trim moves it by millimetres, the trimmed rollout as it is (the wall policies' plans as they
        were). Returns (crossing state, rollout, aim)."""
        perch = np.asarray(self.target.point_m, dtype=float)
        trimmed = self._shortest_landing_trim(best, compiled)
        retrims = 0 if self.target.surface.is_wall_orientation else int(self.config["trim_aim_corrections"])
        for _ in range(retrims):
            miss = trimmed[0][1:3] - perch[1:3]
            if 100 * np.hypot(*miss) <= self.config["trim_aim_tolerance_cm"]:
                break
            aim = best[2].copy()
            aim[1:3] -= miss
            _, x2, build2 = self._rollout_one(x0, aim, compiled)
            if x2 is None:
                break
            again = self._shortest_landing_trim((x2, build2, aim), compiled)
            if np.hypot(*(again[0][1:3] - perch[1:3])) >= np.hypot(*miss) or not self._upright_in_time(again[0]):
                break
            best, trimmed = (x2, build2, aim), again
        limit_m = float(self.config["contact_error_max_cm"]) / 100.0
        if retrims and np.hypot(*(trimmed[0][1:3] - perch[1:3])) > limit_m \
                and np.hypot(*(best[0][1:3] - perch[1:3])) <= limit_m and self._upright_in_time(best[0]):
            return best
        return trimmed

    def _shortest_landing_trim(self, best: tuple, compiled) -> tuple:
        """``best`` trimmed (:meth:`_trim_pitch`); off a vertical surface, where that lands further than
        ``trim_aim_tolerance_cm`` from the perch point, trimmed again over each of the
        ``trim_distance_fractions`` of ``pitch_trim_distance_m`` while it does, the closest landing that
        meets the pitch and speed criteria kept."""
        perch = np.asarray(self.target.point_m, dtype=float)
        trimmed, _ = self._trim_pitch(best, compiled)
        if self.target.surface.is_wall_orientation:
            return trimmed
        tolerance_m = float(self.config["trim_aim_tolerance_cm"]) / 100.0
        distance = float(self.config["pitch_trim_distance_m"])
        for fraction in self.config["trim_distance_fractions"]:
            miss = np.hypot(*(trimmed[0][1:3] - perch[1:3]))
            if miss <= tolerance_m:
                break
            shorter, _ = self._trim_pitch(best, compiled, distance * float(fraction))
            if np.hypot(*(shorter[0][1:3] - perch[1:3])) < miss and self._upright_in_time(shorter[0]):
                trimmed = shorter
        return trimmed

    def _upright_in_time(self, xc: np.ndarray) -> bool:
        """Whether a crossing state (22,) meets the pitch and normal-speed criteria of a plan."""
        return self._arrival_failure(xc) is None

    def _arrival_failure(self, xc: np.ndarray) -> str | None:
        """Why a crossing state (22,) fails the pitch or normal-speed criteria of a plan, or None."""
        c = self.config
        pitch = float(pitch_deg(xc[6:15].reshape(3, 3)))
        if abs(pitch - 90.0) > c["pitch_error_max_deg"]:
            return f"policy rollout reaches the wall at pitch {pitch:.1f} deg"
        if xc[3] > c["normal_speed_max_mps"]:
            return f"policy rollout hits the wall at {xc[3]:.2f} m/s"
        if xc[3] < c["normal_speed_min_mps"]:
            return f"policy rollout reaches the wall at only {xc[3]:.2f} m/s"
        return None

    def _checked_plan(self, x0: np.ndarray, aim: np.ndarray, compiled) -> SampledTrajectory:
        """The plan of :meth:`_aimed_rollout` on ``compiled``, its approach to the wall trimmed in pitch
        (:meth:`_trim_pitch`, aimed off a vertical surface: :meth:`_aimed_trim`), or PlanFailed where it
        misses the criteria."""
        perch = np.asarray(self.target.point_m, dtype=float)
        outcome, best = self._aimed_rollout(x0, aim, compiled)
        if best is None:
            raise PlanFailed(f"policy rollout ended with {outcome} before reaching the wall")
        xc, build, best_aim = self._aimed_trim(x0, best, compiled)
        err_cm = 100 * float(np.hypot(*(xc[1:3] - perch[1:3])))
        if err_cm > self.config["contact_error_max_cm"]:
            raise PlanFailed(f"policy rollout misses the perch point by {err_cm:.1f} cm")
        failure = self._arrival_failure(xc)
        if failure is not None:
            raise PlanFailed(failure)
        traj = build()
        traj.aim_point_m = self.point_in_frame(best_aim, to_world=True)
        return traj
