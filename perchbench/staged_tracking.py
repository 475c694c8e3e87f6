"""The staged reference tracker: the part the feedback trackers (``pd-geometric``, ``se3``) share.

Both fly the plan in two stages (the paper's Section IV): stage II follows the reference, tabulated
once per batch on the control clock (:class:`perchbench.reference.ReferenceTable`); at the first tick
where the distance to the surface along its normal, ``d = n . (x - x*)`` (on the wall ``x*_x - x_x``), is
below ``epsilon_m`` (eq. switching_condition) a flight switches to stage III, the perch attitude ``R_P``
(thrust axis along n), and stays there.
With ``switch_window_s > 0`` the switch also waits until the flight time is within that window of the
plan's end (or past it): a plan may come close to the wall and leave it again (a trained policy that
reaches the wall too slowly turns back and comes round for a second approach), and latching the perch
attitude at the first close pass would fly the vehicle into the floor. ``0`` is eq.
switching_condition alone.
In stage III the paper drops the plan's rate reference (``Omega_ref = 0``). A plan that reaches the wall
still pitching up at a rate ``omega`` then has its rotation braked by the rate loop over the last
``epsilon_m`` and arrives short of upright (about 0.9 deg at 3 rad/s on the ``default`` vehicle).
With ``perch_rate_feedforward`` stage III follows the plan's own rotation, moved to end with the perch
thrust axis ``b_P = R_P e3`` (= n, the wall's -x)::

    R_d(t) = Q R_ref(t),   Omega_d = Omega_ref(t),   dOmega_d = dOmega_ref(t)   (t < T)
    Q = the smallest rotation taking R_ref(T) e3 onto b_P  (rotations.tilt_to_thrust_axis)

(body rates do not change under a constant rotation on the left, so the feed-forward is the plan's own).
Where the plan ends with its thrust axis on ``b_P`` (minsnap, collocation, trimmed rl rollouts) this is
the plan's attitude without the position loop's tilt; where it ends short of it (an rl rollout reaching
the wall at 88 deg) the whole rotation is moved by that shortfall and by nothing else. ``Q`` is not
``R_P R_ref(T)^T``: ``R_P`` takes its turn about the thrust axis from the heading ``psi_ref(t)``, which
an rl rollout turns by up to 180 deg while it flips and which need not match the rollout's own turn
about that axis. That difference, a rotation about the wall normal, would tilt the thrust axis of every
earlier ``R_ref(t)`` sideways by up to the same angle. Past the plan's end ``R_d = R_P`` and the rates
are 0 either way.

``perch_turn = "step"`` takes ``Q`` whole at the switch, so the target jumps by its angle ``theta``: by
nothing for plans that end on ``b_P``, by up to 20 deg for rl rollouts that reach the wall with the
thrust axis turned to the side. ``"blend"`` spreads it over the rest of the plan::

    R_d(t) = Q(s) R_ref(t),   Q(s) = exp(s theta n),   s = (t - t_switch) / (T - t_switch) in [0, 1]
    Omega_d = Omega_ref + R_d^T n theta / (T - t_switch),   dOmega_d = dOmega_ref - Omega_ref x (Omega_d - Omega_ref)

(``theta n`` the rotation vector of ``Q``, a fixed world axis turned at a constant rate), so the target
starts on the plan's attitude and ends on ``b_P`` at the plan's end.
:class:`StagedReferenceTracker` holds the table and the switch; a subclass implements ``command``
with the batched rotation helpers below.

**Plan switches (replanning) without a jump in the command.** When a new plan takes over at tick k
(:meth:`StagedReferenceTracker.switch_plan`), the position loop's desired acceleration
``a_c = K_x (x_ref - x) + K_v (v_ref - v) + a_ref`` would jump by ``Delta = K_x (x_old - x_new) +
K_v (v_old - v_new) + (a_old - a_new)`` (the two references at tick k). A plan made from the measured
state starts where the vehicle is, so its error is zero, and the feedback the tracker was applying (its
compensation of a heavier vehicle or a wind, say) would be lost at every replan. The tracker instead
adds ``Delta`` to an acceleration offset ``o`` that it adds to ``a_ref`` from then on (bumpless
transfer), so that ``a_c`` is the same just before and after the switch; ``o`` decays as
``exp(-(t - t_switch) / switch_offset_decay_s)`` (0: no offset, the command jumps). Repeated replans thus
integrate the tracker's feedback, the integral action a PD position loop lacks. Where the new plan
agrees with the old one, ``Delta = 0``.

**What the offset models** (``switch_offset_model``). ``"additive"``: ``o`` is a world-fixed
acceleration, the model of a steady force such as a wind. ``"thrust_scaled"``: ``o`` is split at the
switch into its part along the new reference's specific thrust ``f = a_new - g`` and the rest,
``o = kappa f + o_perp`` with ``kappa = (o . f) / |f|^2``; from then on the offset is
``(kappa f_ref(t) + o_perp) exp(-(t - t_switch) / switch_offset_decay_s)`` with ``f_ref(t)`` the
reference's specific thrust at ``t``. A plant heavier than the model, or with weaker motors, falls
short of every commanded thrust by the same fraction: that error turns with the thrust, and the part
``kappa`` that held the vehicle up against its weight on the way in also brakes it harder in the perch
manoeuvre, where the thrust points away from the wall. An additive offset kept from the approach would
push the opposite way there. Both models give the same ``o`` at the switch, so the command stays
continuous either way.

**Motors that lag** (``motor_lag_feedforward``, in ``se3``, so ``indi``, and ``pd-geometric``). A vehicle whose motors
follow their commands with a first-order lag ``tau`` (``Vehicle.motor_time_constant_s``),
``dT/dt = (u - T) / tau``, makes the thrust ``T(t)`` that ``u = T + tau dT/dt`` asks for. The trackers'
feed-forward (the reference's collective thrust ``T_ref`` and angular acceleration ``dOmega_ref``, which
the model inverse turns into motor thrusts) is therefore led by ``tau`` times its rate of change::

    T_c      += tau dT_ref/dt              (added to the collective thrust the loop asks for)
    dOmega_d += tau d(dOmega_ref)/dt       (before the model inverse: a torque lead J tau d(dOmega_ref)/dt)

the rates taken as central differences of the table's columns within each plan (one-sided at its ends,
zero after it: past its end the reference holds, and a step there is no motion to lead). The feedback
stays as it is (its loops see the lag as phase, as they do without this). ``tau`` is the tracker's
vehicle's, so a vehicle with ideal motors (every preset) is flown exactly as without it; a lag the
tracker does not know (the scenarios' ``motor_time_constant_s``) is not compensated.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from perchbench.allocation import PRIORITIES, motor_thrusts
from perchbench.config import NON_NEGATIVE, Range, setting
from perchbench.problem.launches import Launch, Target
from perchbench.model import numpy_backend
from perchbench.reference import ReferenceTable, SharedReferences
from perchbench.rotations import axis_angle, rotation_from_thrust_axis, tilt_to_thrust_axis
from perchbench.tracking import Tracker, TrackerSettings
from perchbench.trajectory import Trajectory
from perchbench.problem.vehicle import Vehicle

_MIN_THRUST_DIRECTION_MPS2 = 1e-6
"""Below this |a_c - g| the thrust direction is undefined; the reference's own b_z is used instead."""

