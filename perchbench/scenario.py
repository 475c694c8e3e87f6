"""Scenarios: how the plant differs from the model the planners and trackers use. A scenario is data:
a TOML file in ``presets/scenarios/`` (or any path)::

    [scenario]
    name = "mismatch"
    mass_scale = 1.15              # plant mass = nominal x scale
    inertia_scale = 1.20           # plant inertia = nominal x scale
    motor_time_constant_s = 0.03   # plant motor lag (omit: the vehicle's own)
    actuation_delay_s = 0.01       # commands reach the motors this much later

Planners and trackers always keep the nominal vehicle.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

from perchbench.errors import UserInputError
from perchbench.tomlio import get_float, load_toml, reject_unknown
from perchbench.vehicle import Vehicle

PRESET_DIR = Path(__file__).parent / "presets" / "scenarios"
_FIELDS = {"name", "description", "mass_scale", "inertia_scale", "motor_time_constant_s", "actuation_delay_s"}


@dataclass(frozen=True)
class Scenario:
    """Plant deviations from the nominal vehicle (SI units)."""

    name: str
    description: str = ""
    mass_scale: float = 1.0
    inertia_scale: float = 1.0
    motor_time_constant_s: float | None = None
    actuation_delay_s: float = 0.0

    def plant_vehicle(self, nominal: Vehicle) -> Vehicle:
        """The vehicle the plant integrates under this scenario."""
        return nominal.scaled(mass_scale=self.mass_scale, inertia_scale=self.inertia_scale,
                              motor_time_constant_s=self.motor_time_constant_s,
                              name=f"{nominal.name}@{self.name}")

    def to_dict(self) -> dict:
        return asdict(self)


def scenario_presets() -> list[str]:
    return sorted(p.stem for p in PRESET_DIR.glob("*.toml"))


def load_scenario(name_or_path: str = "nominal") -> Scenario:
    """A preset by name (``nominal``, ``mismatch``) or a TOML file."""
    path = Path(name_or_path)
    if name_or_path in scenario_presets():
        path = PRESET_DIR / f"{name_or_path}.toml"
    elif not (path.suffix == ".toml" or path.exists()):
        raise UserInputError(
            f"unknown scenario '{name_or_path}'; allowed: {', '.join(scenario_presets())} or a .toml file"
        )
    data = load_toml(path)
    table = data.get("scenario", data)
    where = f"scenario file {path}"
    reject_unknown(table, _FIELDS, where)
    tau = table.get("motor_time_constant_s")
    return Scenario(
        name=str(table.get("name", path.stem)),
        description=str(table.get("description", "")),
        mass_scale=get_float(table, "mass_scale", where, default=1.0, exclusive_minimum=0.0),
        inertia_scale=get_float(table, "inertia_scale", where, default=1.0, exclusive_minimum=0.0),
        motor_time_constant_s=None if tau is None else get_float(table, "motor_time_constant_s", where, minimum=0.0),
        actuation_delay_s=get_float(table, "actuation_delay_s", where, default=0.0, minimum=0.0),
    )
