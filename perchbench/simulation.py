"""Flying a batch of planned trajectories: tracker -> actuation delay -> plant (RK4) -> contact.

One call of :func:`fly` flies N launches at once with one tracker on one scenario's plant. Every plant
step (default 1 ms) integrates :mod:`perchbench.model` with the commands the tracker issued at its
own rate (default 500 Hz), delayed by the scenario's actuation delay, clipped to the motor limits and
scaled by its thrust error. The tracker sees the plant state plus the scenario's sensor noise; wind
and gusts act through a linear drag force ``c (w + gust - v)`` held over each step. Noise and gusts
are drawn per flight (``Scenario.flight_rng``, ``Scenario.gust_rng``), so a flight does not depend on
its batch. With a :class:`~perchbench.replanning.Replanner` the planner is called again during the
flight and each new plan takes over at a control tick (:mod:`perchbench.replanning`).
Each flight ends at the first of:

* ``contact``: the centre of mass crosses the surface plane (``n . (p - p*)`` from > 0 to <= 0); time and state are interpolated between
  the two plant steps around the crossing (``perchbench.problem.contact``);
* ``floor``: ``z <= floor_z``;
* ``diverged``: a non-finite state, or the vehicle farther than ``diverge_distance_m`` from the perch
  point;
* ``spin``: a body rate above ``diverge_body_rate_radps``;
* ``timeout``: ``timeout_after_plan_s`` past the end of the plan in effect (or ``max_time_s``) with no
  contact.

A finished flight is frozen while the rest of the batch flies on.

On a moving surface (:mod:`perchbench.problem.surface_motion`) the plane is the surface's at each step's
time: the contact is the first step whose signed distance to the moving plane goes from > 0 to <= 0, at
the time where the distance interpolated linearly over the step reaches 0 (the surface's pose there
recorded with the result); the trackers and the replanner are handed the surface's poses at each
control tick (:meth:`perchbench.tracking.Tracker.observe_surface`), and ``diverged`` counts from the
moving perch point. The trackers fly each plan relative to the surface as they see it: the measured state
they are handed is carried by the gap between the surface and the plan's prediction
(:class:`perchbench.moving_frame.PlanFrames`; ``relative_to_surface = false``: tracked in the
prediction), and the staged trackers feed the surface's acceleration forward (``surface_feedforward =
false``: they do not). A scenario that measures the surface with error (its ``surface_*`` fields) flies this
loop on any surface, static too: the trackers and the replanner see its estimate
(:mod:`perchbench.problem.surface_sensing`), the contact is with the surface itself.

With the ``se3`` tracker and no replanning the same loop runs compiled, flight by flight
(:mod:`perchbench.compiled_flight`: the loop ~9x faster, the same flights to 1e-9);
``SimulationConfig.compiled_loop = False`` keeps every batch on the loop written out here.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field, replace

import numpy as np

from perchbench.problem.contact import interpolate_crossing
from perchbench.model import Integrator, State, step
from perchbench.model.numpy_backend import derivative
from perchbench.errors import UserInputError
from perchbench.problem.launches import Launch, Target
from perchbench.reference import SharedReferences
from perchbench.replanning import Replanner, ReplanRecord
from perchbench.rotations import expm_so3
from perchbench.problem.scenario import Scenario
from perchbench.moving_frame import PlanFrames
from perchbench.problem.surface_sensing import SurfaceSensor
from perchbench.problem.surface_track import SurfacePoses, SurfaceTrack
from perchbench.problem.task import Outcome, crosses_surface
from perchbench.tracking import SensorReadings, Tracker
from perchbench.trajectory import Trajectory
from perchbench.problem.vehicle import Vehicle


INTEGRATORS = tuple(i.value for i in Integrator)
MAX_PLANT_STEPS = 1e6
"""The most plant steps one flight may take (``max_time_s / plant_dt_s``)."""


@dataclass(frozen=True)
class SimulationConfig:
    """Plant and termination settings (SI)."""

    plant_dt_s: float = 0.001
    integrator: str = "rk4"
    timeout_after_plan_s: float = 1.0
    max_time_s: float = 10.0
    diverge_distance_m: float = 10.0
    diverge_body_rate_radps: float = 100.0
    compiled_loop: bool = True
    relative_to_surface: bool = True
    surface_feedforward: bool = True

    def __post_init__(self) -> None:
        for key in ("compiled_loop", "relative_to_surface", "surface_feedforward"):
            if not isinstance(getattr(self, key), bool):
                raise UserInputError(f"simulation: '{key}' must be true or false, got {getattr(self, key)!r:.40}")
        if self.integrator not in INTEGRATORS:
            raise UserInputError(f"simulation: 'integrator' must be one of {', '.join(INTEGRATORS)}, got {self.integrator!r:.40}")
        ranges = {"plant_dt_s": (1e-6, 0.1), "timeout_after_plan_s": (0.0, 1e3), "max_time_s": (1e-3, 1e3),
                  "diverge_distance_m": (1e-3, 1e6), "diverge_body_rate_radps": (1e-3, 1e6)}
        for key, (low, high) in ranges.items():
            value = getattr(self, key)
            if not (isinstance(value, (int, float)) and low <= value <= high):
                raise UserInputError(f"simulation: '{key}' must be a number in [{low:g}, {high:g}], got {value!r:.40}")
        if self.max_time_s / self.plant_dt_s > MAX_PLANT_STEPS:
            raise UserInputError(f"simulation: max_time_s / plant_dt_s = {self.max_time_s / self.plant_dt_s:.3g} plant "
                                 f"steps per flight; at most {MAX_PLANT_STEPS:g} are allowed")


@dataclass
class FlightLog:
    """Plant trace of one flight at every plant step (K steps).

    Attributes:
        t_s: (K,); state: (K, 22) in the layout of ``perchbench.model.STATE_LAYOUT``;
        thrust_n: (K, 4) thrusts commanded to the motors over the step that starts at t_s (after the
        actuation delay, clipping and the thrust error); produced_thrust_n: (K, 4) thrusts the motors
        produce at t_s (the motor state; the command itself with ideal motors); ref_position_m: (K, 3);
        stage: (K,) tracker stage (2 path following, 3 perch attitude; 0 when the tracker has none).
        plan: (K,) which plan is in effect (0: the launch plan, j: the j-th replan that took over).
    """

    t_s: np.ndarray
    state: np.ndarray
    thrust_n: np.ndarray
    ref_position_m: np.ndarray
    stage: np.ndarray
    produced_thrust_n: np.ndarray | None = None
    plan: np.ndarray | None = None


@dataclass
class FlightResult:
    """How one flight ended, and the state there (contact state interpolated at the wall).

    Attributes:
        outcome: the :class:`perchbench.problem.task.Outcome` label: ``contact``, ``floor``, ``diverged``, ``spin``
            or ``timeout``.
        time_s: time of the event.
        position_m, velocity_mps, body_rate_radps: (3,); rotation: (3, 3) at that time.
        tracking_rms_m: RMS position error against the plan in effect over the control ticks flown.
        log: the plant trace when recorded, else None.
        replans: the flight's :class:`~perchbench.replanning.ReplanRecord` when it replanned, else None.
        surface: on a moving surface, its pose at the event (:class:`~perchbench.problem.surface_track.SurfacePoses`,
            N = 1), else None.
        tracker_columns: the columns the tracker measured for the flight (:meth:`Tracker.flight_columns`).
    """

    outcome: str
    time_s: float
    position_m: np.ndarray
    velocity_mps: np.ndarray
    rotation: np.ndarray
    body_rate_radps: np.ndarray
    tracking_rms_m: float
    log: FlightLog | None = field(default=None, repr=False)
    replans: ReplanRecord | None = None
    tracker_columns: dict | None = None
    surface: SurfacePoses | None = None


class _Disturbances:
    """Per-flight sensor noise (at control ticks; the accelerometer's only for a tracker that reads one)
    and gusts (at plant steps), drawn up front."""

    def __init__(self, scenario: Scenario, launches: list[Launch], seed: int, n_ticks: int, n_steps: int,
                 dt: float, accelerometer: bool = False):
        self.scenario = scenario
        n = len(launches)
        self.noise = None
        self.gust = None
        self.accel_noise = None
        if accelerometer and scenario.accelerometer_noise_mps2 > 0:
            self.accel_noise = np.stack([scenario.accelerometer_rng(seed, la.index).standard_normal((n_ticks, 3))
                                         for la in launches]) * scenario.accelerometer_noise_mps2
        if not (scenario.has_sensor_noise or (scenario.has_aerodynamics and scenario.gust_sd_mps > 0)):
            return
        from scipy.signal import lfilter  # ~1 s to import: only runs with gusts or noise pay it

        sd = np.repeat([scenario.position_noise_m, scenario.velocity_noise_mps, scenario.attitude_noise_rad,
                        scenario.body_rate_noise_radps], 3)
        noise = np.zeros((n, n_ticks, 12))
        gust = np.zeros((n, n_steps + 1, 3))
        decay = np.exp(-dt / scenario.gust_time_constant_s)
        kick = np.sqrt(1.0 - decay ** 2)
        for i, launch in enumerate(launches):
            noise[i] = scenario.flight_rng(seed, launch.index).standard_normal((n_ticks, 12)) * sd
            xi = scenario.gust_rng(seed, launch.index).standard_normal((n_steps + 1, 3)) * scenario.gust_sd_mps
            # first-order Gauss-Markov: g_0 = xi_0, g_k = decay g_(k-1) + kick xi_k
            xi[0] /= kick
            gust[i] = lfilter([kick], [1.0, -decay], xi, axis=0)
        if scenario.has_sensor_noise:
            self.noise = noise
        if scenario.has_aerodynamics and scenario.gust_sd_mps > 0:
            self.gust = gust

    def measure(self, state: State, tick: int) -> State:
        """What the tracker sees at control tick ``tick``."""
        if self.noise is None:
            return state
        nz = self.noise[:, tick]
        out = state.copy()
        out.array[:, 0:3] += nz[:, 0:3]
        out.array[:, 3:6] += nz[:, 3:6]
        out.array[:, 6:15] = (state.rotation @ expm_so3(nz[:, 6:9])).reshape(-1, 9)
        out.array[:, 15:18] += nz[:, 9:12]
        return out

    def accelerometer(self, tick: int) -> np.ndarray | None:
        """Accelerometer noise (N, 3) at control tick ``tick`` (None: none)."""
        return None if self.accel_noise is None else self.accel_noise[:, tick]

    def force(self, state: State, k: int) -> np.ndarray | None:
        """World force (N, 3) on the vehicles over plant step ``k`` (None: no aerodynamics)."""
        sc = self.scenario
        if not sc.has_aerodynamics:
            return None
        air = np.asarray(sc.wind_mps, dtype=float)
        if self.gust is not None:
            air = air + self.gust[:, k]
        return sc.drag_coefficient_nspm * (air - state.velocity_mps)


def initial_state(vehicle: Vehicle, launches: list[Launch]) -> State:
    """Plant state at launch (:meth:`perchbench.problem.launches.Launch.state` of each launch)."""
    return State(np.stack([la.state(vehicle) for la in launches]))


def fly(tracker: Tracker, plant_vehicle: Vehicle, scenario: Scenario, target: Target,
        trajectories: list[Trajectory], launches: list[Launch],
        config: SimulationConfig = SimulationConfig(), record=(), seed: int = 0,
        replanner: Replanner | None = None, shared: SharedReferences | None = None) -> list[FlightResult]:
    """Fly ``launches[i]`` along ``trajectories[i]`` for all i at once; see the module docstring.

    Args:
        tracker: constructed with the nominal vehicle; ``reset`` is called here.
        plant_vehicle: the vehicle the plant integrates (``scenario.plant_vehicle(nominal)``).
        scenario: supplies the actuation delay.
        record: indices of flights whose full plant trace is kept (``FlightResult.log``).
        seed: run seed; with the launch index it seeds each flight's noise and gusts.
        replanner: replans during the flights (None: the launch plans are flown to the end).
        shared: the references of these plans, built once for every flight of them that does not replan
            (:class:`~perchbench.reference.SharedReferences`; the trackers' tables and the reference
            positions of the tracking error); None: built for this call.
    """
    n = len(launches)
    dt = config.plant_dt_s
    durations = np.array([tr.duration for tr in trajectories])
    end_time = np.minimum(durations + config.timeout_after_plan_s, config.max_time_s)
    # a replan may end later than the launch plan: the tables then cover the longest flight allowed
    horizon = config.max_time_s if replanner is not None else float(end_time.max())
    if replanner is not None:
        shared = None  # a replan writes into the tables
    if hasattr(tracker, "share_references"):
        tracker.share_references(shared)
    tracker.reset(trajectories, launches, horizon)
    ratio = max(1, int(round(1.0 / (tracker.rate_hz * dt))))
    n_steps = int(np.ceil(horizon / dt))
    delay_steps = int(round(scenario.actuation_delay_s / dt))

    state = initial_state(plant_vehicle, launches)
    hover = np.full((n, 4), plant_vehicle.hover_thrust_n / 4)
    pipeline = deque([hover.copy() for _ in range(delay_steps)])
    lo, hi = plant_vehicle.thrust_min_n, plant_vehicle.thrust_max_n

    ticks = np.arange(0, n_steps + 1, ratio) * dt
    sensing = bool(getattr(tracker, "uses_sensors", False))
    disturbance = _Disturbances(scenario, launches, seed, len(ticks), n_steps, dt, accelerometer=sensing)
    ref_tick = (shared.positions(trajectories, ticks) if shared is not None  # (N, ticks, 3)
                else np.stack([tr.sample(ticks).position_m for tr in trajectories]))
    sq_err = np.zeros(n)
    n_err = np.zeros(n)
    plan_index = np.zeros(n, dtype=int)

    record = sorted(set(int(i) for i in record))
    logs = {i: {"t": [], "x": [], "u": [], "stage": [], "plan": []} for i in record}
    ref_log = {i: trajectories[i].sample(np.arange(n_steps + 1) * dt).position_m for i in record}

    estimated = target.surface.moves or scenario.senses_surface_with_error
    track = (SurfaceTrack.of_launches(target.surface, target.point_m, [la.index for la in launches], seed)
             if estimated else None)
    sensor = (SurfaceSensor(track, scenario, [la.index for la in launches], seed, len(ticks), ratio * dt)
              if scenario.senses_surface_with_error else None)
    if config.compiled_loop and track is None:
        from perchbench import compiled_flight

        if compiled_flight.supports(tracker, replanner, len(record), n_steps):
            return compiled_flight.fly_batch(tracker, plant_vehicle, scenario, target, state, end_time, n_steps,
                                             ratio, dt, delay_steps, disturbance, ref_tick, record, ref_log, config)

    active = np.ones(n, dtype=bool)
    results: list[FlightResult | None] = [None] * n
    command = hover.copy()
    produced = hover * scenario.thrust_scale  # the thrusts applied over the last plant step (at launch: hover)
    poses = None if track is None else track.at(0.0)
    frames = (PlanFrames(trajectories, config.surface_feedforward)
              if track is not None and config.relative_to_surface else None)
    if replanner is not None:
        replanner.reset(trajectories, ratio * dt, relative_to_surface=frames is not None)
    for k in range(n_steps):
        t = k * dt
        if k % ratio == 0:
            tick = k // ratio
            measured = disturbance.measure(state, tick)
            seen = poses if sensor is None else sensor.at(tick)  # what the vehicle sees of the surface
            if seen is not None and not config.relative_to_surface:  # no frame to feed forward
                tracker.observe_surface(replace(seen, acceleration_mps2=None))
            if replanner is not None:
                # what the vehicle knows: the measured kinematics and the thrusts it last commanded
                known = measured.array.copy()
                known[:, 18:22] = command
                for i, plan in replanner.update(tick, known, active, surface=seen):
                    end_time[i] = min(plan.duration + config.timeout_after_plan_s, config.max_time_s)
                    tracker.switch_plan(i, plan if frames is None else frames.in_frame(i, plan), t, float(end_time[i]))
                    last_tick = min(int(np.ceil(end_time[i] / (ratio * dt))) + 1, len(ticks) - 1)
                    ref_tick[i, tick:last_tick + 1] = plan.sample(ticks[tick:last_tick + 1]).position_m
                    if i in ref_log:
                        last_step = min(int(np.ceil(end_time[i] / dt)) + 1, n_steps)
                        ref_log[i][k:last_step + 1] = plan.sample(np.arange(k, last_step + 1) * dt).position_m
                    plan_index[i] += 1
            if frames is not None:  # the plan flown relative to the surface as seen (moving_frame.PlanFrames)
                measured, seen_in_plan = frames.carry(measured, seen, t)
                tracker.observe_surface(seen_in_plan)
            if sensing:
                tracker.observe(_readings(plant_vehicle, state, produced, disturbance.accelerometer(tick),
                                          disturbance.force(state, k)))
            tracker.observe_active(active)
            command = np.clip(tracker.command(t, measured), lo, hi)
            err = np.linalg.norm(state.position_m - ref_tick[:, tick], axis=-1)
            sq_err[active] += err[active] ** 2
            n_err[active] += 1
        if delay_steps:
            pipeline.append(command)
            applied = pipeline.popleft()
        else:
            applied = command
        if scenario.thrust_scale != 1.0:
            applied = applied * scenario.thrust_scale
        stage = tracker.stage()
        for i in record:
            if active[i]:
                _log_step(logs[i], t, state.array[i], applied[i], stage[i] if stage.size else 0, plan_index[i])
        new = step(plant_vehicle, state, applied, dt, config.integrator, disturbance.force(state, k))
        if sensing:
            produced = applied
        x_old, x_new = state.array, new.array
        finite = np.all(np.isfinite(x_new), axis=1)
        if poses is None:
            d_old, d_new, point = target.distance_m(x_old[:, 0:3]), target.distance_m(x_new[:, 0:3]), target.point_m
        else:
            after = track.at(t + dt)
            d_old, d_new, point = poses.distance_m(x_old[:, 0:3]), after.distance_m(x_new[:, 0:3]), after.point_m
        crossed = active & finite & crosses_surface(d_old, d_new)
        floor = active & finite & ~crossed & (x_new[:, 2] <= target.floor_z_m)
        far = np.linalg.norm(x_new[:, 0:3] - point, axis=1) > config.diverge_distance_m
        diverged = active & ~crossed & ~floor & (~finite | far)
        spin = (active & ~crossed & ~floor & ~diverged
                & (np.linalg.norm(x_new[:, 15:18], axis=1) > config.diverge_body_rate_radps))
        timeout = active & ~crossed & ~floor & ~diverged & ~spin & (t + dt >= end_time - 1e-12)
        rms = np.sqrt(sq_err / np.maximum(n_err, 1))
        for i in np.flatnonzero(crossed):
            if track is None:
                c = interpolate_crossing(x_old[i], x_new[i], t, dt, target)
                results[i] = FlightResult(Outcome.CONTACT.label, c.time_s, c.position_m, c.velocity_mps, c.rotation,
                                          c.body_rate_radps, float(rms[i]))
            else:
                c, at_contact = interpolate_moving_crossing(x_old[i], x_new[i], t, dt, float(d_old[i]),
                                                            float(d_new[i]), track, int(i))
                results[i] = FlightResult(Outcome.CONTACT.label, c.time_s, c.position_m, c.velocity_mps, c.rotation,
                                          c.body_rate_radps, float(rms[i]), surface=at_contact)
        for outcome, mask in ((Outcome.FLOOR, floor), (Outcome.DIVERGED, diverged), (Outcome.SPIN, spin),
                              (Outcome.TIMEOUT, timeout)):
            for i in np.flatnonzero(mask):
                xs = x_new[i] if np.all(np.isfinite(x_new[i])) else x_old[i]
                results[i] = FlightResult(outcome.label, t + dt, xs[0:3].copy(), xs[3:6].copy(),
                                          xs[6:15].reshape(3, 3).copy(), xs[15:18].copy(), float(rms[i]),
                                          surface=None if track is None else after.row(int(i)))
        ended = crossed | floor | diverged | spin | timeout
        if np.any(ended):
            for i in np.flatnonzero(ended):
                if i in logs:  # the final state, so the trace reaches the event
                    _log_step(logs[i], t + dt, x_new[i] if finite[i] else x_old[i], applied[i],
                              stage[i] if stage.size else 0, plan_index[i])
            active &= ~ended
        if not np.any(active):
            break
        x_new[~active] = x_old[~active]  # freeze finished flights
        state = new
        if track is not None:
            poses = after

    for i in record:
        lg = logs[i]
        k_len = len(lg["t"])
        x_log, u_log = np.array(lg["x"]), np.array(lg["u"])
        produced = x_log[:, 18:22] if plant_vehicle.motor_time_constant_s > 0 else u_log
        results[i].log = FlightLog(np.array(lg["t"]), x_log, u_log, ref_log[i][:k_len], np.array(lg["stage"]),
                                   produced, np.array(lg["plan"]))
    if replanner is not None:
        for i in range(n):
            results[i].replans = replanner.records[i]
    for i in range(n):
        results[i].tracker_columns = tracker.flight_columns(i)
    return results  # type: ignore[return-value]


def interpolate_moving_crossing(x_before: np.ndarray, x_after: np.ndarray, t_before_s: float, dt_s: float,
                                d_before: float, d_after: float, track: SurfaceTrack, index: int):
    """The contact of flight ``index`` with its moving plane: ``(ContactState, SurfacePoses)`` at the time
    where the signed distance, interpolated linearly from ``d_before`` (at ``t_before_s``, > 0) to
    ``d_after`` (a step later, <= 0), reaches 0; the state is interpolated there and its position
    projected onto the plane of the surface's pose at that time."""
    from perchbench.problem.contact import ContactState
    from perchbench.problem.task import interpolate_state, surface_crossing_fraction
    from perchbench.rotations import project_to_so3

    alpha = surface_crossing_fraction(d_before, d_after)
    x = np.empty_like(x_before)
    interpolate_state(x_before, x_after, alpha, x)
    t_c = float(t_before_s + alpha * dt_s)
    pose = track.one(index, t_c)
    n = pose.normal[0]
    pos = x[0:3] - float(n @ (x[0:3] - pose.point_m[0])) * n
    state = ContactState(t_c, pos, x[3:6].copy(), project_to_so3(x[6:15].reshape(3, 3)), x[15:18].copy())
    return state, pose


def _readings(vehicle: Vehicle, state: State, applied: np.ndarray, noise: np.ndarray | None,
              force: np.ndarray | None) -> SensorReadings:
    """The tick's :class:`~perchbench.tracking.SensorReadings`: the specific force ``R^T (a - g)`` with ``a``
    the plant's acceleration at the tick (its model at the tick's state, under the thrusts the motors
    produce and the tick's aerodynamic force), and those thrusts: the motor states with a motor lag, else
    ``applied``, the commands applied over the plant step that ends at the tick."""
    x = state.array
    motors = x[:, 18:22].copy() if vehicle.motor_time_constant_s > 0 else np.array(applied, dtype=float)
    accel = derivative(vehicle.model_parameters, x, motors, force)[:, 3:6]
    specific = np.einsum("nji,nj->ni", state.rotation, accel - vehicle.gravity_vector)
    if noise is not None:
        specific = specific + noise
    return SensorReadings(specific, motors)


def _log_step(log: dict, t: float, x: np.ndarray, applied: np.ndarray, stage: int, plan: int) -> None:
    log["t"].append(t)
    log["x"].append(x.copy())
    log["u"].append(applied.copy())
    log["stage"].append(stage)
    log["plan"].append(int(plan))
