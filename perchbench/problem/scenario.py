"""Scenarios: how the plant differs from the model the planners and trackers use. A scenario is data:
a TOML file in ``presets/scenarios/`` (or any path); every field is optional::

    [scenario]
    name = "mismatch"
    mass_scale = 1.15              # plant mass = nominal x scale
    inertia_scale = 1.20           # plant inertia = nominal x scale
    motor_time_constant_s = 0.03   # plant motor lag (omit: the vehicle's own)
    actuation_delay_s = 0.01       # commands reach the motors this much later
    thrust_scale = 1.0             # thrust-coefficient error: each motor gives scale x its command
    position_noise_m = 0.0         # white Gaussian noise (SD) on what the tracker measures, per tick
    velocity_noise_mps = 0.0
    attitude_noise_rad = 0.0       # rotation vector noise, body frame
    body_rate_noise_radps = 0.0
    accelerometer_noise_mps2 = 0.0 # on the specific force of the trackers that read an accelerometer (SD per tick, body axes)
    wind_mps = [0.0, 0.0, 0.0]     # constant wind velocity (world)
    gust_sd_mps = 0.0              # gusts: Ornstein-Uhlenbeck process per axis with this SD ...
    gust_time_constant_s = 0.5     # ... and this correlation time
    drag_coefficient_nspm = 0.0    # aerodynamic force c (wind + gust - v); 0 = no aerodynamics
    surface_position_noise_m = 0.0     # what the vehicle estimates of the surface (default: exactly): an error
    surface_velocity_noise_mps = 0.0   # ... (SD per axis) on its perch point, its velocity and its
    surface_attitude_noise_rad = 0.0   # ... orientation (rotation vector, world), ...
    surface_noise_time_constant_s = 0.5  # ... each a Gauss-Markov error of this correlation time ...
    surface_delay_s = 0.0              # ... measured this long ago (perchbench/problem/surface_sensing.py)

Planners and trackers always keep the nominal vehicle. The ``surface_*`` fields make them see the
surface as a sensor would (:mod:`perchbench.problem.surface_sensing`); the contact is with the surface itself. Noise and gusts are drawn per flight from a
generator seeded by (run seed, launch index, scenario name), so a flight's disturbances do not depend
on which other flights share its batch or worker.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from perchbench.errors import UserInputError
from perchbench.tomlio import (check_name, get_float, get_name, get_string, get_table, get_vector, load_toml,
                               reject_unknown)
from perchbench.problem.vehicle import Vehicle

PRESET_DIR = Path(__file__).parent.parent / "presets" / "scenarios"
_NUMBER_FIELDS = {
    "mass_scale": 1.0, "inertia_scale": 1.0, "actuation_delay_s": 0.0, "thrust_scale": 1.0,
    "position_noise_m": 0.0, "velocity_noise_mps": 0.0, "attitude_noise_rad": 0.0,
    "body_rate_noise_radps": 0.0, "accelerometer_noise_mps2": 0.0, "gust_sd_mps": 0.0, "gust_time_constant_s": 0.5,
    "drag_coefficient_nspm": 0.0,
    "surface_position_noise_m": 0.0, "surface_velocity_noise_mps": 0.0, "surface_attitude_noise_rad": 0.0,
    "surface_noise_time_constant_s": 0.5, "surface_delay_s": 0.0,
}
SURFACE_SENSING_FIELDS = ("surface_position_noise_m", "surface_velocity_noise_mps", "surface_attitude_noise_rad",
                          "surface_noise_time_constant_s", "surface_delay_s")
"""Fields :meth:`Scenario.to_dict` records only where they differ from their defaults, so that a scenario
which measures the surface exactly has the record (and the suite hashes) it had before they existed."""
_POSITIVE = {"mass_scale", "inertia_scale", "thrust_scale", "gust_time_constant_s"}
_FIELDS = set(_NUMBER_FIELDS) | {"name", "description", "motor_time_constant_s", "wind_mps"}
RANGES = {
    "mass_scale": 100.0, "inertia_scale": 100.0, "thrust_scale": 100.0, "motor_time_constant_s": 10.0,
    "actuation_delay_s": 1.0, "position_noise_m": 100.0, "velocity_noise_mps": 100.0, "attitude_noise_rad": 10.0,
    "body_rate_noise_radps": 100.0, "accelerometer_noise_mps2": 1000.0, "gust_sd_mps": 100.0,
    "gust_time_constant_s": 1000.0, "drag_coefficient_nspm": 1000.0,
    "surface_position_noise_m": 10.0, "surface_velocity_noise_mps": 10.0, "surface_attitude_noise_rad": 1.0,
    "surface_noise_time_constant_s": 1000.0, "surface_delay_s": 1.0,
}
"""Upper bound of every number field (the lower bound is 0, exclusive for ``_POSITIVE``); wind components
lie in [-WIND_RANGE_MPS, WIND_RANGE_MPS]. Guards against typos, not design limits."""
WIND_RANGE_MPS = 100.0


@dataclass(frozen=True)
class Scenario:
    """Plant deviations from the nominal vehicle (SI units); see the module docstring."""

    name: str
    description: str = ""
    mass_scale: float = 1.0
    inertia_scale: float = 1.0
    motor_time_constant_s: float | None = None
    actuation_delay_s: float = 0.0
    thrust_scale: float = 1.0
    position_noise_m: float = 0.0
    velocity_noise_mps: float = 0.0
    attitude_noise_rad: float = 0.0
    body_rate_noise_radps: float = 0.0
    accelerometer_noise_mps2: float = 0.0
    wind_mps: tuple[float, float, float] = field(default=(0.0, 0.0, 0.0))
    gust_sd_mps: float = 0.0
    gust_time_constant_s: float = 0.5
    drag_coefficient_nspm: float = 0.0
    surface_position_noise_m: float = 0.0
    surface_velocity_noise_mps: float = 0.0
    surface_attitude_noise_rad: float = 0.0
    surface_noise_time_constant_s: float = 0.5
    surface_delay_s: float = 0.0

    def __post_init__(self) -> None:
        where = f"scenario '{self.name}'"
        check_name(self.name, "scenario name")
        if not isinstance(self.description, str):
            raise UserInputError(f"{where}: description must be a string")
        for key, high in RANGES.items():
            value = getattr(self, key)
            if key == "motor_time_constant_s" and value is None:
                continue
            low_ok = (value > 0) if key in _POSITIVE else (value >= 0)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or not low_ok or value > high:
                low = "(0" if key in _POSITIVE else "[0"
                raise UserInputError(f"{where}: field '{key}' must be a number in {low}, {high:g}], got {value!r:.40}")
        wind = self.wind_mps
        if len(wind) != 3 or not all(isinstance(w, (int, float)) and not isinstance(w, bool) and math.isfinite(w)
                                     and abs(w) <= WIND_RANGE_MPS for w in wind):
            raise UserInputError(f"{where}: field 'wind_mps' must be 3 numbers in [-{WIND_RANGE_MPS:g}, "
                                 f"{WIND_RANGE_MPS:g}] m/s, got {wind!r:.60}")

    def plant_vehicle(self, nominal: Vehicle) -> Vehicle:
        """The vehicle the plant integrates under this scenario."""
        return nominal.scaled(mass_scale=self.mass_scale, inertia_scale=self.inertia_scale,
                              motor_time_constant_s=self.motor_time_constant_s,
                              name=f"{nominal.name}@{self.name}")

    @property
    def has_sensor_noise(self) -> bool:
        return any(v > 0 for v in (self.position_noise_m, self.velocity_noise_mps, self.attitude_noise_rad,
                                   self.body_rate_noise_radps))

    @property
    def senses_surface_with_error(self) -> bool:
        """Whether what the planners and trackers see of the surface differs from the surface."""
        return any(getattr(self, key) > 0 for key in SURFACE_SENSING_FIELDS if key != "surface_noise_time_constant_s")

    @property
    def has_aerodynamics(self) -> bool:
        return self.drag_coefficient_nspm > 0

    def flight_rng(self, seed: int, launch_index: int) -> np.random.Generator:
        """The generator of one flight's sensor noise (independent of batching)."""
        return np.random.Generator(np.random.PCG64([seed, launch_index, zlib.crc32(self.name.encode())]))

    def gust_rng(self, seed: int, launch_index: int) -> np.random.Generator:
        """The generator of one flight's gusts: a stream of its own, so that the gusts do not depend on
        how many noise samples the flight draws (which grows with the batch's horizon)."""
        return np.random.Generator(np.random.PCG64([seed, launch_index, zlib.crc32(self.name.encode()), 1]))

    def accelerometer_rng(self, seed: int, launch_index: int) -> np.random.Generator:
        """The generator of one flight's accelerometer noise: a stream of its own, so that the other
        sensors' noise is the same whether or not the tracker reads an accelerometer."""
        return np.random.Generator(np.random.PCG64([seed, launch_index, zlib.crc32(self.name.encode()), 2]))

    def surface_rng(self, seed: int, launch_index: int) -> np.random.Generator:
        """The generator of one flight's surface-measurement noise (a stream of its own)."""
        return np.random.Generator(np.random.PCG64([seed, launch_index, zlib.crc32(self.name.encode()), 3]))

    def with_values(self, **values) -> "Scenario":
        """A copy with some fields changed (used by sweeps); names are checked."""
        unknown = set(values) - set(asdict(self))
        if unknown:
            raise UserInputError(f"unknown scenario field(s) {', '.join(sorted(unknown))}")
        data = {**asdict(self), **values}
        data["wind_mps"] = tuple(data["wind_mps"])
        return Scenario(**data)

    def to_dict(self) -> dict:
        out = asdict(self)
        out["wind_mps"] = list(self.wind_mps)
        for key in SURFACE_SENSING_FIELDS:
            if out[key] == _NUMBER_FIELDS[key]:
                del out[key]
        return out


