"""How a perch surface moves: a rigid motion of the plane about its perch point, over flight time.

A motion gives, at flight time t (s, from launch), the perch point's displacement ``d(t)`` (3,) from the
target's point ``p*``, its velocity ``d'(t)`` and a rotation ``Q(t)`` (3, 3) of the surface's frame::

    s(t)   = p* + d(t)                 the perch point
    R_S(t) = Q(t) R_S                  the surface's frame, columns (-n(t), u(t), v(t))
    n(t)   = Q(t) n                    the outward normal

Models (the ``[motion]`` table of a surface file, ``perchbench/presets/surfaces/``):

* ``static`` (the default): ``d = 0, Q = I``; every static surface flies the code path of a fixed plane.
* ``constant_velocity``: ``d(t) = w t`` with ``velocity_mps = [wx, wy, wz]`` (world), or with
  ``speed_mps = S`` and ``direction = "random"``: a horizontal direction drawn per launch, uniform on the
  circle (on a wall: along its horizontal in-plane axis and along its normal alike; a vertical drift
  would take the perch point to the ground within a plan), from a stream of its own keyed by the run
  seed and the launch index (so a flight's surface does not depend on its batch or on the scenario).
* ``oscillating``: ``d(t) = A_h sin(2 pi f_h t) e_z + A_s sin(2 pi f_s t) u`` (heave along world up,
  sway along the surface's horizontal in-plane axis u) and ``Q(t)`` the rotation by
  ``A_r sin(2 pi f_r t)`` about u (rocking: the normal tips in its vertical plane); keys ``heave_m,
  heave_hz, sway_m, sway_hz, rock_deg, rock_hz`` (each 0 by default).
* ``trajectory``: a recorded platform, ``file = "deck.csv"`` (relative to the TOML file) with a header
  ``t, x, y, z, nx, ny, nz`` and one row per sample: times strictly increasing, ``(x, y, z)`` the perch
  point's displacement d (m), ``(nx, ny, nz)`` the outward normal (any length > 0). Between samples d
  is linear (its velocity the segment's slope) and the normal is interpolated linearly and normalised;
  ``Q(t)`` is the smallest rotation taking the surface's normal onto it. Outside the samples the first or
  last row holds, at rest.

Launch sets are drawn relative to the surface at t = 0, where every model but a recording starts at
``d = 0, Q = I``. Planners see the surface through :func:`predict`: the state measured when they plan,
carried forward at constant velocity with its orientation held (the prediction the planning frame of
:mod:`perchbench.moving_frame` is built on).
"""

from __future__ import annotations

import csv
import math
import zlib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from perchbench.errors import UserInputError
from perchbench.tomlio import get_float, get_vector, read_utf8, reject_unknown

MOTION_KINDS = ("static", "constant_velocity", "oscillating", "trajectory")
SPEED_MAX_MPS = 50.0
FREQUENCY_MAX_HZ = 20.0
AMPLITUDE_MAX_M = 10.0
ROCK_MAX_DEG = 45.0
TRAJECTORY_ROWS_MAX = 100_000