STAGE_PATH = 2
STAGE_PERCH = 3

PERCH_TURNS = ("step", "blend")
"""Values of ``perch_turn`` (module docstring)."""

OFFSET_MODELS = ("additive", "thrust_scaled")
"""Values of ``switch_offset_model`` (module docstring)."""


def gain_vector(config: dict[str, Any], key: str) -> np.ndarray:
    """A per-axis gain (3,) from a config entry that is a number or a list of three numbers."""
    value = np.asarray(config[key], dtype=float)
    return np.broadcast_to(value, (3,)).copy()


def transpose(r: np.ndarray) -> np.ndarray:
    """Batched matrix transpose of (..., 3, 3)."""
    return np.swapaxes(r, -1, -2)


def matvec(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Batched ``m @ v`` for (N, 3, 3) x (N, 3) -> (N, 3)."""
    return np.einsum("nij,nj->ni", m, v)


def thrust_attitude(vehicle: Vehicle, force_n: np.ndarray, yaw_rad: np.ndarray,
                    fallback_rotation: np.ndarray) -> np.ndarray:
    """Desired attitude (N, 3, 3) whose b_z is along ``force_n`` (N, 3), heading ``yaw_rad`` (N,).

    Where the force vanishes (free fall commanded) ``fallback_rotation``'s thrust axis is used.
    """
    norm = np.linalg.norm(force_n, axis=-1, keepdims=True)
    ok = norm > _MIN_THRUST_DIRECTION_MPS2 * vehicle.mass_kg
    b_z = np.where(ok, force_n / np.where(ok, norm, 1.0), fallback_rotation[:, :, 2])
    return rotation_from_thrust_axis(b_z, yaw_rad)


def perch_attitudes(yaw_rad: np.ndarray, normal: np.ndarray = np.array([-1.0, 0.0, 0.0])) -> np.ndarray:
    """R_P for each heading (N,) -> (N, 3, 3): b_z along the surface's outward ``normal`` (3,) (the wall's
    -x by default; ``perchbench.rotations.perch_attitude``), the paper's heading construction."""
    yaw = np.asarray(yaw_rad, dtype=float)
    b_z = np.broadcast_to(np.asarray(normal, dtype=float), yaw.shape + (3,))
    return rotation_from_thrust_axis(b_z, yaw)


