"""``policy``: no tracking at all; the RL policy flies the plant's motors itself (the paper's comparison).

Only with ``--planner rl`` (``requires_planner``). Every ``1 / rate_hz`` seconds (default: every plant
step, 1 kHz) the deterministic policy maps the measured plant state to the four motor thrusts; the plan
is ignored. It runs under the scenario's mismatch like any tracker (the simulator applies the actuation
delay and the plant's mass, inertia and motor lag), while the policy itself only knows the nominal
vehicle. Note that the policy was trained at its own control period (``env.dt_s`` of the policy file,
10 ms for the shipped one); here it is evaluated at the plant's rate (1 kHz by default).

Before each flight the tracker rolls the policy out once more, itself, on the nominal model of the flown
vehicle, at its own rate (:meth:`perchbench.planners.rl.RLPlanner.policy_aim` on an ``rl`` planner with
``rollout_period_s = 1 / rate_hz`` and no planning margins, the rest as in ``rl.toml``). That is the
``rl`` planner's re-aim, braking and pitch trim, done for the policy as it flies here: without the
margins the plan is held to, every ``1 / rate_hz`` rather than every 10 ms. So both sides of the
comparison get the same help from a nominal model, and only who flies the motors differs.

* ``preflight_aim = true``: the policy is told the re-aimed point of that rollout (it lands where its
  nominal rollout lands); ``false``: the perch point itself.
* ``preflight_trim = true``: the policy's commands also get that rollout's pitch trim, a constant pitch
  angular acceleration within ``pitch_trim_distance_m`` of the wall
  (:func:`perchbench.command_limits.pitch_trim_commands`, before the limits, as in the rollout), so that
  it reaches the wall as upright as the rollout does; ``false``: the policy alone.
* A replan (:meth:`PolicyTracker.switch_plan`) rolls out again from the new plan's first state (the
  state it was planned from), first aimed where the policy is aimed now.

On a surface the policy flies in the surface's frame, as the ``rl`` planner's rollout does: each
measured state is turned by ``R_S^T`` about the perch point before the policy sees it (the motor commands
are the same in every frame); ``policy`` flies vertical surfaces and ``surface_policy`` (a
surface-conditioned policy, which also observes world up in that frame) the others.

A policy trained under action limits (``action_*`` in its environment metadata) flies under the same
limits (:func:`perchbench.command_limits.limit_commands` at this tracker's period): they are part of its
action.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perchbench.command_limits import limit_commands, pitch_trim_commands, trained_limits
from perchbench.config import setting
from perchbench.errors import UserInputError
from perchbench.learning.policy_file import resolve_policy
from perchbench.model import State
from perchbench.replanning import reference_state
from perchbench.tracking import Tracker, TrackerSettings


@dataclass(frozen=True)
class PolicySettings(TrackerSettings):
    """The settings of ``policy`` (defaults in ``policy.toml``)."""

    policy: str = setting()
    surface_policy: str = setting()
    preflight_aim: bool = setting()
    preflight_trim: bool = setting()


class PolicyTracker(Tracker):
    """The trained policy as a feedback controller (parameters in ``policy.toml``)."""

    name = "policy"
    config_file = Path(__file__).with_name("policy.toml")
    config_schema = PolicySettings
    requires_planner = "rl"
    follows_surface = False  # its policy observes the fixed surface it was trained on

    def __init__(self, vehicle, target, config=None):
        super().__init__(vehicle, target, config)
        if target.surface.moves:
            raise UserInputError(f"tracker 'policy' flies static surfaces only (its policy observes no surface "
                                 f"motion); surface '{target.surface.name}' moves: use pd-geometric, se3 or indi")
        self._preflight = None
        try:  # a bad file, or a policy not trained for the surface, fails before any work
            self._new_preflight_planner()
        except UserInputError as err:
            text = str(err)
            raise UserInputError(text.replace("planner 'rl'", "tracker 'policy'", 1) if "was trained" in text else text) from None

    @property
    def policy_name(self) -> str:
        """``policy`` on a vertical surface, ``surface_policy`` elsewhere (as the ``rl`` planner chooses)."""
        return str(self.config["policy" if self.target.surface.is_wall_orientation else "surface_policy"])

    def reset(self, trajectories, launches, horizon_s: float) -> None:
        policy, _ = resolve_policy(self.policy_name, self.vehicle)
        self._net = policy.numpy_policy()
        self._limits = trained_limits(policy.env)
        self._n = len(launches)
        surface = self.target.surface
        self._surface = None if np.array_equal(surface.frame, np.eye(3)) else surface
        self._condition = surface.up_in_frame
        perch = np.asarray(self.target.point_m, dtype=float)
        self._aims = np.tile(perch, (self._n, 1))  # in the surface's frame about the perch point
        self._trims = np.zeros((self._n, 2))
        for i, launch in enumerate(launches):
            self._aim_from(i, launch.state(self.vehicle), perch)
        self._wall_x = float(perch[0])

    def _in_frame(self, x: np.ndarray) -> np.ndarray:
        """World states (N, 22) in the surface's frame, where the policy flies (the wall: unchanged)."""
        return x if self._surface is None else self._surface.to_frame(x, self.target.point_m)

    def preflight_planner(self):
        """The ``rl`` planner whose :meth:`~perchbench.planners.rl.RLPlanner.policy_aim` the tracker uses:
        this tracker's policy rolled out on the flown vehicle's nominal model at ``1 / rate_hz``, without
        planning margins; the other settings are ``rl.toml``'s (built and set up once)."""
        if self._preflight is None:
            planner = self._new_preflight_planner()
            with warnings.catch_warnings():  # resolve_policy's warning for another vehicle: reset gives it
                warnings.simplefilter("ignore")
                planner.setup()
            self._preflight = planner
        return self._preflight

    def _new_preflight_planner(self):
        """The :meth:`preflight_planner`, not set up (its checks of the policy and the surface done)."""
        from perchbench.planners.rl import RLPlanner

        return RLPlanner(self.vehicle, self.target, {
            "policy": str(self.config["policy"]), "surface_policy": str(self.config["surface_policy"]),
            "fallback_policy": "none", "rollout_vehicle": "run", "rollout_period_s": 1.0 / self.rate_hz,
            "thrust_margin": 0.0, "body_rate_max_radps": float(self.vehicle.body_rate_max_radps),
            "angular_acceleration_max_radps2": 0.0, "model_motor_time_constant_s": 0.0})

    def _aim_from(self, index: int, state: np.ndarray, aim: np.ndarray) -> None:
        """Flight ``index``'s aim and trim from the pre-flight rollout from ``state`` (22,) first aimed at
        ``aim`` (3,); where that rollout does not reach the wall, ``aim`` and no trim."""
        use_aim, use_trim = bool(self.config["preflight_aim"]), bool(self.config["preflight_trim"])
        if not (use_aim or use_trim):
            return
        planner = self.preflight_planner()
        found, trim = planner.policy_aim(state, planner.point_in_frame(aim, to_world=True))
        if use_aim:
            self._aims[index] = aim if found is None else planner.point_in_frame(found)
        self._trims[index] = trim if use_trim and trim is not None else (0.0, 0.0)

    def switch_plan(self, index: int, trajectory, from_t_s: float, until_t_s: float) -> None:
        """A replan changes only the aim point and the trim the policy is given (the policy ignores the plan
        itself): found again from the state the new plan assumes at ``from_t_s``
        (:func:`perchbench.replanning.reference_state`), motors at hover thrust as in the launch state."""
        if not (bool(self.config["preflight_aim"]) or bool(self.config["preflight_trim"])):
            return
        state = reference_state(self.vehicle, trajectory, from_t_s)
        state[18:22] = self.vehicle.hover_thrust_n / 4
        self._aim_from(index, state, self._aims[index].copy())

    def command(self, t_s: float, state: State) -> np.ndarray:
        x = self._in_frame(state.array)
        u = self._net.thrust(x, self._aims, self.vehicle.thrust_min_n, self.vehicle.thrust_max_n, self._condition)
        if np.any(self._trims[:, 0] != 0.0):
            u = pitch_trim_commands(self.vehicle, x, u, self._trims, self._wall_x)
        if self._limits.active:
            u = limit_commands(self.vehicle, x, u, 1.0 / self.rate_hz, self._limits)
        return u

    def stage(self) -> np.ndarray:
        return np.zeros(self._n, dtype=int)
