"""The planner interface. A planner turns one launch state into a :class:`~perchbench.trajectory.Trajectory`
that ends at the perch point with the thrust axis horizontal.

To add a planner: subclass :class:`Planner`, put a TOML file of its parameters beside the module
(``config_file``), declare them in a settings dataclass (``config_schema``, fields made with
:func:`perchbench.config.setting`), and register it in your package's ``pyproject.toml``::

    [project.entry-points."perchbench.planners"]
    myplanner = "mypkg.myplanner:MyPlanner"

``planners/template.py`` is a complete, working example.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from perchbench.config import checked_settings, load_defaults, merge_config
from perchbench.errors import PlanFailed  # noqa: F401  (re-exported for planner authors)
from perchbench.problem.launches import Launch, Target
from perchbench.trajectory import Trajectory
from perchbench.problem.vehicle import Vehicle


class Planner(ABC):
    """Base class of planners.

    Class attributes:
        name: the registry name (``--planner NAME``).
        config_file: TOML of parameters and defaults (None: no parameters).
        config_schema: the settings dataclass that declares every parameter of ``config_file`` with its
            type and allowed values; an override that is unknown, of the wrong type or not allowed is a
            one-line input error before any work. None only for a planner without parameters.

    ``self.config`` is the plain dict of the checked settings (what ``config.json`` records). The harness
    calls ``setup()`` once (timed as the build time), then ``plan(launch)`` per launch (timed as the
    planning time). ``plan`` returns a Trajectory or raises :class:`PlanFailed` with a detail. With
    replanning (``--replan HZ``) the simulator also calls ``replan(state, t, previous)`` during each
    flight; the default plans from that state as from a launch.
    """

    name: ClassVar[str] = ""
    config_file: ClassVar[Path | None] = None
    config_schema: ClassVar[type | None] = None

    def __init__(self, vehicle: Vehicle, target: Target, config: dict[str, Any] | None = None):
        self.vehicle = vehicle
        self.target = target
        where = f"planner '{self.name}'"
        defaults = load_defaults(self.config_file) if self.config_file else {}
        if self.config_schema is None:
            if defaults:
                raise TypeError(f"{where}: {self.config_file} has settings, but no config_schema declares them")
            self.config = merge_config(defaults, config, where)  # no parameters: every override is unknown
        else:
            self.config = checked_settings(self.config_schema, defaults, config, where,
                                           str(self.config_file or f"{where} defaults"))

    def needs_compiling(self) -> bool:
        """True when ``setup`` will compile code that is not cached yet (the harness then prints a
        one-line notice, since the first run sits still for a while). Default: False."""
        return False

    def setup(self) -> None:
        """One-off work (building a solver); measured apart from the planning time."""

    @abstractmethod
    def plan(self, launch: Launch) -> Trajectory:
        """A trajectory from ``launch`` to the perch; raise :class:`PlanFailed` when there is none."""

    @property
    def replan_stop_time_s(self) -> float:
        """The shortest time to contact (s) at which a replan may still replace this planner's plan: the
        length of its perch manoeuvre, which a replan from the state of a vehicle that cannot follow it
        must not re-time. The replanner stops at the larger of this and ``replan.stop_time_s``
        (:mod:`perchbench.replanning`). Default: the planner's ``replan_stop_time_s`` setting where it
        has one, else 0."""
        return float(self.config.get("replan_stop_time_s", 0.0))

    def replan(self, state: np.ndarray, t_s: float, previous: Trajectory) -> Trajectory:
        """A trajectory from ``state`` to the perch, made during a flight (closed-loop replanning,
        :mod:`perchbench.replanning`); its own t = 0 is flight time ``t_s``.

        Args:
            state: (22,) the flat state to plan from (``perchbench.model.STATE_LAYOUT``): the measured
                state at ``t_s``, or with ``replan.start = "reference"`` the reference of the plan in
                effect at ``t_s``.
            t_s: flight time (s) of the new plan's start.
            previous: the newest plan of this flight, in flight time (``previous.sample(t_s)`` is its
                reference at ``t_s``; a :class:`~perchbench.trajectory.ShiftedTrajectory` whose ``plan``
                is this planner's own trajectory, for a warm start).

        Default: :meth:`plan` from ``state`` as from a launch (:meth:`Launch.from_state`), so that every
        planner replans. Raise :class:`PlanFailed` when there is no plan; the flight keeps the one it has.
        """
        return self.plan(Launch.from_state(-1, state))