@dataclass(frozen=True)
class StagedTrackerSettings(TrackerSettings):
    """The settings :class:`StagedReferenceTracker` reads; a subclass's schema extends this one.

    Attributes:
        epsilon_m: switching distance to the wall (m), eq. switching_condition.
        perch_rate_feedforward: stage III follows the plan's rotation moved to end at ``R_P``, with its
            body rate and angular acceleration as feed-forward, until the plan's end; ``False`` is the
            paper's ``R_P`` with ``Omega_ref = 0`` (module docstring).
        perch_turn: ``"step"`` (that move taken at the switch) or ``"blend"`` (taken gradually from the
            switch to the plan's end, with its rate; module docstring).
        use_plan_attitude: tabulate the plan's own attitude, body rates and thrust where it has them
            (else flatness).
        switch_offset_decay_s: time constant (s) of the acceleration offset that keeps the command
            continuous across a plan switch (module docstring); 0 = none.
        switch_offset_model: ``"additive"`` (a world-fixed acceleration) or ``"thrust_scaled"`` (its
            part along the reference's specific thrust scales with it; module docstring).
        switch_window_s: stage III only within this time (s) of the plan's end or after it (module
            docstring); 0 = at any time.
        saturation_priority: what the allocation keeps first when the motors saturate, ``"thrust"`` or
            ``"torque"`` (:func:`perchbench.allocation.motor_thrusts`).
        thrust_boost_max: with ``"torque"``, how far the allocation may raise each motor's collective
            share to keep the roll/pitch torque (fraction of the motor span; 1: no bound).
    """

    epsilon_m: float = setting(NON_NEGATIVE)
    perch_rate_feedforward: bool = setting()
    perch_turn: str = setting(choices=PERCH_TURNS)
    use_plan_attitude: bool = setting()
    switch_offset_decay_s: float = setting(NON_NEGATIVE)
    switch_offset_model: str = setting(choices=OFFSET_MODELS)
    switch_window_s: float = setting(NON_NEGATIVE)
    saturation_priority: str = setting(choices=PRIORITIES)
    thrust_boost_max: float = setting(Range(0.0, 1.0))


