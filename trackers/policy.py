"""``policy``: no tracking at all; the RL policy flies the plant's motors itself (the paper's comparison).

Only with ``--planner rl`` (``requires_planner``). Every ``1 / rate_hz`` seconds (default: every plant
step, 1 kHz) the deterministic policy maps the measured plant state to the four motor thrusts; the plan
is ignored. It runs under the scenario's mismatch like any tracker (the simulator applies the actuation
delay and the plant's mass, inertia and motor lag), while the policy itself only knows the nominal
vehicle. Note that the policy was trained at its own control period (``env.dt_s`` of the policy file,
10 ms for the shipped one); here it is evaluated at the plant's rate (1 kHz by default).

The policy is told to perch at the plan's aim point (``use_plan_aim = true``): the point the ``rl``
planner's re-aimed rollout was told (``aim_corrections`` in ``rl.toml``), so that both sides of the
comparison use the same goal; ``false`` tells it the perch point itself. Where the planner held its
rollout to planning margins (``thrust_margin`` and the rest in ``rl.toml``), which this tracker does not
fly under, the policy is told the aim of the rollout without them (``Trajectory.direct_aim_point_m``).
A policy trained under action limits (``action_*`` in its environment metadata) flies under the same
limits (:func:`perchbench.command_limits.limit_commands` at this tracker's period): they are part of its
action.

With ``use_plan_trim = true`` the policy's commands also get the planner's pitch trim for that flight
(``Trajectory.direct_pitch_trim``: a constant pitch angular acceleration within the trim's distance of
the wall, :func:`perchbench.command_limits.pitch_trim_commands`, before the limits, as in the
planner's rollout), so that the policy flying the motors reaches the wall as upright as the plan does.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perchbench.command_limits import limit_commands, pitch_trim_commands, trained_limits
from perchbench.config import setting
from perchbench.learning.policy_file import resolve_policy
from perchbench.model import State
from perchbench.tracking import Tracker, TrackerSettings


@dataclass(frozen=True)
class PolicySettings(TrackerSettings):
    """The settings of ``policy`` (defaults in ``policy.toml``)."""

    policy: str = setting()
    use_plan_aim: bool = setting()
    use_plan_trim: bool = setting()


class PolicyTracker(Tracker):
    """The trained policy as a feedback controller (parameters in ``policy.toml``)."""

    name = "policy"
    config_file = Path(__file__).with_name("policy.toml")
    config_schema = PolicySettings
    requires_planner = "rl"

    def __init__(self, vehicle, target, config=None):
        super().__init__(vehicle, target, config)
        resolve_policy(str(self.config["policy"]), vehicle, warn=False)  # a bad file fails before any work

    def reset(self, trajectories, launches, horizon_s: float) -> None:
        policy, _ = resolve_policy(str(self.config["policy"]), self.vehicle)
        self._net = policy.numpy_policy()
        self._limits = trained_limits(policy.env)
        self._n = len(launches)
        perch = np.asarray(self.target.point_m, dtype=float)
        use_aim = bool(self.config["use_plan_aim"])
        self._aims = np.array([self._plan_aim(tr, perch) if use_aim else perch for tr in trajectories]).reshape(-1, 3)
        self._trims = np.array([self._plan_trim(tr) for tr in trajectories]).reshape(-1, 2)
        self._wall_x = float(perch[0])

    def _plan_trim(self, trajectory) -> tuple[float, float]:
        """(alpha, distance) of the plan's trim for the policy flying the motors; (0, 0): none."""
        trim = getattr(trajectory, "direct_pitch_trim", None)
        return (0.0, 0.0) if trim is None or not bool(self.config["use_plan_trim"]) else tuple(trim)

    @staticmethod
    def _plan_aim(trajectory, perch: np.ndarray) -> np.ndarray:
        """The aim point of a plan for the policy flying without planning margins (the perch point if none)."""
        for aim in (getattr(trajectory, "direct_aim_point_m", None), getattr(trajectory, "aim_point_m", None)):
            if aim is not None:
                return np.asarray(aim, dtype=float)
        return perch

    def switch_plan(self, index: int, trajectory, from_t_s: float, until_t_s: float) -> None:
        """A replan changes only the aim point and the trim the policy is given (the policy ignores the plan
        itself)."""
        if bool(self.config["use_plan_aim"]):
            self._aims[index] = self._plan_aim(trajectory, self._aims[index])
        self._trims[index] = self._plan_trim(trajectory)

    def command(self, t_s: float, state: State) -> np.ndarray:
        u = self._net.thrust(state.array, self._aims, self.vehicle.thrust_min_n, self.vehicle.thrust_max_n)
        if np.any(self._trims[:, 0] != 0.0):
            u = pitch_trim_commands(self.vehicle, state.array, u, self._trims, self._wall_x)
        if self._limits.active:
            u = limit_commands(self.vehicle, state.array, u, 1.0 / self.rate_hz, self._limits)
        return u

    def stage(self) -> np.ndarray:
        return np.zeros(self._n, dtype=int)
