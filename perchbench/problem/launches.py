"""Launch sets: seeded, reproducible initial states in front of the perch surface, and the perch target.

The ``paper`` set (Section V of the paper): positions uniform in the 1 m cube x in [-1.5, -0.5],
y, z in [-0.5, 0.5] m relative to the perch point, velocities uniform in [-0.5, 0.5] m/s per axis,
level attitude tilted by up to 5 deg about a random horizontal axis, zero body rates.

A TOML file defines another set::

    [launches]
    position_min = [-1.5, -0.5, -0.5]   # m, relative to the perch point
    position_max = [-0.5, 0.5, 0.5]
    velocity_min = [-0.5, -0.5, -0.5]   # m/s
    velocity_max = [0.5, 0.5, 0.5]
    tilt_max_deg = 5.0

    [target]
    point = [0.0, 0.0, 0.0]             # the perch point (world)
    floor_z = -1.5                      # default: 1.5 m below the perch point

The box and the velocities are given in the surface's frame (:mod:`perchbench.problem.surface`: x
into the surface, y and z its in-plane axes u and v; on the wall, the world frame), so a set lies in front
of the perch point along the normal on any surface; gravity stays world. A launch is drawn in that frame
and turned into the world by ``R_S``; its attitude (the tilt from level) turns only by the surface's
heading ``Rz(psi_S)``. The ground (``floor_z``) stays a world constraint: a box that reaches it, or
that reaches the surface, is an input error.

Draws use ``numpy.random.Generator(PCG64(seed))`` in a fixed order (positions, velocities, tilt angle,
tilt axis azimuth), so the same seed gives the same launches on any machine. Each quantity is drawn
for all n launches before the next, so launch i depends on n as well as on the seed: its position is
the same in every set of the seed, its velocity and attitude are not (``--n 100`` is not the first 100
launches of ``--n 1000``). A run's launches are those of its ``--n``; ``perchbench.fly(..., n=N)``
draws the same set.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perchbench.errors import UserInputError
from perchbench.problem.surface import WALL, Surface
from perchbench.rotations import axis_angle
from perchbench.tomlio import get_float, get_name, get_table, get_vector, load_toml, reject_unknown

PRESET_DIR = Path(__file__).parent.parent / "presets" / "launches"
FLOOR_BELOW_PERCH_M = 1.5
POSITION_RANGE_M = 100.0
"""Launch box corners and the perch point lie within this distance of the origin per axis (m)."""
SPEED_RANGE_MPS = 100.0
"""Launch velocity bounds lie within this per axis (m/s)."""
MAX_LAUNCHES = 10_000_000
"""The most launches a set generates in one run (each is a few hundred bytes of state and results)."""


@dataclass(frozen=True)
class Target:
    """The perch point, the floor height (m, world frame) and the surface through the point (its normal,
    frame and plate: :class:`perchbench.problem.surface.Surface`; default the wall facing -x)."""

    point_m: np.ndarray
    floor_z_m: float
    surface: Surface = WALL

    @classmethod
    def default(cls) -> "Target":
        return cls(np.zeros(3), -FLOOR_BELOW_PERCH_M)

    @property
    def normal(self) -> np.ndarray:
        """The surface's outward unit normal n (3,)."""
        return self.surface.normal

    def distance_m(self, position_m: np.ndarray) -> np.ndarray:
        """Signed distance ``n . (p - p*)`` (...,) of positions (..., 3) to the surface plane: > 0 in front."""
        n = self.surface.normal
        d = np.asarray(position_m, dtype=float) - self.point_m
        return d[..., 0] * n[0] + d[..., 1] * n[1] + d[..., 2] * n[2]

    def to_dict(self) -> dict:
        return {"point": self.point_m.tolist(), "floor_z": self.floor_z_m}


