"""The vehicle: rigid-body and motor parameters, the X-configuration allocation, presets and TOML files.

Motor numbering (body frame: x forward, y left, z up along the thrust), the paper's
eq. (thrust2generalforce) with motor thrusts ``T_i = k_F w_i^2`` and reaction torques
``(k_M/k_F) T_i``::

            front (+x)
        2 (CW)     4 (CCW)
             \\   /
              \\ /
              / \\
             /   \\
        3 (CCW)    1 (CW)
            rear

    motor  position (x, y)          spin seen from above   reaction torque on the body
    1      (-l/sqrt2, -l/sqrt2)     clockwise              +c T1 about +z
    2      (+l/sqrt2, +l/sqrt2)     clockwise              +c T2 about +z
    3      (-l/sqrt2, +l/sqrt2)     counter-clockwise      -c T3 about +z
    4      (+l/sqrt2, -l/sqrt2)     counter-clockwise      -c T4 about +z

so that, with ``d = l/sqrt(2)`` and ``c = k_M/k_F`` (m)::

    [tau_x]   [-d   d   d  -d] [T1]
    [tau_y] = [ d  -d   d  -d] [T2]
    [tau_z]   [ c   c  -c  -c] [T3]
    [  T  ]   [ 1   1   1   1] [T4]

The torque rows are the paper's. Its last row is ``-1`` because the paper counts thrust along body -z;
here thrust is along body +z (``docs/conventions.md``), so the row is ``+1``.
"""

from __future__ import annotations

import functools
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from perchbench.errors import UserInputError
from perchbench.model.parameters import ModelParameters, model_parameters
from perchbench.tomlio import get_float, get_name, get_table, load_toml, reject_unknown

GRAVITY_MPS2 = 9.81
"""Magnitude of gravity (m/s^2); the world gravity vector is ``(0, 0, -GRAVITY_MPS2)``."""

PRESET_DIR = Path(__file__).parent.parent / "presets" / "vehicles"

PHYSICAL_MIN, PHYSICAL_MAX = 1e-6, 1e6
"""Range of every positive vehicle parameter in SI units (a guard against typos, not a design limit)."""


