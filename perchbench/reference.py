"""References for a batch of flights, tabulated on the tracker's clock.

Sampling N Python trajectory objects at every control tick would dominate a batched flight, so the
tracker tabulates them once: ``ReferenceTable.build`` samples each trajectory on ``t_k = k / rate`` for
``k = 0..K-1`` and adds what differential flatness implies (attitude, body rates and their derivative,
thrust). Arrays are (N, K, ...).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from perchbench.flatness import flat_state
from perchbench.trajectory import Trajectory
from perchbench.vehicle import Vehicle


@dataclass(frozen=True)
class ReferenceTable:
    """Tabulated references (world frame, SI).

    Attributes:
        dt_s: tick length; t_s: (K,) tick times.
        position_m, velocity_mps, acceleration_mps2, jerk_mps3: (N, K, 3).
        yaw_rad: (N, K).
        attitude: (N, K, 3, 3) R_ref from flatness (or the plan's own attitude where it has one).
        body_rate_radps, body_accel_radps2: (N, K, 3) Omega_ref and its derivative.
        thrust_n: (N, K) collective thrust of the plan.
        duration_s: (N,) plan durations.
    """

    dt_s: float
    t_s: np.ndarray
    position_m: np.ndarray
    velocity_mps: np.ndarray
    acceleration_mps2: np.ndarray
    jerk_mps3: np.ndarray
    yaw_rad: np.ndarray
    attitude: np.ndarray
    body_rate_radps: np.ndarray
    body_accel_radps2: np.ndarray
    thrust_n: np.ndarray
    duration_s: np.ndarray

    @classmethod
    def build(cls, trajectories: list[Trajectory], vehicle: Vehicle, dt_s: float, horizon_s: float,
              use_plan_attitude: bool = False) -> "ReferenceTable":
        """Tabulate ``trajectories`` on ``[0, horizon_s]`` every ``dt_s``.

        With ``use_plan_attitude`` the plan's own attitude, body rates and thrust (when it has them)
        replace the flatness ones.
        """
        k = int(np.floor(horizon_s / dt_s + 1e-9)) + 1
        t = np.arange(k) * dt_s
        cols = {name: [] for name in ("position_m", "velocity_mps", "acceleration_mps2", "jerk_mps3",
                                      "yaw_rad", "attitude", "body_rate_radps", "body_accel_radps2", "thrust_n")}
        for traj in trajectories:
            s = traj.sample(t)
            fs = flat_state(vehicle, s)
            cols["position_m"].append(s.position_m)
            cols["velocity_mps"].append(s.velocity_mps)
            cols["acceleration_mps2"].append(s.acceleration_mps2)
            cols["jerk_mps3"].append(s.jerk_mps3)
            cols["yaw_rad"].append(s.yaw_rad)
            plan_att = use_plan_attitude and s.attitude is not None
            cols["attitude"].append(s.attitude if plan_att else fs.attitude)
            plan_rate = use_plan_attitude and s.body_rate_radps is not None
            cols["body_rate_radps"].append(s.body_rate_radps if plan_rate else fs.body_rate_radps)
            if plan_rate:
                cols["body_accel_radps2"].append(np.gradient(s.body_rate_radps, dt_s, axis=0))
            else:
                cols["body_accel_radps2"].append(fs.body_accel_radps2)
            cols["thrust_n"].append(s.thrust_n if (use_plan_attitude and s.thrust_n is not None) else fs.thrust_n)
        arrays = {name: np.stack(v) for name, v in cols.items()}
        return cls(dt_s=dt_s, t_s=t, duration_s=np.array([tr.duration for tr in trajectories]), **arrays)

    def index(self, t_s: float) -> int:
        """Tick index for time ``t_s`` (clamped to the table)."""
        return int(min(max(round(t_s / self.dt_s), 0), len(self.t_s) - 1))
