"""References for a batch of flights, tabulated on the tracker's clock.

Sampling N Python trajectory objects at every control tick would dominate a batched flight, so the
tracker tabulates them once: ``ReferenceTable.build`` samples each trajectory on ``t_k = k / rate`` for
``k = 0..K-1`` and adds what differential flatness implies (attitude, body rates and their derivative,
thrust), with the flatness map compiled (:mod:`perchbench.flatness_compiled`). Arrays are (N, K, ...).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from perchbench.flatness_compiled import reference_flatness
from perchbench.trajectory import FlatOutput, Trajectory
from perchbench.problem.vehicle import Vehicle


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
        end_attitude: (N, 3, 3) R_ref at each plan's end (t = duration_s, not rounded to a tick).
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
    end_attitude: np.ndarray

    @classmethod
    def build(cls, trajectories: list[Trajectory], vehicle: Vehicle, dt_s: float, horizon_s: float,
              use_plan_attitude: bool = False) -> "ReferenceTable":
        """Tabulate ``trajectories`` on ``[0, horizon_s]`` every ``dt_s``.

        With ``use_plan_attitude`` the plan's own attitude, body rates and thrust (when it has them)
        replace the flatness ones.
        """
        k = int(np.floor(horizon_s / dt_s + 1e-9)) + 1
        t = np.arange(k) * dt_s
        rows = _columns([traj.sample(t) for traj in trajectories], vehicle, dt_s, use_plan_attitude)
        arrays = {name: np.stack([r[name] for r in rows]) for name in _COLUMNS}
        ends = _columns([traj.sample(np.array([traj.duration])) for traj in trajectories], vehicle, dt_s,
                        use_plan_attitude)
        end = np.stack([r["attitude"][0] for r in ends])
        return cls(dt_s=dt_s, t_s=t, duration_s=np.array([tr.duration for tr in trajectories]),
                   end_attitude=end, **arrays)

    def splice(self, index: int, trajectory: Trajectory, from_tick: int, until_tick: int, vehicle: Vehicle,
               use_plan_attitude: bool = False) -> None:
        """Flight ``index`` follows ``trajectory`` (in the table's time) on ticks ``from_tick ..
        until_tick`` (clamped to the table); the rows before are kept. A replan takes over this way."""
        k0 = max(int(from_tick), 0)
        k1 = min(int(until_tick), len(self.t_s) - 1)
        if k1 < k0:
            return
        rows = _rows(trajectory, self.t_s[k0:k1 + 1], vehicle, self.dt_s, use_plan_attitude)
        for name in _COLUMNS:
            getattr(self, name)[index, k0:k1 + 1] = rows[name]
        self.duration_s[index] = trajectory.duration
        self.end_attitude[index] = _end_attitude(trajectory, vehicle, self.dt_s, use_plan_attitude)

    def index(self, t_s: float) -> int:
        """Tick index for time ``t_s`` (clamped to the table)."""
        return int(min(max(round(t_s / self.dt_s), 0), len(self.t_s) - 1))


class SharedReferences:
    """The tables and reference positions of one set of plans, built once for all the flights of a work
    unit that fly them without replanning (every tracker x scenario of the unit): a table depends only on
    the plans, the nominal vehicle, the tick and the horizon, and nothing writes into it unless a replan
    takes over (:meth:`ReferenceTable.splice`), so those flights may share it.

    A request for other plans (compared by identity, one by one) starts afresh."""

    def __init__(self) -> None:
        self._plans: tuple = ()
        self._tables: dict = {}
        self._positions: dict = {}

    def _for(self, trajectories: list[Trajectory]) -> None:
        if len(trajectories) != len(self._plans) or any(a is not b for a, b in zip(trajectories, self._plans)):
            self._plans = tuple(trajectories)
            self._tables, self._positions = {}, {}

    def table(self, trajectories: list[Trajectory], vehicle: Vehicle, dt_s: float, horizon_s: float,
              use_plan_attitude: bool) -> "ReferenceTable":
        """``ReferenceTable.build(...)`` of these arguments, built on the first request."""
        self._for(trajectories)
        key = (id(vehicle), dt_s, horizon_s, bool(use_plan_attitude))  # the entry keeps the vehicle alive
        if key not in self._tables:
            self._tables[key] = (vehicle, ReferenceTable.build(trajectories, vehicle, dt_s, horizon_s,
                                                               use_plan_attitude=use_plan_attitude))
        return self._tables[key][1]

    def positions(self, trajectories: list[Trajectory], times_s: np.ndarray) -> np.ndarray:
        """(N, K, 3) positions of the plans at ``times_s`` (K,), sampled on the first request."""
        self._for(trajectories)
        key = np.asarray(times_s, dtype=float).tobytes()
        if key not in self._positions:
            self._positions[key] = np.stack([tr.sample(times_s).position_m for tr in trajectories])
        return self._positions[key]


_COLUMNS = ("position_m", "velocity_mps", "acceleration_mps2", "jerk_mps3", "yaw_rad", "attitude",
            "body_rate_radps", "body_accel_radps2", "thrust_n")


def _end_attitude(traj: Trajectory, vehicle: Vehicle, dt_s: float, use_plan_attitude: bool) -> np.ndarray:
    """R_ref (3, 3) of ``traj`` at its end, as the table's ``attitude`` column would have it there."""
    return _rows(traj, np.array([traj.duration]), vehicle, dt_s, use_plan_attitude)["attitude"][0]


def _rows(traj: Trajectory, t: np.ndarray, vehicle: Vehicle, dt_s: float, use_plan_attitude: bool) -> dict:
    """The table's columns for one trajectory at times ``t`` (K,), each with a leading K axis."""
    return _columns([traj.sample(t)], vehicle, dt_s, use_plan_attitude)[0]


def _joined(samples: list[FlatOutput]) -> FlatOutput:
    """The samples of several trajectories end to end (what the flatness map needs of them): the map is
    row by row, so one pass over the joined rows gives each trajectory's rows exactly."""
    def cat(name: str, default_like: str | None = None) -> np.ndarray:
        parts = [getattr(s, name) if getattr(s, name) is not None else np.zeros_like(getattr(s, default_like))
                 for s in samples]
        return np.concatenate(parts)

    return FlatOutput(t_s=cat("t_s"), position_m=cat("position_m"), velocity_mps=cat("velocity_mps"),
                      acceleration_mps2=cat("acceleration_mps2"), jerk_mps3=cat("jerk_mps3"),
                      snap_mps4=cat("snap_mps4", "jerk_mps3"), yaw_rad=cat("yaw_rad"),
                      yaw_rate_radps=cat("yaw_rate_radps"), yaw_accel_radps2=cat("yaw_accel_radps2", "yaw_rate_radps"))


def _columns(samples: list[FlatOutput], vehicle: Vehicle, dt_s: float, use_plan_attitude: bool) -> list[dict]:
    """The table's columns of each trajectory from its samples (a leading axis K each), with one pass
    of the flatness map over all that need it (a pass per trajectory costs milliseconds of numpy calls;
    a plan with its own attitude, rates and thrust needs none with ``use_plan_attitude``)."""
    def own(s: FlatOutput) -> bool:
        return use_plan_attitude and not (s.attitude is None or s.body_rate_radps is None or s.thrust_n is None)

    needing = [s for s in samples if not own(s)]
    if needing:  # the compiled map: the numpy one's numbers (tests/test_flatness.py), ~10x faster
        f_att, f_thrust, f_rate, f_accel = reference_flatness(vehicle, _joined(needing))
    out, start = [], 0
    for s in samples:
        rows = None
        if not own(s):
            rows = slice(start, start + len(s.t_s))
            start = rows.stop
        plan_att = use_plan_attitude and s.attitude is not None
        plan_rate = use_plan_attitude and s.body_rate_radps is not None
        if plan_rate:
            body_accel = (np.gradient(s.body_rate_radps, dt_s, axis=0) if len(s.t_s) > 1
                          else np.zeros_like(s.body_rate_radps))
        else:
            body_accel = f_accel[rows]
        out.append({
            "position_m": s.position_m, "velocity_mps": s.velocity_mps, "acceleration_mps2": s.acceleration_mps2,
            "jerk_mps3": s.jerk_mps3, "yaw_rad": s.yaw_rad,
            "attitude": s.attitude if plan_att else f_att[rows],
            "body_rate_radps": s.body_rate_radps if plan_rate else f_rate[rows],
            "body_accel_radps2": body_accel,
            "thrust_n": s.thrust_n if (use_plan_attitude and s.thrust_n is not None) else f_thrust[rows],
        })
    return out