@dataclass(frozen=True)
class Launch:
    """One initial state. ``index`` is the launch number inside its set (0-based).

    Attributes:
        position_m: (3,) world position; velocity_mps: (3,); rotation: (3, 3) body -> world;
        body_rate_radps: (3,).
    """

    index: int
    position_m: np.ndarray
    velocity_mps: np.ndarray
    rotation: np.ndarray
    body_rate_radps: np.ndarray

    @classmethod
    def from_state(cls, index: int, x: np.ndarray) -> "Launch":
        """The launch whose kinematics are those of the flat state ``x`` (22,) (its motor entries are not
        kept: :meth:`state` puts the motors at hover). A replan starts from one."""
        x = np.asarray(x, dtype=float)
        return cls(int(index), x[0:3].copy(), x[3:6].copy(), x[6:15].reshape(3, 3).copy(), x[15:18].copy())

    def state(self, vehicle) -> np.ndarray:
        """The flat state (22,) at launch (``perchbench.model.STATE_LAYOUT``): the launch kinematics, the
        motors at ``vehicle``'s hover thrust (the vehicle held itself before it was launched)."""
        x = np.empty(22)
        x[0:3], x[3:6] = self.position_m, self.velocity_mps
        x[6:15], x[15:18] = np.asarray(self.rotation, dtype=float).reshape(9), self.body_rate_radps
        x[18:22] = vehicle.hover_thrust_n / 4
        return x

    def acceleration_mps2(self, vehicle) -> np.ndarray:
        """The world acceleration (3,) at launch, of a plant ``vehicle`` whose motors give its hover thrust
        (:meth:`state`): ``R e3 m g / m + g = g (R e3 - e3)``, zero only for a level launch. A plan that
        starts with another acceleration asks the tracker for a jump at t = 0."""
        from perchbench.model import numpy_backend

        thrust_axis = np.asarray(self.rotation, dtype=float)[:, 2]
        return numpy_backend.translational_acceleration(vehicle.mass_kg, vehicle.gravity_vector, thrust_axis,
                                                        vehicle.hover_thrust_n)


@dataclass(frozen=True)
class LaunchSet:
    """A distribution of launches relative to ``target.point_m`` (m, m/s, deg)."""

    name: str
    position_min_m: np.ndarray
    position_max_m: np.ndarray
    velocity_min_mps: np.ndarray
    velocity_max_mps: np.ndarray
    tilt_max_deg: float
    target: Target

    def __post_init__(self) -> None:
        where = f"launch set '{self.name}'"
        for lo, hi, what in ((self.position_min_m, self.position_max_m, "position"),
                             (self.velocity_min_mps, self.velocity_max_mps, "velocity")):
            if np.any(np.asarray(lo) > np.asarray(hi)):
                raise UserInputError(f"{where}: {what}_min must not exceed {what}_max")
        surface = self.target.surface
        if self.position_max_m[0] >= 0.0:
            raise UserInputError(
                f"{where}: launches must start in front of the "
                f"{'wall' if surface.name == 'wall' else repr(surface.name)} (box x < 0 in the surface's frame); "
                f"position_max x = {self.position_max_m[0]}")
        if not 0.0 <= self.tilt_max_deg < 90.0:
            raise UserInputError(f"{where}: tilt_max_deg must be in [0, 90), got {self.tilt_max_deg}")
        if self.target.floor_z_m >= self.target.point_m[2]:
            raise UserInputError(f"{where}: the floor z = {self.target.floor_z_m:g} m must lie below the perch point "
                                 f"z = {self.target.point_m[2]:g} m")
        lowest = float(np.min(self.corners_m()[:, 2]))
        if lowest <= self.target.floor_z_m:
            raise UserInputError(f"{where}: launches must start above the floor z = {self.target.floor_z_m:g} m; on "
                                 f"surface '{surface.name}' the box reaches z = {lowest:.3g} m (give the surface a "
                                 "larger floor_below_perch_m)")

    def corners_m(self) -> np.ndarray:
        """The launch box's 8 corners (8, 3) in the world."""
        lo, hi = np.asarray(self.position_min_m, float), np.asarray(self.position_max_m, float)
        box = np.array([[(hi if (k >> a) & 1 else lo)[a] for a in range(3)] for k in range(8)])
        return self.target.point_m + box @ self.target.surface.frame.T

    def on_surface(self, surface: Surface, point_m=None) -> "LaunchSet":
        """This set in front of ``surface`` through the same perch point (or ``point_m``), the floor at the
        surface's ``floor_below_perch_m`` below it where the surface gives one."""
        point = self.target.point_m if point_m is None else np.asarray(point_m, dtype=float)
        floor = self.target.floor_z_m if surface.floor_below_perch_m is None else point[2] - surface.floor_below_perch_m
        return dataclasses.replace(self, target=Target(point, floor, surface))

    def generate(self, n: int, seed: int) -> list[Launch]:
        """``n`` launches drawn with ``seed`` (see the module docstring for the draw order)."""
        if not 1 <= n <= MAX_LAUNCHES:
            raise UserInputError(f"number of launches must be in [1, {MAX_LAUNCHES}], got {n}")
        rng = np.random.Generator(np.random.PCG64(seed))
        frame, yaw = self.target.surface.frame, self.target.surface.yaw_frame
        # einsum, not a BLAS product: with the wall's identity frame every entry is the draw itself
        pos = np.einsum("ij,nj->ni", frame, rng.uniform(self.position_min_m, self.position_max_m, size=(n, 3)))
        pos = pos + self.target.point_m
        vel = np.einsum("ij,nj->ni", frame, rng.uniform(self.velocity_min_mps, self.velocity_max_mps, size=(n, 3)))
        tilt = np.radians(rng.uniform(0.0, self.tilt_max_deg, size=n))
        azimuth = rng.uniform(0.0, 2 * np.pi, size=n)
        axis = np.stack([np.cos(azimuth), np.sin(azimuth), np.zeros(n)], axis=-1)
        rot = np.einsum("ij,njk->nik", yaw, axis_angle(axis, tilt))
        return [Launch(i, pos[i], vel[i], rot[i], np.zeros(3)) for i in range(n)]

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "position_min": self.position_min_m.tolist(),
            "position_max": self.position_max_m.tolist(),
            "velocity_min": self.velocity_min_mps.tolist(),
            "velocity_max": self.velocity_max_mps.tolist(),
            "tilt_max_deg": self.tilt_max_deg,
            "target": self.target.to_dict(),
        }