@dataclass(frozen=True)
class Vehicle:
    """Physical parameters of a quadrotor (SI units).

    Attributes:
        name: preset or file name, for reports.
        mass_kg: mass m.
        inertia_kgm2: inertia J about the centre of mass in the body frame, (3, 3).
        arm_length_m: distance l from the centre of mass to each motor.
        torque_coefficient_m: k_M / k_F, reaction torque per newton of thrust.
        thrust_min_n, thrust_max_n: per-motor thrust limits.
        motor_time_constant_s: first-order motor lag (0 = ideal motors).
        body_rate_max_radps: body-rate limit used by the feasibility check (gyro range, estimator).
    """

    name: str
    mass_kg: float
    inertia_kgm2: np.ndarray
    arm_length_m: float
    torque_coefficient_m: float
    thrust_min_n: float
    thrust_max_n: float
    motor_time_constant_s: float = 0.0
    body_rate_max_radps: float = 20.0
    gravity_mps2: float = field(default=GRAVITY_MPS2)

    def __post_init__(self) -> None:
        inertia = np.asarray(self.inertia_kgm2, dtype=float)
        if inertia.shape == (3,):
            inertia = np.diag(inertia)
        object.__setattr__(self, "inertia_kgm2", inertia)
        _validate(self)

    @property
    def gravity_vector(self) -> np.ndarray:
        """World gravity (3,), m/s^2."""
        return np.array([0.0, 0.0, -self.gravity_mps2])

    @property
    def hover_thrust_n(self) -> float:
        """Collective thrust that balances gravity (N)."""
        return self.mass_kg * self.gravity_mps2

    @functools.cached_property
    def allocation_matrix(self) -> np.ndarray:
        """(4, 4) map from motor thrusts [T1..T4] (N) to [tau_x, tau_y, tau_z (N m), T (N)] (read-only)."""
        d = self.arm_length_m / np.sqrt(2.0)
        c = self.torque_coefficient_m
        return _read_only(np.array(
            [[-d, d, d, -d], [d, -d, d, -d], [c, c, -c, -c], [1.0, 1.0, 1.0, 1.0]]
        ))

    @functools.cached_property
    def inverse_allocation_matrix(self) -> np.ndarray:
        """(4, 4) map from [tau_x, tau_y, tau_z, T] to motor thrusts [T1..T4] (read-only)."""
        return _read_only(np.linalg.inv(self.allocation_matrix))

    @functools.cached_property
    def inverse_inertia_kgm2(self) -> np.ndarray:
        """J^-1 (3, 3) (read-only)."""
        return _read_only(np.linalg.inv(self.inertia_kgm2))

    @functools.cached_property
    def model_parameters(self) -> ModelParameters:
        """The constants of the model's equations (:class:`perchbench.model.parameters.ModelParameters`)."""
        return model_parameters(self)

    def scaled(self, *, mass_scale: float = 1.0, inertia_scale: float = 1.0,
               motor_time_constant_s: float | None = None, name: str | None = None) -> "Vehicle":
        """A copy with mass and inertia scaled (used by scenarios to build the plant)."""
        return Vehicle(
            name=name or self.name,
            mass_kg=self.mass_kg * mass_scale,
            inertia_kgm2=self.inertia_kgm2 * inertia_scale,
            arm_length_m=self.arm_length_m,
            torque_coefficient_m=self.torque_coefficient_m,
            thrust_min_n=self.thrust_min_n,
            thrust_max_n=self.thrust_max_n,
            motor_time_constant_s=(
                self.motor_time_constant_s if motor_time_constant_s is None else motor_time_constant_s
            ),
            body_rate_max_radps=self.body_rate_max_radps,
            gravity_mps2=self.gravity_mps2,
        )

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Vehicle) and self.to_dict() == other.to_dict()

    def __hash__(self) -> int:
        return hash(tuple((k, tuple(map(tuple, v)) if k == "inertia_kgm2" else v) for k, v in self.to_dict().items()))

    def to_dict(self) -> dict:
        """Plain-data form (JSON-serialisable) with the TOML field names."""
        out = asdict(self)
        out["inertia_kgm2"] = self.inertia_kgm2.tolist()
        return out