def scenario_presets() -> list[str]:
    return sorted(p.stem for p in PRESET_DIR.glob("*.toml"))


def load_scenario(name_or_path: str = "nominal") -> Scenario:
    """A preset by name (``nominal``, ``mismatch``, ...) or a TOML file."""
    path = Path(name_or_path)
    if name_or_path in scenario_presets():
        path = PRESET_DIR / f"{name_or_path}.toml"
    elif not (path.suffix == ".toml" or path.exists()):
        raise UserInputError(
            f"unknown scenario '{name_or_path}'; allowed: {', '.join(scenario_presets())} or a .toml file"
        )
    data = load_toml(path)
    where = f"scenario file {path}"
    table = get_table(data, "scenario", where) if "scenario" in data else data
    return scenario_from_dict(table, where, default_name=path.stem)


def scenario_from_dict(table: dict, where: str, default_name: str | None = None) -> Scenario:
    """A :class:`Scenario` from a TOML table or a stored ``Scenario.to_dict()``, with errors naming the field."""
    reject_unknown(table, _FIELDS, where)
    values = {}
    for key, default in _NUMBER_FIELDS.items():
        values[key] = get_float(table, key, where, default=default,
                                **({"exclusive_minimum": 0.0} if key in _POSITIVE else {"minimum": 0.0}))
    tau = table.get("motor_time_constant_s")
    if "name" not in table and default_name is None:
        raise UserInputError(f"{where}: missing field 'name'")
    return Scenario(
        name=get_name(table, "name", where, default_name),
        description=get_string(table, "description", where),
        motor_time_constant_s=None if tau is None else get_float(table, "motor_time_constant_s", where, minimum=0.0),
        wind_mps=tuple(get_vector(table, "wind_mps", where, default=[0.0, 0.0, 0.0])),
        **values,
    )