class StagedReferenceTracker(Tracker):
    """Shared part of the feedback trackers: the reference table and the stage II -> III switch.

    Subclasses implement ``command`` (reading the tick's reference through :meth:`_reference`, adding
    :meth:`acceleration_offset` to the reference acceleration, and switching with :meth:`_update_stage`),
    :meth:`position_gains` and :meth:`_reset_state`; their ``config_schema`` extends
    :class:`StagedTrackerSettings`.
    """

    config_schema: ClassVar[type[TrackerSettings] | None] = StagedTrackerSettings

    def __init__(self, vehicle: Vehicle, target: Target, config: dict[str, Any] | None = None):
        super().__init__(vehicle, target, config)
        self.table: ReferenceTable | None = None
        self._stage = np.full(0, STAGE_PATH)

    @property
    def epsilon_m(self) -> float:
        """Switching distance to the surface along its normal (m), eq. switching_condition."""
        return float(self.config["epsilon_m"])

    def share_references(self, shared: SharedReferences | None) -> None:
        """Take the reference table of the next :meth:`reset` from ``shared`` (built there once for every
        flight of the plans); only for flights that do not replan, which would write into it. None:
        tabulate at every reset (the default)."""
        self._shared = shared

    def reset(self, trajectories: list[Trajectory], launches: list[Launch], horizon_s: float) -> None:
        shared = getattr(self, "_shared", None)
        build = ReferenceTable.build if shared is None else shared.table
        self.table = build(trajectories, self.vehicle, 1.0 / self.rate_hz, horizon_s,
                           use_plan_attitude=bool(self.config["use_plan_attitude"]))
        self._stage = np.full(len(trajectories), STAGE_PATH)
        self._t_switch = np.full(len(trajectories), np.inf)
        self._offset = np.zeros((len(trajectories), 3))
        self._offset_scale = np.zeros(len(trajectories))
        self._offset_t = np.zeros(len(trajectories))
        self._reset_state(len(trajectories))

    def motor_thrusts(self, torque_nm: np.ndarray, thrust_n: np.ndarray) -> np.ndarray:
        """(N, 4) motor thrusts for the torques (N, 3) and collective thrusts (N,) a subclass asks for,
        saturated as ``saturation_priority`` and ``thrust_boost_max`` say."""
        return motor_thrusts(self.vehicle, torque_nm, thrust_n, str(self.config["saturation_priority"]),
                             float(self.config["thrust_boost_max"]))

    def position_gains(self) -> tuple[np.ndarray, np.ndarray]:
        """(K_x, K_v), each (3,), of the position loop in acceleration units (1/s^2, 1/s): what the switch
        offset needs. A subclass implements it."""
        raise NotImplementedError(f"tracker '{self.name}': position_gains() is needed to switch plans "
                                  "(or set switch_offset_decay_s = 0)")

    def switch_plan(self, index: int, trajectory: Trajectory, from_t_s: float, until_t_s: float) -> None:
        """Re-tabulate flight ``index``'s reference from the tick at ``from_t_s`` to ``until_t_s``; the
        stage and the controller's memory stay as they are, and the jump of the position loop's command
        goes into the acceleration offset (module docstring)."""
        tab = self.table
        if tab is None:
            raise RuntimeError(f"tracker '{self.name}': switch_plan() before reset()")
        k = tab.index(from_t_s)
        old = tab.position_m[index, k].copy(), tab.velocity_mps[index, k].copy(), tab.acceleration_mps2[index, k].copy()
        tab.splice(index, trajectory, k, int(np.ceil(until_t_s / tab.dt_s - 1e-9)) + 1,
                   self.vehicle, use_plan_attitude=bool(self.config["use_plan_attitude"]))
        if float(self.config["switch_offset_decay_s"]) > 0:
            k_x, k_v = self.position_gains()
            new_acceleration = tab.acceleration_mps2[index, k]
            jump = (k_x * (old[0] - tab.position_m[index, k]) + k_v * (old[1] - tab.velocity_mps[index, k])
                    + old[2] - new_acceleration)
            offset = self._decayed(self._offset[index], self._offset_scale[index], self._offset_t[index],
                                   from_t_s, old[2]) + jump
            scale = 0.0
            if self.config["switch_offset_model"] == "thrust_scaled":
                f = numpy_backend.specific_thrust(self.vehicle.gravity_vector, new_acceleration)
                f2 = float(f @ f)
                if f2 > _MIN_THRUST_DIRECTION_MPS2 ** 2:
                    scale = float(offset @ f) / f2
                    offset = offset - scale * f
            self._offset[index] = offset
            self._offset_scale[index] = scale
            self._offset_t[index] = from_t_s

    def acceleration_offset(self, t_s: float, reference_acceleration_mps2: np.ndarray) -> np.ndarray:
        """The offset (N, 3) (m/s^2) added at ``t_s`` to the reference acceleration (N, 3) there (module
        docstring)."""
        return self._decayed(self._offset, self._offset_scale[:, None], self._offset_t[:, None], t_s,
                             reference_acceleration_mps2)

    def _decayed(self, offset: np.ndarray, scale: np.ndarray, t_switch_s: np.ndarray, t_s: float,
                 reference_acceleration_mps2: np.ndarray) -> np.ndarray:
        """``(offset + scale (a_ref - g)) exp(-(t_s - t_switch_s) / decay)``: the offset kept at a switch
        (additive part (..., 3), thrust scale and switch time broadcast against it) at ``t_s``."""
        decay = float(self.config["switch_offset_decay_s"])
        if decay <= 0:
            return np.zeros_like(offset)
        thrust = numpy_backend.specific_thrust(self.vehicle.gravity_vector, reference_acceleration_mps2)
        total = offset + scale * thrust
        return total * np.exp(-(t_s - t_switch_s) / decay)

    def _reset_state(self, n: int) -> None:
        """Clear the controller's memory for ``n`` flights."""

    def stage(self) -> np.ndarray:
        """Stage per flight (N,): 2 = path following, 3 = perch attitude."""
        return self._stage.copy()

    def _update_stage(self, position_m: np.ndarray, t_s: float) -> np.ndarray:
        """Apply eq. switching_condition at flight time ``t_s`` (within ``switch_window_s`` of each plan's
        end where that is > 0); returns the (N,) mask of flights in stage III."""
        close = self.surface_distance_m(position_m) < self.epsilon_m
        window = float(self.config["switch_window_s"])
        if window > 0:
            close &= t_s >= self.table.duration_s - window
        self._t_switch = np.where((self._stage != STAGE_PERCH) & close, t_s, self._t_switch)
        self._stage = np.where((self._stage == STAGE_PERCH) | close, STAGE_PERCH, STAGE_PATH)
        return self._stage == STAGE_PERCH

    def perch_reference(self, t_s: float, perch_attitude: np.ndarray, plan_rate_radps: np.ndarray):
        """Stage III's attitude target at ``t_s`` from ``R_P`` (N, 3, 3) (module docstring), and its
        feed-forward: ``(R_d (N, 3, 3), keep (N,), Omega_d (N, 3), dOmega_d (N, 3))``. ``keep`` marks the
        flights that follow the plan's rotation, ``Q R_ref(t)`` with ``Q`` the smallest rotation taking the
        plan's final thrust axis onto ``R_P e3`` (``perch_turn = "step"``), or that turn taken gradually,
        ``Q(s) = exp(s theta n)``, ``s`` from 0 at the switch to 1 at the plan's end (``"blend"``); their
        rates are the plan's ``plan_rate_radps`` (N, 3) plus those of ``Q(s)``. The others get ``R_P``
        and zero rates."""
        tab = self.table
        n = len(tab.duration_s)
        keep = np.zeros(n, dtype=bool)
        if self.config["perch_rate_feedforward"]:
            keep = t_s < tab.duration_s
        zero = np.zeros((n, 3))
        if not np.any(keep):
            return perch_attitude, keep, zero, zero
        r_ref = tab.attitude[:, self._reference(t_s)]
        if self.config["perch_turn"] == "step":
            q = tilt_to_thrust_axis(tab.end_attitude, perch_attitude[:, :, 2]) @ transpose(tab.end_attitude)
            rate, accel = plan_rate_radps, zero
        else:
            a, b = tab.end_attitude[:, :, 2], perch_attitude[:, :, 2]
            cross = np.cross(a, b)
            sin = np.linalg.norm(cross, axis=-1)
            angle = np.arctan2(sin, np.sum(a * b, axis=-1))
            axis = np.where((sin > 1e-12)[:, None], cross / np.maximum(sin, 1e-12)[:, None], tab.end_attitude[:, :, 0])
            span = np.maximum(tab.duration_s - np.minimum(self._t_switch, t_s), tab.dt_s)
            s = np.clip((t_s - self._t_switch) / span, 0.0, 1.0)
            q = axis_angle(axis, s * angle)
            turn_world = axis * (np.where(s < 1.0, angle / span, 0.0))[:, None]
            turn = matvec(transpose(q @ r_ref), turn_world)  # Q(s)'s rate in the target's body axes
            rate = plan_rate_radps + turn
            accel = -np.cross(plan_rate_radps, turn)  # d/dt (R_d^T w) for a fixed world rate w
        anchored = q @ r_ref
        keep3 = keep[:, None]
        return (np.where(keep[:, None, None], anchored, perch_attitude), keep,
                np.where(keep3, rate, 0.0), np.where(keep3, accel, 0.0))

    def motor_lag_lead(self, k: int, lag_s: float) -> tuple[np.ndarray, np.ndarray]:
        """``lag_s`` times the rates of change of the reference's angular acceleration (N, 3) and
        collective thrust (N,) at tick ``k``: the leads of the module docstring ("Motors that lag"),
        from central differences of the table within each plan (one-sided at its first and last tick,
        zero past its last)."""
        tab = self.table
        rows = np.arange(len(tab.duration_s))
        last = np.minimum(np.floor(tab.duration_s / tab.dt_s + 1e-9).astype(int), len(tab.t_s) - 1)
        lo, hi = np.minimum(max(k - 1, 0), last), np.minimum(k + 1, last)
        moving = hi > lo
        scale = np.where(moving, lag_s / (np.maximum(hi - lo, 1) * tab.dt_s), 0.0)
        accel = scale[:, None] * (tab.body_accel_radps2[rows, hi] - tab.body_accel_radps2[rows, lo])
        thrust = scale * (tab.thrust_n[rows, hi] - tab.thrust_n[rows, lo])
        return accel, thrust

    def _reference(self, t_s: float):
        """Reference tick index for time ``t_s``."""
        if self.table is None:
            raise RuntimeError(f"tracker '{self.name}': command() before reset()")
        return self.table.index(t_s)