def _read_only(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _validate(v: Vehicle) -> None:
    where = f"vehicle '{v.name}'"
    for key in ("mass_kg", "arm_length_m", "torque_coefficient_m", "thrust_max_n", "body_rate_max_radps"):
        value = getattr(v, key)
        if not np.isfinite(value) or not PHYSICAL_MIN <= value <= PHYSICAL_MAX:
            raise UserInputError(f"{where}: field '{key}' must be a positive number in "
                                 f"[{PHYSICAL_MIN:g}, {PHYSICAL_MAX:g}], got {value}")
    if not np.isfinite(v.thrust_min_n) or not 0 <= v.thrust_min_n <= PHYSICAL_MAX:
        raise UserInputError(f"{where}: field 'thrust_min_n' must be >= 0, got {v.thrust_min_n}")
    if not np.isfinite(v.gravity_mps2) or not PHYSICAL_MIN <= v.gravity_mps2 <= PHYSICAL_MAX:
        raise UserInputError(f"{where}: gravity must be a positive number, got {v.gravity_mps2}")
    if v.thrust_min_n >= v.thrust_max_n:
        raise UserInputError(
            f"{where}: field 'thrust_min_n' ({v.thrust_min_n}) must be below 'thrust_max_n' ({v.thrust_max_n})"
        )
    if not np.isfinite(v.motor_time_constant_s) or v.motor_time_constant_s < 0:
        raise UserInputError(
            f"{where}: field 'motor_time_constant_s' must be >= 0, got {v.motor_time_constant_s}"
        )
    j = v.inertia_kgm2
    if j.shape != (3, 3) or not np.all(np.isfinite(j)):
        raise UserInputError(f"{where}: field 'inertia_kgm2' must be 3 numbers (diagonal) or a 3x3 matrix")
    if not np.allclose(j, j.T) or np.any(np.linalg.eigvalsh(0.5 * (j + j.T)) < PHYSICAL_MIN ** 2) \
            or np.any(np.abs(j) > PHYSICAL_MAX):
        raise UserInputError(f"{where}: field 'inertia_kgm2' must be symmetric positive definite "
                             f"(eigenvalues >= {PHYSICAL_MIN ** 2:g}, entries <= {PHYSICAL_MAX:g})")
    if 4 * v.thrust_max_n <= v.mass_kg * v.gravity_mps2:
        raise UserInputError(
            f"{where} cannot hover: 4 x thrust_max_n = {4 * v.thrust_max_n:g} N <= weight "
            f"{v.mass_kg * v.gravity_mps2:g} N"
        )
    if 4 * v.thrust_min_n >= v.mass_kg * v.gravity_mps2:
        raise UserInputError(
            f"{where} cannot hover: 4 x thrust_min_n = {4 * v.thrust_min_n:g} N >= weight "
            f"{v.mass_kg * v.gravity_mps2:g} N"
        )


VEHICLE_FIELDS = {
    "name", "mass_kg", "inertia_kgm2", "arm_length_m", "torque_coefficient_m",
    "thrust_min_n", "thrust_max_n", "motor_time_constant_s", "body_rate_max_radps",
}


def vehicle_from_dict(data: dict, where: str) -> Vehicle:
    """Build a :class:`Vehicle` from a TOML table, with errors that name the field."""
    reject_unknown(data, VEHICLE_FIELDS, where)
    inertia = data.get("inertia_kgm2")
    if inertia is None:
        raise UserInputError(f"{where}: missing field 'inertia_kgm2'")
    try:
        arr = np.asarray(inertia, dtype=float)
    except (TypeError, ValueError):
        raise UserInputError(f"{where}: field 'inertia_kgm2' must be 3 numbers or a 3x3 matrix") from None
    if arr.shape not in ((3,), (3, 3)):
        raise UserInputError(f"{where}: field 'inertia_kgm2' must be 3 numbers or a 3x3 matrix")
    name = data.get("name", where)
    if not isinstance(name, str):
        raise UserInputError(f"{where}: field 'name' must be a string, got {name!r:.40}")
    return Vehicle(
        name=name,
        mass_kg=get_float(data, "mass_kg", where),
        inertia_kgm2=arr,
        arm_length_m=get_float(data, "arm_length_m", where),
        torque_coefficient_m=get_float(data, "torque_coefficient_m", where),
        thrust_min_n=get_float(data, "thrust_min_n", where),
        thrust_max_n=get_float(data, "thrust_max_n", where),
        motor_time_constant_s=get_float(data, "motor_time_constant_s", where, default=0.0),
        body_rate_max_radps=get_float(data, "body_rate_max_radps", where, default=20.0),
    )


def vehicle_presets() -> list[str]:
    """Names of the shipped vehicle presets."""
    return sorted(p.stem for p in PRESET_DIR.glob("*.toml"))


def load_vehicle(name_or_path: str = "default") -> Vehicle:
    """A preset by name (``default``, ``crazyflie``) or a TOML file path."""
    path = Path(name_or_path)
    if name_or_path in vehicle_presets():
        path = PRESET_DIR / f"{name_or_path}.toml"
    elif not (path.suffix == ".toml" or path.exists()):
        raise UserInputError(
            f"unknown vehicle '{name_or_path}'; allowed: {', '.join(vehicle_presets())} or a .toml file"
        )
    data = load_toml(path)
    where = f"vehicle file {path}"
    table = dict(get_table(data, "vehicle", where) if "vehicle" in data else data)
    table["name"] = get_name(table, "name", where, path.stem)
    return vehicle_from_dict(table, where)