def launch_set_presets() -> list[str]:
    return sorted(p.stem for p in PRESET_DIR.glob("*.toml"))


def load_launch_set(name_or_path: str = "paper") -> LaunchSet:
    """A preset (``paper``) or a TOML file (see the module docstring)."""
    path = Path(name_or_path)
    if name_or_path in launch_set_presets():
        path = PRESET_DIR / f"{name_or_path}.toml"
    elif not (path.suffix == ".toml" or path.exists()):
        raise UserInputError(
            f"unknown launch set '{name_or_path}'; allowed: {', '.join(launch_set_presets())} or a .toml file"
        )
    data = load_toml(path)
    where = f"launch file {path}"
    reject_unknown(data, {"launches", "target", "name"}, where)
    lt = get_table(data, "launches", where)
    reject_unknown(lt, {"position_min", "position_max", "velocity_min", "velocity_max", "tilt_max_deg"},
                   f"{where} [launches]")
    tt = get_table(data, "target", where, required=False)
    reject_unknown(tt, {"point", "floor_z"}, f"{where} [target]")
    w = f"{where} [target]"
    point = np.array(get_vector(tt, "point", w, default=[0.0, 0.0, 0.0], magnitude_max=POSITION_RANGE_M))
    floor = get_float(tt, "floor_z", w, default=point[2] - FLOOR_BELOW_PERCH_M)
    w = f"{where} [launches]"
    box = {"magnitude_max": POSITION_RANGE_M}
    speed = {"magnitude_max": SPEED_RANGE_MPS}
    return LaunchSet(
        name=get_name(data, "name", where, path.stem),
        position_min_m=np.array(get_vector(lt, "position_min", w, **box)),
        position_max_m=np.array(get_vector(lt, "position_max", w, **box)),
        velocity_min_mps=np.array(get_vector(lt, "velocity_min", w, default=[0, 0, 0], **speed)),
        velocity_max_mps=np.array(get_vector(lt, "velocity_max", w, default=[0, 0, 0], **speed)),
        tilt_max_deg=get_float(lt, "tilt_max_deg", w, default=0.0, minimum=0.0),
        target=Target(point, floor),
    )
