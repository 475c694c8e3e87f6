"""The poses of a moving surface over a batch of flights (one motion per flight, :mod:`.surface_motion`).

The simulator asks :meth:`SurfaceTrack.at` for the surface at each plant step (the contact is the
crossing of the moving plane) and hands the poses at each control tick to the trackers and the
replanner, which see the surface as measured (exactly, today).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from perchbench.problem.surface import Surface
from perchbench.problem.surface_motion import SurfaceMotion


@dataclass(frozen=True)
class SurfacePoses:
    """A surface at one time for N flights (world frame, SI).

    Attributes:
        point_m: (N, 3) the perch point ``s = p* + d``; frame: (N, 3, 3) ``R_S(t)``, columns ``(-n, u, v)``;
        displacement_m: (N, 3) ``d``; velocity_mps: (N, 3) ``d'``; acceleration_mps2: (N, 3) ``d''``, or
        None where it is not known.
    """

    point_m: np.ndarray
    frame: np.ndarray
    displacement_m: np.ndarray
    velocity_mps: np.ndarray
    acceleration_mps2: np.ndarray | None = None

    @property
    def normal(self) -> np.ndarray:
        """(N, 3) the outward normals."""
        return 0.0 - self.frame[:, :, 0]

    def distance_m(self, position_m: np.ndarray) -> np.ndarray:
        """Signed distances (N,) of positions (N, 3) to the planes: > 0 in front."""
        return np.einsum("ni,ni->n", self.normal, np.asarray(position_m, dtype=float) - self.point_m)

    def perch_attitude(self) -> np.ndarray:
        """``R_P = [v, u, n]`` (N, 3, 3) of each flight's surface."""
        f = self.frame
        return np.stack([f[:, :, 2], f[:, :, 1], 0.0 - f[:, :, 0]], axis=-1)

    def row(self, i: int) -> "SurfacePoses":
        """Flight ``i`` alone (N = 1)."""
        return SurfacePoses(self.point_m[i:i + 1], self.frame[i:i + 1], self.displacement_m[i:i + 1],
                            self.velocity_mps[i:i + 1],
                            None if self.acceleration_mps2 is None else self.acceleration_mps2[i:i + 1])


class SurfaceTrack:
    """The motions of a batch of flights of one surface about the perch point ``point_m`` (3,).

    ``motions[i]`` is flight i's resolved motion (:meth:`SurfaceMotion.resolve`); flights that share a
    motion are evaluated once."""

    def __init__(self, surface: Surface, point_m, motions: list[SurfaceMotion]):
        self.surface = surface
        self.point_m = np.asarray(point_m, dtype=float)
        self.motions = motions
        groups: dict[SurfaceMotion, list[int]] = {}
        for i, m in enumerate(motions):
            groups.setdefault(m, []).append(i)
        self._groups = [(m, np.array(ix)) for m, ix in groups.items()]
        self._constant = all(m.kind == "constant_velocity" for m in motions)
        if self._constant:
            self._velocity = np.array([m.velocity_mps for m in motions], dtype=float).reshape(-1, 3)

    @classmethod
    def of_launches(cls, surface: Surface, point_m, launch_indices, seed: int) -> "SurfaceTrack":
        """The track of flights of the given launch indices in a run of ``seed``."""
        return cls(surface, point_m, [surface.motion.resolve(seed, int(i)) for i in launch_indices])

    def at(self, t_s: float) -> SurfacePoses:
        """The poses at flight time ``t_s`` (one time for every flight)."""
        n = len(self.motions)
        base = self.surface.frame
        if self._constant:
            d = float(t_s) * self._velocity
            return SurfacePoses(self.point_m + d, np.broadcast_to(base, (n, 3, 3)).copy(), d, self._velocity.copy(),
                                np.zeros((n, 3)))
        d, w, a, q = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3, 3))
        for motion, ix in self._groups:
            dm, wm, qm = motion.state([t_s], self.surface.tangent_u, self.surface.normal)
            d[ix], w[ix], q[ix] = dm[0], wm[0], qm[0]
            a[ix] = motion.acceleration([t_s], self.surface.tangent_u)[0]
        return SurfacePoses(self.point_m + d, q @ base, d, w, a)

    def one(self, i: int, t_s: float) -> SurfacePoses:
        """Flight ``i``'s pose at ``t_s`` (N = 1)."""
        motion = self.motions[i]
        d, w, q = motion.state([t_s], self.surface.tangent_u, self.surface.normal)
        return SurfacePoses(self.point_m + d, q @ self.surface.frame, d, w,
                            motion.acceleration([t_s], self.surface.tangent_u))