@dataclass(frozen=True)
class SurfaceMotion:
    """A surface's motion model (module docstring); frozen and hashable, compared by value.

    Attributes:
        kind: one of :data:`MOTION_KINDS`.
        velocity_mps: ``constant_velocity``: the world velocity (3,) (m/s), when ``direction`` is ``fixed``.
        speed_mps: ``constant_velocity`` with ``direction = "random"``: the speed (m/s).
        direction: ``"fixed"`` (``velocity_mps``) or ``"random"`` (horizontal, drawn per launch, :meth:`resolve`).
        heave_m, heave_hz, sway_m, sway_hz, rock_deg, rock_hz: ``oscillating``'s amplitudes and frequencies.
        samples: ``trajectory``: rows ``(t, x, y, z, nx, ny, nz)`` with unit normals; file: its name.
    """

    kind: str = "static"
    velocity_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    speed_mps: float = 0.0
    direction: str = "fixed"
    heave_m: float = 0.0
    heave_hz: float = 0.0
    sway_m: float = 0.0
    sway_hz: float = 0.0
    rock_deg: float = 0.0
    rock_hz: float = 0.0
    samples: tuple[tuple[float, ...], ...] = field(default=(), repr=False)
    file: str = ""

    @property
    def is_static(self) -> bool:
        """True where the surface never moves (``static``, or a constant velocity of zero)."""
        if self.kind == "static":
            return True
        if self.kind == "constant_velocity":
            return (self.speed_mps == 0.0) if self.direction == "random" else not any(self.velocity_mps)
        if self.kind == "oscillating":
            return self.heave_m == 0.0 and self.sway_m == 0.0 and self.rock_deg == 0.0
        return False

    def with_speed(self, speed_mps: float, where: str = "surface.speed_mps") -> "SurfaceMotion":
        """The same constant-velocity motion at ``speed_mps`` (a sweep point): the random direction's speed,
        or the fixed velocity scaled along its direction."""
        speed = float(speed_mps)
        if not (math.isfinite(speed) and 0.0 <= speed <= SPEED_MAX_MPS):
            raise UserInputError(f"{where}: a speed in [0, {SPEED_MAX_MPS:g}] m/s, got {speed_mps!r:.40}")
        if self.kind != "constant_velocity":
            raise UserInputError(f"{where} sets the speed of a constant_velocity motion; this surface's motion is "
                                 f"{self.kind} (give --surface a moving-* preset or a file with one)")
        if self.direction == "random":
            return replace(self, speed_mps=speed)
        norm = math.sqrt(sum(v * v for v in self.velocity_mps))
        if norm == 0.0:
            raise UserInputError(f"{where}: the motion's velocity_mps is zero, so it has no direction to scale")
        return replace(self, velocity_mps=tuple(v * speed / norm for v in self.velocity_mps))

    def resolve(self, seed: int, launch_index: int) -> "SurfaceMotion":
        """The motion one launch flies: a random direction drawn (stream keyed by ``seed`` and
        ``launch_index``), every other model unchanged."""
        if self.kind != "constant_velocity" or self.direction != "random":
            return self
        rng = np.random.Generator(np.random.PCG64([int(seed), int(launch_index), zlib.crc32(b"surface-motion")]))
        angle = rng.uniform(0.0, 2.0 * math.pi)
        return replace(self, velocity_mps=(self.speed_mps * math.cos(angle), self.speed_mps * math.sin(angle), 0.0),
                       direction="fixed")

    def to_dict(self) -> dict:
        """What ``config.json`` records (and ``--resume`` checks)."""
        out: dict = {"kind": self.kind}
        if self.kind == "constant_velocity":
            out.update(direction=self.direction)
            if self.direction == "random":
                out.update(speed_mps=self.speed_mps)
            else:
                out.update(velocity_mps=list(self.velocity_mps))
        elif self.kind == "oscillating":
            out.update(heave_m=self.heave_m, heave_hz=self.heave_hz, sway_m=self.sway_m, sway_hz=self.sway_hz,
                       rock_deg=self.rock_deg, rock_hz=self.rock_hz)
        elif self.kind == "trajectory":
            out.update(file=self.file, samples=len(self.samples),
                       crc32=zlib.crc32(np.asarray(self.samples, dtype=float).tobytes()))
        return out

    # ------------------------------------------------------------------ evaluation
    def state(self, t_s, tangent_u: np.ndarray, normal: np.ndarray):
        """``(d (K, 3), d' (K, 3), Q (K, 3, 3))`` at times ``t_s`` (K,) (s) for a surface whose horizontal
        in-plane axis is ``tangent_u`` (3,) and outward normal ``normal`` (3,). A motion with a random
        direction must be resolved first (:meth:`resolve`)."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        k = t.shape[0]
        d, w = np.zeros((k, 3)), np.zeros((k, 3))
        q = np.broadcast_to(np.eye(3), (k, 3, 3)).copy()
        if self.kind == "constant_velocity":
            if self.direction == "random":
                raise ValueError("a random direction is drawn per launch: SurfaceMotion.resolve() first")
            v = np.asarray(self.velocity_mps, dtype=float)
            d = t[:, None] * v
            w[:] = v
        elif self.kind == "oscillating":
            for amp, om, axis in self._oscillations(tangent_u):
                d += (amp * np.sin(om * t))[:, None] * axis
                w += (amp * om * np.cos(om * t))[:, None] * axis
            if self.rock_deg:
                angle = math.radians(self.rock_deg) * np.sin(2.0 * math.pi * self.rock_hz * t)
                q = _axis_angle(np.asarray(tangent_u, dtype=float), angle)
        elif self.kind == "trajectory":
            d, w, q = self._recorded(t, np.asarray(normal, dtype=float))
        return d, w, q

    def acceleration(self, t_s, tangent_u: np.ndarray) -> np.ndarray:
        """``d''`` (K, 3) at times ``t_s`` (K,): ``oscillating``'s ``-A (2 pi f)^2 sin(2 pi f t)`` along each
        axis; 0 for the other models (a recording's d is linear between its samples)."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        a = np.zeros((t.shape[0], 3))
        if self.kind == "oscillating":
            for amp, om, axis in self._oscillations(tangent_u):
                a -= (amp * om * om * np.sin(om * t))[:, None] * axis
        return a

    def _oscillations(self, tangent_u: np.ndarray) -> list[tuple[float, float, np.ndarray]]:
        """``oscillating``'s translations as ``(amplitude (m), angular frequency (rad/s), unit axis (3,))``:
        the heave along world up and the sway along ``tangent_u``, those of nonzero amplitude."""
        axes = ((self.heave_m, self.heave_hz, np.array([0.0, 0.0, 1.0])),
                (self.sway_m, self.sway_hz, np.asarray(tangent_u, dtype=float)))
        return [(amp, 2.0 * math.pi * hz, axis) for amp, hz, axis in axes if amp]

    def _recorded(self, t: np.ndarray, normal: np.ndarray):
        rows = np.asarray(self.samples, dtype=float)
        times = rows[:, 0]
        j = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
        span = times[j + 1] - times[j]
        alpha = np.clip((t - times[j]) / span, 0.0, 1.0)[:, None]
        d = rows[j, 1:4] + alpha * (rows[j + 1, 1:4] - rows[j, 1:4])
        inside = (t >= times[0]) & (t < times[-1])
        w = np.where(inside[:, None], (rows[j + 1, 1:4] - rows[j, 1:4]) / span[:, None], 0.0)
        n = rows[j, 4:7] + alpha * (rows[j + 1, 4:7] - rows[j, 4:7])
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        return d, w, smallest_rotation(normal, n)


STATIC = SurfaceMotion()


def predict(displacement_m: np.ndarray, velocity_mps: np.ndarray, rotation: np.ndarray, t_measured_s: float, t_s):
    """The constant-velocity prediction at times ``t_s`` (K,) from a state measured at ``t_measured_s``:
    ``(d_m + w_m (t - t_m) (K, 3), w_m (K, 3), Q_m (K, 3, 3))``."""
    t = np.atleast_1d(np.asarray(t_s, dtype=float))
    d = np.asarray(displacement_m, dtype=float) + (t - t_measured_s)[:, None] * np.asarray(velocity_mps, dtype=float)
    k = t.shape[0]
    return d, np.broadcast_to(np.asarray(velocity_mps, dtype=float), (k, 3)).copy(), \
        np.broadcast_to(np.asarray(rotation, dtype=float), (k, 3, 3)).copy()


def _axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotations (K, 3, 3) by ``angle`` (K,) about the unit ``axis`` (3,) (Rodrigues)."""
    a = np.asarray(axis, dtype=float)
    kx = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * kx + (1.0 - c) * (kx @ kx)


def smallest_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotations (K, 3, 3) taking the unit vector ``a`` (3,) onto the unit vectors ``b`` (K, 3)
    (``b`` not opposite ``a``)."""
    b = np.atleast_2d(b)
    v = np.cross(a, b)
    c = b @ a
    vx = np.zeros((b.shape[0], 3, 3))
    vx[:, 0, 1], vx[:, 0, 2], vx[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    vx[:, 1, 0], vx[:, 2, 0], vx[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    return np.eye(3) + vx + (vx @ vx) / (1.0 + c)[:, None, None]


# ---------------------------------------------------------------------- the [motion] table
_KEYS = {
    "static": set(),
    "constant_velocity": {"velocity_mps", "speed_mps", "direction"},
    "oscillating": {"heave_m", "heave_hz", "sway_m", "sway_hz", "rock_deg", "rock_hz"},
    "trajectory": {"file"},
}


def motion_from_table(table: dict, where: str, base_dir: Path, normal: np.ndarray) -> SurfaceMotion:
    """The motion of a surface file's ``[motion]`` table (module docstring); ``base_dir`` resolves a
    recording's file, ``normal`` (3,) is the surface's outward normal (a recorded normal must not be
    opposite it). Bad input is a :class:`UserInputError` naming the key and what is allowed."""
    kind = table.get("kind", "static")
    if kind not in MOTION_KINDS:
        raise UserInputError(f"{where}: kind must be one of {', '.join(MOTION_KINDS)}, got {kind!r}")
    reject_unknown(table, {"kind"} | _KEYS[kind], f"{where} (kind = {kind!r})")
    if kind == "static":
        return STATIC
    if kind == "constant_velocity":
        direction = table.get("direction", "fixed")
        if direction not in ("fixed", "random"):
            raise UserInputError(f"{where}: direction must be 'fixed' (velocity_mps) or 'random' (speed_mps), got {direction!r}")
        if direction == "random":
            if "velocity_mps" in table:
                raise UserInputError(f"{where}: with direction = 'random' give speed_mps, not velocity_mps")
            speed = get_float(table, "speed_mps", where, minimum=0.0, maximum=SPEED_MAX_MPS)
            return SurfaceMotion("constant_velocity", speed_mps=speed, direction="random")
        if "speed_mps" in table:
            raise UserInputError(f"{where}: speed_mps needs direction = 'random'; a fixed direction is velocity_mps = [x, y, z]")
        v = get_vector(table, "velocity_mps", where, magnitude_max=SPEED_MAX_MPS)
        return SurfaceMotion("constant_velocity", velocity_mps=(float(v[0]), float(v[1]), float(v[2])))
    if kind == "oscillating":
        values = {}
        for key in sorted(_KEYS["oscillating"]):
            top = {"heave_m": AMPLITUDE_MAX_M, "sway_m": AMPLITUDE_MAX_M, "rock_deg": ROCK_MAX_DEG}.get(key, FREQUENCY_MAX_HZ)
            values[key] = get_float(table, key, where, default=0.0, minimum=0.0, maximum=top)
        for amp, hz in (("heave_m", "heave_hz"), ("sway_m", "sway_hz"), ("rock_deg", "rock_hz")):
            if values[amp] > 0 and values[hz] <= 0:
                raise UserInputError(f"{where}: {amp} = {values[amp]:g} needs {hz} > 0")
        return SurfaceMotion("oscillating", **values)
    name = table.get("file")
    if not isinstance(name, str) or not name:
        raise UserInputError(f"{where}: kind = 'trajectory' needs file = \"NAME.csv\" (t, x, y, z, nx, ny, nz)")
    path = (base_dir / name) if not Path(name).is_absolute() else Path(name)
    return SurfaceMotion("trajectory", samples=load_trajectory_csv(path, normal), file=Path(name).name)


def load_trajectory_csv(path: Path, normal: np.ndarray) -> tuple[tuple[float, ...], ...]:
    """Rows ``(t, x, y, z, nx, ny, nz)`` of a recorded platform (module docstring), normals made unit.
    One-line :class:`UserInputError` for a missing file, a wrong header, too few rows, a non-number,
    unsorted times, a zero normal or one opposite the surface's."""
    where = f"surface motion file {path}"
    if not path.is_file():
        raise UserInputError(f"{where}: no such file")
    text = read_utf8(path, max_bytes=50_000_000)
    lines = [line for line in text.splitlines() if line.strip() and not line.lstrip().startswith("#")]
    reader = list(csv.reader(lines))
    header = [h.strip() for h in reader[0]] if reader else []
    expected = ["t", "x", "y", "z", "nx", "ny", "nz"]
    if header != expected:
        raise UserInputError(f"{where}: the header must be {', '.join(expected)}, got {', '.join(header) or 'nothing'}")
    body = reader[1:]
    if len(body) < 2:
        raise UserInputError(f"{where}: at least 2 rows are needed, got {len(body)}")
    if len(body) > TRAJECTORY_ROWS_MAX:
        raise UserInputError(f"{where}: at most {TRAJECTORY_ROWS_MAX} rows are allowed, got {len(body)}")
    rows = np.empty((len(body), 7))
    for i, row in enumerate(body):
        try:
            values = [float(v) for v in row]
        except ValueError:
            raise UserInputError(f"{where}: row {i + 2} holds a non-number: {','.join(row)[:60]}") from None
        if len(values) != 7 or not all(math.isfinite(v) for v in values):
            raise UserInputError(f"{where}: row {i + 2} must be 7 finite numbers, got {','.join(row)[:60]}")
        rows[i] = values
    if np.any(np.diff(rows[:, 0]) <= 0):
        bad = int(np.flatnonzero(np.diff(rows[:, 0]) <= 0)[0]) + 3
        raise UserInputError(f"{where}: times must increase strictly (row {bad})")
    if np.any(np.abs(rows[:, 1:4]) > 1e3):
        raise UserInputError(f"{where}: displacements must be within 1000 m")
    size = np.linalg.norm(rows[:, 4:7], axis=1)
    if np.any(size < 1e-9):
        raise UserInputError(f"{where}: row {int(np.flatnonzero(size < 1e-9)[0]) + 2} has a zero normal")
    rows[:, 4:7] /= size[:, None]
    if np.any(np.einsum("ki,ki->k", rows[1:, 4:7], rows[:-1, 4:7]) <= 0.0):
        raise UserInputError(f"{where}: two successive normals are 90 deg or more apart: sample the turn finer")
    if np.any(rows[:, 4:7] @ np.asarray(normal, dtype=float) <= -1.0 + 1e-6):
        raise UserInputError(f"{where}: a normal is opposite the surface's: the surface would face away")
    return tuple(tuple(float(v) for v in r) for r in rows)
