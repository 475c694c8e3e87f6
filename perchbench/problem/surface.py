"""The perch surface: a plane through the perch point, its outward normal, its frame and an optional plate.

Geometry (SI, world frame, z up)::

    n = (sin i cos h, sin i sin h, cos i)        outward normal: i = incline_deg, h = heading_deg
    R_S = Rz(psi_S) Ry(90 deg - i),  psi_S = h - 180 deg      surface frame -> world
    R_S e_x = -n   (into the surface)            R_S e_y = u   (in-plane, horizontal)
    R_S e_z = v    (in-plane, up the slope)      (-n, u, v) is right-handed

``i`` is the angle between the outward normal and world up: 0 a floor, 90 a wall, 180 a ceiling. ``h``
is the direction of the normal about world z; the default 180 deg points it along -x, so the ``wall``
preset (i = 90, h = 180) is the vertical wall x = x* faced from x < x*, and ``R_S`` is exactly the
identity there: every quantity below reduces to the wall's, digit for digit. ``psi_S`` is the heading
of a vehicle facing the surface (its body y axis along ``u``).

Singular cases: ``u`` is the horizontal in-plane axis, perpendicular to the normal's heading; on a floor
or a ceiling (normal vertical) no horizontal direction is singled out, and ``heading_deg`` chooses it:
``v`` points opposite the heading's direction ``(cos h, sin h, 0)`` on a floor (+x for the default
h = 180 deg) and along it on a ceiling (-x). The frame never degenerates.

The perch attitude ``R_P = [v, u, n]`` puts the thrust axis along the outward normal (the underside on
the surface) and the body y axis along ``u``: the paper's construction
(:func:`perchbench.rotations.rotation_from_thrust_axis`) with heading ``psi_S``, regular at every
incline because ``u`` is perpendicular to ``n``.

Signed distance ``d(p) = n . (p - p*)``: positive in front of the surface. A flight's contact is its
first crossing of the plane from ``d > 0`` to ``d <= 0``; the in-plane error is ``(u, v) . (p_c - p*)``;
with a plate (``plate_size_m`` = full widths along u and v) a contact outside it is ``missed``.

A TOML file defines a surface (presets in ``perchbench/presets/surfaces/``)::

    name = "incline-60"
    [surface]
    incline_deg = 60.0          # 0 floor, 90 wall, 180 ceiling
    heading_deg = 180.0         # direction of the normal about world z (180: along -x)
    plate_size = [0.4, 0.4]     # optional: full widths along u and v (m); a contact outside is missed
    floor_below_perch_m = 2.5   # optional: the ground's depth below the perch point (default: the launch set's)
    [motion]                    # optional: how the surface moves (perchbench.problem.surface_motion)
    kind = "constant_velocity"
    velocity_mps = [0.0, 1.0, 0.0]
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from perchbench.errors import UserInputError
from perchbench.problem.surface_motion import STATIC, SurfaceMotion, motion_from_table
from perchbench.tomlio import get_float, get_name, get_table, get_vector, load_toml, reject_unknown

PRESET_DIR = Path(__file__).parent.parent / "presets" / "surfaces"
PLATE_SIZE_MAX_M = 100.0


def cos_sin_deg(angle_deg: float) -> tuple[float, float]:
    """``(cos, sin)`` of an angle in degrees, exact at multiples of 90 deg (so that the wall's frame is the
    identity to the last digit)."""
    a = float(angle_deg) % 360.0
    exact = {0.0: (1.0, 0.0), 90.0: (0.0, 1.0), 180.0: (-1.0, 0.0), 270.0: (0.0, -1.0)}
    if a in exact:
        return exact[a]
    r = math.radians(a)
    return math.cos(r), math.sin(r)


def rotation_z(angle_deg: float) -> np.ndarray:
    """Rotation (3, 3) by ``angle_deg`` about world z."""
    c, s = cos_sin_deg(angle_deg)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_y(angle_deg: float) -> np.ndarray:
    """Rotation (3, 3) by ``angle_deg`` about world y."""
    c, s = cos_sin_deg(angle_deg)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


@dataclass(frozen=True)
class Surface:
    """A perch surface's orientation and extent (module docstring); its point is the target's.

    Attributes:
        name: preset or file stem (results' ``surface`` column).
        incline_deg: angle of the outward normal from world up, in [0, 180].
        heading_deg: direction of the normal about world z (deg).
        plate_size_m: (u, v) full widths of the plate (m), or None for an unbounded plane.
        floor_below_perch_m: the ground's depth below the perch point (m), or None for the launch set's.
        motion: how the surface moves (:mod:`perchbench.problem.surface_motion`; static by default).
    """

    name: str = "wall"
    incline_deg: float = 90.0
    heading_deg: float = 180.0
    plate_size_m: tuple[float, float] | None = None
    floor_below_perch_m: float | None = None
    motion: SurfaceMotion = STATIC

    def __post_init__(self) -> None:
        where = f"surface '{self.name}'"
        if not (isinstance(self.incline_deg, (int, float)) and 0.0 <= self.incline_deg <= 180.0):
            raise UserInputError(f"{where}: incline_deg must be in [0, 180] (0 floor, 90 wall, 180 ceiling), "
                                 f"got {self.incline_deg!r}")
        if not (isinstance(self.heading_deg, (int, float)) and math.isfinite(self.heading_deg)
                and -360.0 <= self.heading_deg <= 360.0):
            raise UserInputError(f"{where}: heading_deg must be a number in [-360, 360], got {self.heading_deg!r}")
        if self.plate_size_m is not None and not (
                len(self.plate_size_m) == 2 and all(0.0 < float(w) <= PLATE_SIZE_MAX_M for w in self.plate_size_m)):
            raise UserInputError(f"{where}: plate_size must be two widths in (0, {PLATE_SIZE_MAX_M:g}] m, "
                                 f"got {self.plate_size_m!r}")
        if self.floor_below_perch_m is not None and not 0.0 < self.floor_below_perch_m <= 1e3:
            raise UserInputError(f"{where}: floor_below_perch_m must be in (0, 1000] m, got {self.floor_below_perch_m!r}")

    # ------------------------------------------------------------------ frame
    @property
    def yaw_deg(self) -> float:
        """``psi_S = heading - 180 deg``: the heading of a vehicle facing the surface."""
        return float(self.heading_deg) - 180.0

    @property
    def frame(self) -> np.ndarray:
        """``R_S`` (3, 3): columns ``(-n, u, v)`` (module docstring); exactly I for the wall."""
        return rotation_z(self.yaw_deg) @ rotation_y(90.0 - float(self.incline_deg))

    @property
    def normal(self) -> np.ndarray:
        """The outward unit normal n (3,)."""
        return 0.0 - self.frame[:, 0]

    @property
    def tangent_u(self) -> np.ndarray:
        """u (3,): the horizontal in-plane axis (world y on the wall)."""
        return self.frame[:, 1] + 0.0

    @property
    def tangent_v(self) -> np.ndarray:
        """v (3,): the in-plane axis up the slope (world z on the wall)."""
        return self.frame[:, 2] + 0.0

    @property
    def up_in_frame(self) -> np.ndarray:
        """World up in the surface's frame, ``R_S^T e_z = (-cos i, 0, sin i)`` (3,): ``(0, 0, 1)`` on the
        wall, ``(-1, 0, 0)`` on a floor (up is out of the surface), ``(1, 0, 0)`` on a ceiling."""
        c, s = cos_sin_deg(float(self.incline_deg))
        return np.array([0.0 - c, 0.0, s])

    def to_frame(self, states: np.ndarray, point_m) -> np.ndarray:
        """Flat states (N, 22) in the surface's frame about ``point_m`` (3,): ``p_S = p* + R_S^T (p - p*)``,
        ``v_S = R_S^T v``, ``R_S^T R``; body rates and motors unchanged. The identity on the wall."""
        return _turn_states(states, self.frame.T, point_m)

    def from_frame(self, states: np.ndarray, point_m) -> np.ndarray:
        """The inverse of :meth:`to_frame`: states of the surface's frame back in the world (N, 22)."""
        return _turn_states(states, self.frame, point_m)

    @property
    def yaw_frame(self) -> np.ndarray:
        """``Rz(psi_S)`` (3, 3): the surface's heading alone (launch attitudes turn with it)."""
        return rotation_z(self.yaw_deg)

    @property
    def moves(self) -> bool:
        """True where the surface moves during a flight (its motion is not static)."""
        return not self.motion.is_static

    @property
    def is_wall_orientation(self) -> bool:
        """True for a vertical surface (incline 90 deg), of any heading."""
        return float(self.incline_deg) == 90.0

    def perch_attitude(self) -> np.ndarray:
        """``R_P = [v, u, n]`` (3, 3): thrust axis along the normal, body y along u."""
        return np.stack([self.tangent_v, self.tangent_u, self.normal], axis=-1)

    def to_dict(self) -> dict:
        out = {"name": self.name, "incline_deg": float(self.incline_deg), "heading_deg": float(self.heading_deg),
               "plate_size": None if self.plate_size_m is None else [float(w) for w in self.plate_size_m],
               "floor_below_perch_m": self.floor_below_perch_m}
        if self.motion.kind != "static":  # a static surface records what it always did
            out["motion"] = self.motion.to_dict()
        return out


def _turn_states(states: np.ndarray, turn: np.ndarray, point_m) -> np.ndarray:
    """Flat states (N, 22) turned by ``turn`` (3, 3) about ``point_m``: positions, velocities and attitudes
    (the identity turn returns them unchanged)."""
    x = np.array(states, dtype=float)
    if np.array_equal(turn, np.eye(3)):
        return x  # p* + (p - p*) need not be p to the last digit
    point = np.asarray(point_m, dtype=float)
    x[:, 0:3] = point + np.einsum("ij,nj->ni", turn, x[:, 0:3] - point)
    x[:, 3:6] = np.einsum("ij,nj->ni", turn, x[:, 3:6])
    x[:, 6:15] = np.einsum("ij,njk->nik", turn, x[:, 6:15].reshape(-1, 3, 3)).reshape(-1, 9)
    return x


WALL = Surface()
"""Today's wall: incline 90 deg, normal along -x."""


def surface_presets() -> list[str]:
    return sorted(p.stem for p in PRESET_DIR.glob("*.toml"))


def load_surface(name_or_path: "str | Surface" = "wall") -> Surface:
    """A preset (``perchbench list`` names them), a TOML file (module docstring) or a Surface (returned as is)."""
    if isinstance(name_or_path, Surface):
        return name_or_path
    path = Path(name_or_path)
    if name_or_path in surface_presets():
        path = PRESET_DIR / f"{name_or_path}.toml"
    elif not (path.suffix == ".toml" or path.exists()):
        raise UserInputError(f"unknown surface '{name_or_path}'; allowed: {', '.join(surface_presets())} "
                             "or a .toml file")
    data = load_toml(path)
    where = f"surface file {path}"
    reject_unknown(data, {"name", "surface", "motion"}, where)
    table = get_table(data, "surface", where)
    w = f"{where} [surface]"
    reject_unknown(table, {"incline_deg", "heading_deg", "plate_size", "floor_below_perch_m", "normal"}, w)
    if "normal" in table:
        incline, heading = _angles_of_normal(get_vector(table, "normal", w), w)
        if "incline_deg" in table or "heading_deg" in table:
            raise UserInputError(f"{w}: give either normal or incline_deg / heading_deg, not both")
    else:
        incline = get_float(table, "incline_deg", w, default=90.0)
        heading = get_float(table, "heading_deg", w, default=180.0)
    plate = None
    if "plate_size" in table:
        plate = get_vector(table, "plate_size", w, length=2)
        plate = (float(plate[0]), float(plate[1]))
    floor = table.get("floor_below_perch_m")
    if floor is not None:
        floor = get_float(table, "floor_below_perch_m", w)
    try:
        surface = Surface(get_name(data, "name", where, path.stem), incline, heading, plate, floor)
    except UserInputError as err:
        raise UserInputError(f"{where}: {err}") from None
    if "motion" in data:
        motion = motion_from_table(get_table(data, "motion", where), f"{where} [motion]", path.parent, surface.normal)
        surface = replace(surface, motion=motion)
    return surface


def _angles_of_normal(normal, where: str) -> tuple[float, float]:
    """(incline_deg, heading_deg) of an outward normal (3,) of any length > 0."""
    n = np.asarray(normal, dtype=float)
    size = float(np.linalg.norm(n))
    if not (np.all(np.isfinite(n)) and size > 1e-9):
        raise UserInputError(f"{where}: normal must be a non-zero vector, got {list(normal)}")
    n = n / size
    incline = math.degrees(math.acos(min(max(n[2], -1.0), 1.0)))
    heading = math.degrees(math.atan2(n[1], n[0])) if math.hypot(n[0], n[1]) > 1e-12 else 180.0
    return incline, heading
