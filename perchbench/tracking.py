"""The tracker interface: a batched feedback law from measured plant states to motor-thrust commands.

A tracker flies N vehicles at once. The simulator calls ``reset`` once per batch with the N planned
trajectories and launches, then ``command(t_s, state)`` every ``1 / rate_hz`` seconds; the returned
thrusts (N, 4) are held until the next call.

To add a tracker: subclass :class:`Tracker`, put its parameters in a TOML beside the module
(``config_file``, which must have ``rate_hz``), and register it under the ``perchbench.trackers``
entry-point group. ``trackers/template.py`` is a working example.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from perchbench.config import Range, check_ranges, load_defaults, merge_config
from perchbench.dynamics import State
from perchbench.launches import Launch, Target
from perchbench.trajectory import Trajectory
from perchbench.vehicle import Vehicle


RATE_RANGE = Range(0.0, 1e5, low_open=True)
"""Control rates a tracker may have (Hz); the simulator calls it at most once per plant step."""


class Tracker(ABC):
    """Base class of trackers.

    Class attributes:
        name: registry name (``--tracker NAME``).
        config_file: TOML of parameters and defaults.
        config_ranges: allowed values of numeric parameters (:class:`perchbench.config.Range`), on top of
            ``rate_hz`` in :data:`RATE_RANGE`; a value outside is a one-line input error before any work.
        requires_planner: if set, the only planner this tracker can be paired with (e.g. ``policy``
            needs ``rl``).
    """

    name: ClassVar[str] = ""
    config_file: ClassVar[Path | None] = None
    requires_planner: ClassVar[str | None] = None
    config_ranges: ClassVar[dict[str, Range]] = {}

    def __init__(self, vehicle: Vehicle, target: Target, config: dict[str, Any] | None = None):
        self.vehicle = vehicle
        self.target = target
        defaults = load_defaults(self.config_file) if self.config_file else {"rate_hz": 500.0}
        self.config = merge_config(defaults, config, f"tracker '{self.name}'")
        check_ranges(self.config, {"rate_hz": RATE_RANGE, **self.config_ranges}, f"tracker '{self.name}'")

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

    def stage(self) -> np.ndarray:
        """Current stage per flight (N,): 2 = path following, 3 = perch attitude. Optional."""
        return np.full(0, 2)
