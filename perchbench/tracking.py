"""The tracker interface: a batched feedback law from measured plant states to motor-thrust commands.

A tracker flies N vehicles at once. The simulator calls ``reset`` once per batch with the N planned
trajectories and launches, then ``command(t_s, state)`` every ``1 / rate_hz`` seconds; the returned
thrusts (N, 4) are held until the next call. With replanning, ``switch_plan(i, trajectory, t, until)``
hands flight i a new plan at a control tick, before that tick's ``command``.

To add a tracker: subclass :class:`Tracker`, put its parameters in a TOML beside the module
(``config_file``, which must have ``rate_hz``), declare them in a settings dataclass that extends
:class:`TrackerSettings` (``config_schema``), and register it under the ``perchbench.trackers``
entry-point group. A tracker that sets ``uses_sensors`` also gets the tick's accelerometer and rotor
readings (:class:`SensorReadings`) through ``observe`` before each ``command``. ``trackers/template.py`` is a working example;
:class:`perchbench.staged_tracking.StagedReferenceTracker` is the base of the built-in feedback trackers.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from perchbench.config import Range, checked_settings, load_defaults, setting
from perchbench.model import State
from perchbench.problem.launches import Launch, Target
from perchbench.trajectory import Trajectory
from perchbench.problem.vehicle import Vehicle


RATE_RANGE = Range(0.0, 1e5, low_open=True)
"""Control rates a tracker may have (Hz); the simulator calls it at most once per plant step."""


@dataclass(frozen=True)
class TrackerSettings:
    """The settings every tracker has; a tracker's settings schema extends this dataclass
    (:func:`perchbench.config.setting` gives each field its allowed values; the TOML its default).

    Attributes:
        rate_hz: control rate (Hz), in :data:`RATE_RANGE`.
    """

    rate_hz: float = setting(RATE_RANGE)


@dataclass(frozen=True)
class SensorReadings:
    """What an inertial measurement unit and rotor-speed sensing read at a control tick (N flights).

    Attributes:
        specific_force_mps2: (N, 3) accelerometer, body axes: ``R^T (a - g)`` with ``a`` the plant's
            acceleration at the tick, plus the scenario's accelerometer noise (a hovering vehicle reads
            ``(0, 0, g)``).
        motor_thrust_n: (N, 4) the thrusts the motors produced over that step (the motor states with a
            motor lag, else the commands applied after the actuation delay), noise-free.
    """

    specific_force_mps2: np.ndarray
    motor_thrust_n: np.ndarray


class Tracker(ABC):
    """Base class of trackers.

    Class attributes:
        name: registry name (``--tracker NAME``).
        config_file: TOML of parameters and defaults (None: only ``rate_hz`` = 500 Hz).
        config_schema: the settings dataclass (a subclass of :class:`TrackerSettings`) that declares every
            parameter of ``config_file`` with its type and allowed values; an override that is unknown,
            of the wrong type or not allowed is a one-line input error before any work. None:
            :class:`TrackerSettings` (``rate_hz`` only).
        requires_planner: if set, the only planner this tracker can be paired with (e.g. ``policy``
            needs ``rl``).

    ``self.config`` is the plain dict of the checked settings (what ``config.json`` records).
    """

    name: ClassVar[str] = ""
    config_file: ClassVar[Path | None] = None
    config_schema: ClassVar[type[TrackerSettings] | None] = None
    requires_planner: ClassVar[str | None] = None
    in_default_runs: ClassVar[bool] = True
    """Whether a run that names no tracker (``compare``, ``sweep``, ``suite run``) flies this one; a tracker
    that costs far more per flight than the others sets False and is flown when named."""

    def __init__(self, vehicle: Vehicle, target: Target, config: dict[str, Any] | None = None):
        self.vehicle = vehicle
        self.target = target
        where = f"tracker '{self.name}'"
        defaults = load_defaults(self.config_file) if self.config_file else {"rate_hz": 500.0}
        schema = TrackerSettings if self.config_schema is None else self.config_schema
        if isinstance(schema, type) and issubclass(schema, TrackerSettings):
            self.config = checked_settings(schema, defaults, config, where,
                                           str(self.config_file or f"{where} defaults"))
        else:
            raise TypeError(f"{where}: config_schema must be a dataclass extending TrackerSettings, got {schema!r}")

    @property
    def rate_hz(self) -> float:
        """Control rate (Hz)."""
        return float(self.config.get("rate_hz", 500.0))

    @abstractmethod
    def reset(self, trajectories: list[Trajectory], launches: list[Launch], horizon_s: float) -> None:
        """Prepare for a batch of flights lasting at most ``horizon_s``."""

    @abstractmethod
    def command(self, t_s: float, state: State) -> np.ndarray:
        """Motor-thrust commands (N, 4) in N for the measured states at time ``t_s``."""

    uses_sensors: ClassVar[bool] = False
    """Whether the simulator hands this tracker the vehicle's inertial and rotor readings each tick
    (:meth:`observe`), beside the measured state."""

    def observe(self, readings: "SensorReadings") -> None:
        """The readings of the tick whose :meth:`command` follows (only with ``uses_sensors``)."""

    surface_poses = None
    """On a moving surface, or one the scenario measures with error, its poses at the tick as the vehicle
    estimates them (a :class:`~perchbench.problem.surface_track.SurfacePoses` of N flights, set by
    :meth:`observe_surface`); None on a static surface seen exactly."""

    follows_surface: ClassVar[bool] = True
    """Whether the tracker flies to the surface it is handed each tick (:meth:`observe_surface`). A tracker
    that flies the fixed plane of its target only (False) is refused on a moving surface and on a
    scenario that measures the surface with error."""

    def observe_surface(self, poses) -> None:
        """The surface of the tick whose :meth:`command` follows, on a moving surface or one measured with
        error (the simulator calls it at every tick there; never on a static surface seen exactly). Kept
        in :attr:`surface_poses`, which :meth:`surface_normal` and :meth:`surface_distance_m` read."""
        self.surface_poses = poses

    def surface_normal(self) -> np.ndarray:
        """The outward normal: (3,) on a static surface, (N, 3) on a moving one (its poses of the tick)."""
        return self.target.normal if self.surface_poses is None else self.surface_poses.normal

    def surface_distance_m(self, position_m: np.ndarray) -> np.ndarray:
        """Signed distances (N,) of positions (N, 3) to the surface (the tick's on a moving one)."""
        poses = self.surface_poses
        return self.target.distance_m(position_m) if poses is None else poses.distance_m(position_m)

    def surface_acceleration_mps2(self) -> np.ndarray | float:
        """The acceleration (N, 3) of the frame the plans are flown in, to feed forward: the surface's as
        seen, where the simulator flies the plans relative to a moving surface
        (:class:`~perchbench.moving_frame.PlanFrames`); else 0."""
        poses = self.surface_poses
        return 0.0 if poses is None or poses.acceleration_mps2 is None else poses.acceleration_mps2

    def observe_active(self, active: np.ndarray) -> None:
        """Which flights (N,) of the batch still fly at the tick whose :meth:`command` follows (the
        others are frozen and their commands unused): a tracker that solves per flight may skip them."""

    def flight_columns(self, index: int) -> dict:
        """Result columns of flight ``index`` that the tracker measures itself (e.g. ``nmpc``'s solve times,
        :data:`perchbench.results_schema.TRACKER_COLUMNS`); called once the batch has flown. Empty by default."""
        return {}

    def stage(self) -> np.ndarray:
        """Current stage per flight (N,): 2 = path following, 3 = perch attitude. Optional."""
        return np.full(0, 2)

    def switch_plan(self, index: int, trajectory: Trajectory, from_t_s: float, until_t_s: float) -> None:
        """From the control tick at ``from_t_s`` on, flight ``index`` follows ``trajectory`` (in flight
        time: a replan, :class:`~perchbench.trajectory.ShiftedTrajectory`); the flight ends by
        ``until_t_s``, so the reference is needed on ``[from_t_s, until_t_s]`` only.

        The tracker keeps its memory (integrators, filters, stage), so that its command does not jump
        where the new plan agrees with the old one. Needed for replanning (``--replan``): a tracker that
        does not implement it is refused there with a one-line error."""
        raise NotImplementedError(f"tracker '{self.name}' cannot switch plans during a flight")

    @classmethod
    def can_switch_plans(cls) -> bool:
        """Whether this tracker implements :meth:`switch_plan` (and so flies with replanning)."""
        return cls.switch_plan is not Tracker.switch_plan
