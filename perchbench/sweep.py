"""Robustness sweeps: a grid of plant parameters the planners and trackers do not know.

``--param NAME=START:STOP:COUNT`` gives COUNT evenly spaced values from START to STOP (COUNT = 1:
START alone); several ``--param`` make a grid. Every grid point is a scenario (the base scenario with
those fields changed) named ``NAME=VALUE[;NAME=VALUE]``, and the harness flies the same seeded
launches for every planner x tracker at every point.

Parameter names are the scalar fields of :class:`perchbench.problem.scenario.Scenario` (``SWEEP_PARAMS``),
plus ``wind_x_mps``, ``wind_y_mps``, ``wind_z_mps`` for the components of the constant wind. Wind and
gusts act through the drag coefficient: sweep them on a base scenario that has one (``--scenario
wind``), or sweep ``drag_coefficient_nspm`` too.

A name ``SCOPE.KEY`` sweeps a numeric setting of a planner or tracker of the run instead
(``collocation.weight_time=0.02:0.2:4``, ``pd-geometric.design.attitude_zeta=0.7:1.0:4``): the plant
is the base scenario's, and at each point that component is built with ``KEY`` set to the value (the
other components of the run keep their settings, as references). Plant and setting parameters mix in
one grid. The harness checks that the scope is in the run and that the component accepts the value.

``surface.incline_deg`` and ``surface.heading_deg`` sweep the perch surface (:mod:`perchbench.problem.surface`):
each point perches on the run's surface with that field changed, its launches drawn in front of it, on
the base scenario's plant; results carry the point's ``incline_deg``. ``surface.speed_mps`` sweeps the
speed of a constant-velocity motion (``--surface moving-1mps``: along its fixed direction; a random
direction keeps being drawn per launch); results carry ``surface_speed_mps``.

``replan_hz`` sweeps the replan rate (``--replan``; :mod:`perchbench.replanning`): at each point the flights
replan that many times per second (0: one plan per launch), on the base scenario's plant.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from perchbench.errors import UserInputError
from perchbench.problem.scenario import Scenario

SWEEP_PARAMS = {
    "mass_scale": "plant mass / model mass",
    "inertia_scale": "plant inertia / model inertia",
    "motor_time_constant_s": "plant motor lag (s)",
    "actuation_delay_s": "actuation delay (s)",
    "thrust_scale": "plant thrust per command (thrust-coefficient error)",
    "position_noise_m": "position noise SD (m)",
    "velocity_noise_mps": "velocity noise SD (m/s)",
    "attitude_noise_rad": "attitude noise SD (rad)",
    "body_rate_noise_radps": "body-rate noise SD (rad/s)",
    "accelerometer_noise_mps2": "accelerometer noise SD (m/s^2; the trackers that read one)",
    "gust_sd_mps": "gust SD (m/s)",
    "gust_time_constant_s": "gust correlation time (s)",
    "drag_coefficient_nspm": "linear drag coefficient (N s/m)",
    "wind_x_mps": "constant wind along x (m/s)",
    "wind_y_mps": "constant wind along y (m/s)",
    "wind_z_mps": "constant wind along z (m/s)",
    "surface_position_noise_m": "surface perch-point measurement noise SD (m)",
    "surface_velocity_noise_mps": "surface velocity measurement noise SD (m/s)",
    "surface_attitude_noise_rad": "surface orientation measurement noise SD (rad)",
    "surface_delay_s": "surface measurement delay (s)",
}
_WIND_AXIS = {"wind_x_mps": 0, "wind_y_mps": 1, "wind_z_mps": 2}
RUN_SETTING_PARAMS = {"replan_hz": ("replan", "hz", "replans per second")}
SURFACE_PARAMS = {"surface.incline_deg": "surface incline (deg)", "surface.heading_deg": "surface heading (deg)",
                  "surface.speed_mps": "surface speed (m/s; of a constant-velocity motion)"}
"""Sweepable fields of the perch surface (each point's launches are drawn in front of its surface)."""
"""Sweepable settings of the run itself: name -> (scope, key, label)."""
MAX_COUNT = 1000
"""The most values one ``--param`` takes."""
MAX_POINTS = 10_000
"""The most grid points of one sweep (each is a scenario flown by every planner x tracker)."""


@dataclass(frozen=True)
class SweepParam:
    name: str
    values: tuple[float, ...]

    def to_dict(self) -> dict:
        label = (SWEEP_PARAMS.get(self.name) or SURFACE_PARAMS.get(self.name)
                 or (RUN_SETTING_PARAMS[self.name][2] if self.name in RUN_SETTING_PARAMS else f"{self.name} (setting)"))
        return {"name": self.name, "values": list(self.values), "label": label}


def parse_param(text: str) -> SweepParam:
    """``NAME=START:STOP:COUNT`` -> :class:`SweepParam`; errors name what is wrong and what is allowed."""
    if "=" not in text:
        raise UserInputError(f"--param expects NAME=START:STOP:COUNT, got '{text}'")
    name, spec = (part.strip() for part in text.split("=", 1))
    if name not in SWEEP_PARAMS and name not in RUN_SETTING_PARAMS and not is_setting(name):
        raise UserInputError(f"--param: unknown parameter '{name}'; allowed: "
                             f"{', '.join([*SWEEP_PARAMS, *RUN_SETTING_PARAMS, *SURFACE_PARAMS])}, "
                             f"or SCOPE.KEY for a planner or tracker setting (e.g. minsnap.body_rate_max_radps)")
    parts = spec.split(":")
    if len(parts) != 3:
        raise UserInputError(f"--param {name}: expected START:STOP:COUNT, got '{spec}'")
    try:
        start, stop = float(parts[0]), float(parts[1])
        count = int(parts[2])
    except ValueError:
        raise UserInputError(f"--param {name}: START and STOP must be numbers and COUNT a whole number, got '{spec}'") from None
    if not 1 <= count <= MAX_COUNT or not np.isfinite(start) or not np.isfinite(stop):
        raise UserInputError(f"--param {name}: COUNT must be in [1, {MAX_COUNT}] and START, STOP finite, got '{spec}'")
    values = tuple(float(v) for v in np.linspace(start, stop, count)) if count > 1 else (start,)
    for v in values:
        _check_value(name, v)
    return SweepParam(name, tuple(round(v, 12) for v in values))


def is_setting(name: str) -> bool:
    """True for a planner / tracker setting ``SCOPE.KEY`` (as opposed to a plant parameter)."""
    scope, _, key = name.partition(".")
    return bool(scope.strip()) and bool(key.strip()) and all(part.strip() for part in key.split("."))


def setting_overrides(point: dict[str, float]) -> dict[str, dict]:
    """The planner / tracker settings of a grid point as ``--set``-style overrides
    ``{scope: {key: value}}`` (``SCOPE.TABLE.KEY`` nests)."""
    out: dict[str, dict] = {}
    for name, value in point.items():
        if name in RUN_SETTING_PARAMS:
            scope, key, _ = RUN_SETTING_PARAMS[name]
            out.setdefault(scope, {})[key] = value
            continue
        if not is_setting(name):
            continue
        scope, *tables, leaf = name.split(".")
        node = out.setdefault(scope, {})
        for table in tables:
            node = node.setdefault(table, {})
        node[leaf] = value
    return out


def _check_value(name: str, value: float) -> None:
    if is_setting(name):
        return  # checked by the component (Harness)
    if name in RUN_SETTING_PARAMS:
        from perchbench.replanning import ReplanSettings

        try:
            ReplanSettings(hz=value)
        except UserInputError as err:
            raise UserInputError(f"--param {name}: value {value:g} is not allowed ({str(err).split(': ', 1)[-1]})") from None
        return
    try:
        apply_point(Scenario(name="check"), {name: value})
    except UserInputError as err:
        raise UserInputError(f"--param {name}: value {value:g} is not allowed ({str(err).split(': ', 1)[-1]})") from None


def apply_point(base: Scenario, point: dict[str, float]) -> Scenario:
    """``base`` with the swept plant fields set, named after the whole point (settings included)."""
    values = {k: v for k, v in point.items() if k not in _WIND_AXIS and k not in RUN_SETTING_PARAMS and not is_setting(k)}
    wind = list(base.wind_mps)
    for k, axis in _WIND_AXIS.items():
        if k in point:
            wind[axis] = point[k]
    name = ";".join(f"{k}={v:g}" for k, v in point.items())
    return base.with_values(name=name, wind_mps=tuple(wind), **values)


def sweep_scenarios(base: Scenario, params: list[SweepParam]) -> tuple[list[Scenario], list[dict]]:
    """One scenario per grid point, and the points ({"scenario": name, "values": {...}}); the settings
    of a point are ``setting_overrides(point["values"])``."""
    names = [p.name for p in params]
    if len(set(names)) != len(names):
        raise UserInputError(f"--param: each parameter once, got {', '.join(names)}")
    size = math.prod(len(p.values) for p in params)
    if size > MAX_POINTS:
        raise UserInputError(f"--param: the grid has {size} points; at most {MAX_POINTS} are allowed")
    scenarios, points = [], []
    for combo in itertools.product(*(p.values for p in params)):
        point = dict(zip(names, combo))
        sc = apply_point(base, point)
        scenarios.append(sc)
        points.append({"scenario": sc.name, "values": point})
    return scenarios, points
