"""toppra glue shared by the ``minsnap`` planner and ``--retime toppra`` (:mod:`perchbench.retime`).

toppra (TOPP-RA, Pham and Pham 2018) parameterises a fixed geometric path ``q(s)``, s in
``path_interval``, in time: with ``x = sd^2`` (sd = ds/dt) and ``u = sdd``, on a grid
``s_0 < ... < s_N`` (stage ``i`` of width ``D_i``, ``x_(i+1) = x_i + 2 D_i u_i``), every constraint is in
the canonical linear form ``F (a u + b x + c) <= g`` (plus bounds on x and u). For a quadrotor the
acceleration along the path is ``q' u + q'' x``, so its collective thrust vector is::

    y = m (q' u + q'' x - g_vec),      g_vec = (0, 0, -g):   a = m q', b = m q'', c = (0, 0, m g)

and the collective thrust limit is the ball ``|y| <= F``. toppra's LP solver (seidel) needs polyhedra,
so the ball is approximated by facets, in one of two directions:

* :func:`make_outer_thrust_constraint` (``minsnap``'s lower bound): the 14 facets ``n_i . y <= F``
  with the axis and cube-diagonal normals of :func:`facet_normals` *contain* the ball (every facet
  touches it), so toppra's time is never longer than under the ball: a valid lower bound. It lets the
  thrust reach up to ~1.27 F in the directions between the normals.
* :func:`make_disc_thrust_constraint` (retiming): at each gridpoint ``y`` moves only in the affine plane
  ``c + span(q', q'')``; the ball cuts that plane in a disc of radius ``r = sqrt(F^2 - |c_perp|^2)``
  (c_perp: the part of c orthogonal to the plane), and a regular polygon of ``k`` sides *inscribed* in
  that disc (``d_j . y <= r cos(pi / k)``, ``d_j`` unit vectors of the plane) keeps ``|y| <= F`` exactly,
  giving away at most a factor ``cos(pi / k)`` of the radius (0.5 % at k = 32). The constraint is
  imposed at both ends of every stage with that stage's ``u`` (toppra's "interpolation"
  discretisation), so the piecewise-constant ``u`` of the solution is feasible on either side of a
  gridpoint.

Paths: :func:`make_arclength_path` (``minsnap``: a polynomial by normalised arc length) and
:func:`plan_time_path_class` (retiming: a planned trajectory by its own time). toppra is imported
lazily (it pulls in matplotlib); the classes are built once by cached factories.
"""

from __future__ import annotations

import functools
import math

import numpy as np


def toppra_modules():
    """(toppra, AbstractGeometricPath, seidelWrapper), imported on first use."""
    import toppra  # noqa: F401  (imported lazily: it pulls in matplotlib)
    import toppra.algorithm
    import toppra.constraint
    from toppra.interpolator import AbstractGeometricPath
    from toppra.solverwrapper.cy_seidel_solverwrapper import seidelWrapper

    return toppra, AbstractGeometricPath, seidelWrapper


def make_outer_thrust_constraint(toppra, normals: np.ndarray, thrust_max_n: float, mass_kg: float,
                            gravity_mps2: float):
    """``n_i . m (q' sdd + q'' sd^2 - g) <= F`` for unit normals n_i: an outer polyhedral
    approximation of the ball |m (q' sdd + q'' sd^2 - g)| <= F (every facet touches the ball), so the
    toppra time is not longer than under the ball itself."""

    class ThrustConstraint(toppra.constraint.LinearConstraint):
        def __init__(self):
            super().__init__()
            self.identical = True
            self.dof = 3
            self._f = np.asarray(normals, float)
            self._g = np.full(len(normals), float(thrust_max_n))
            self._c = -mass_kg * np.array([0.0, 0.0, -gravity_mps2])

        def compute_constraint_params(self, path, gridpoints, *args, **kwargs):
            if hasattr(path, "first_second"):
                q1, q2 = path.first_second(gridpoints)
            else:
                q1, q2 = path(gridpoints, 1), path(gridpoints, 2)
            c = np.broadcast_to(self._c, q1.shape).copy()
            return mass_kg * q1, mass_kg * q2, c, self._f, self._g, None, None

    return ThrustConstraint()


def facet_normals() -> np.ndarray:
    """14 unit normals: the 6 axis directions and the 8 cube diagonals."""
    axes = np.concatenate([np.eye(3), -np.eye(3)])
    diag = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float) / math.sqrt(3)
    return np.concatenate([axes, diag])


@functools.lru_cache(maxsize=None)
def arclength_path_class(AbstractGeometricPath):
    """The toppra path class of :func:`make_arclength_path` (defined once: toppra loads lazily)."""

    class ArcLengthPath(AbstractGeometricPath):
        def __init__(self, evaluate, n_table: int):
            self._evaluate = evaluate
            u = np.linspace(0.0, 1.0, n_table)
            p = evaluate(u, 0)
            s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
            self.length_m = float(s[-1])
            self._sigma = s / self.length_m if self.length_m > 0 else u
            self._u = u

        def u_of(self, sigma):
            return np.interp(sigma, self._sigma, self._u)

        def first_second(self, sigma):
            """(dq/dsigma, d2q/dsigma2) at path positions sigma (K,), each (K, 3)."""
            u = self.u_of(np.asarray(sigma, float))
            d1 = self._evaluate(u, 1)
            d2 = self._evaluate(u, 2)
            inv_speed = 1.0 / np.sqrt(np.sum(d1 * d1, axis=1, keepdims=True))
            tangent = d1 * inv_speed
            normal = d2 - np.sum(d2 * tangent, axis=1, keepdims=True) * tangent
            return self.length_m * tangent, (self.length_m * inv_speed) ** 2 * normal

        def __call__(self, path_positions, order=0):
            scalar = np.ndim(path_positions) == 0
            sigma = np.atleast_1d(np.asarray(path_positions, float))
            if order == 0:
                out = self._evaluate(self.u_of(sigma), 0)
            elif order in (1, 2):
                out = self.first_second(sigma)[order - 1]
            else:
                raise ValueError(f"invalid order {order}")
            return out[0] if scalar else out

        @property
        def dof(self):
            return 3

        @property
        def path_interval(self):
            return np.array([0.0, 1.0])

        @property
        def waypoints(self):
            return None

    return ArcLengthPath


def make_arclength_path(AbstractGeometricPath, evaluate, n_table: int):
    """A path (the min-snap one in ``minsnap``) re-parameterised by normalised arc length sigma = s / L in [0, 1].

    ``evaluate(u, order)`` gives d^order p / du^order (K, 3) at normalised times u. The arc length is
    tabulated on ``n_table`` polyline points; derivatives follow from the chain rule:
    dq/dsigma = L t and d2q/dsigma2 = L^2 (p'' - (p'' . t) t) / |p'|^2 with t = p' / |p'|, so
    |dq/dsigma| = L everywhere (non-zero, as toppra needs).
    """
    return arclength_path_class(AbstractGeometricPath)(evaluate, n_table)



def plane_basis(q1: np.ndarray, q2: np.ndarray, up: np.ndarray, tol: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal (e1, e2), each (K, 3), spanning span(q1[k], q2[k]) at every row (Gram-Schmidt); where
    that span has fewer than two dimensions (a residual below ``tol`` times max(|q1|, |q2|, 1)), it is
    completed by ``up`` (3,), then by the coordinate axes."""
    k = len(q1)
    thr = tol * np.maximum(np.maximum(np.linalg.norm(q1, axis=1), np.linalg.norm(q2, axis=1)), 1.0)
    fixed = [np.broadcast_to(np.asarray(w, float), (k, 3)) for w in (up, *np.eye(3))]
    candidates = [(q1, thr), (q2, thr)] + [(w, np.full(k, 1e-6)) for w in fixed]

    def pick(basis):
        out = np.full((k, 3), np.nan)
        for w, limit in candidates:
            r = np.array(w, float)
            for e in basis:
                r -= np.sum(r * e, axis=1, keepdims=True) * e
            n = np.linalg.norm(r, axis=1)
            take = np.isnan(out[:, 0]) & (n > limit)
            out[take] = r[take] / n[take, None]
        return out

    e1 = pick([])
    return e1, pick([e1])


def make_disc_thrust_constraint(toppra, gridpoints: np.ndarray, q1: np.ndarray, q2: np.ndarray, thrust_max_n: float,
                                mass_kg: float, gravity_mps2: float, sides: int):
    """``|m (q' u + q'' x - g_vec)| <= F`` at every gridpoint, as the inscribed ``sides``-gon of the disc
    the ball cuts from the plane of reachable thrust vectors (module docstring), on both ends of each
    stage. ``q1``, ``q2`` (N + 1, 3): dq/ds and d2q/ds2 at ``gridpoints``. Where hovering alone needs more
    than F (r^2 < 0) the polygon is empty and toppra finds no parameterisation."""
    from toppra.constraint.linear_constraint import canlinear_colloc_to_interpolate

    grid = np.asarray(gridpoints, float)
    q1 = np.asarray(q1, float)
    q2 = np.asarray(q2, float)
    c = np.zeros_like(q1)
    c[:, 2] = mass_kg * gravity_mps2
    e1, e2 = plane_basis(q1, q2, np.array([0.0, 0.0, 1.0]))
    c_perp = c - np.sum(c * e1, axis=1, keepdims=True) * e1 - np.sum(c * e2, axis=1, keepdims=True) * e2
    r_sq = thrust_max_n ** 2 - np.sum(c_perp * c_perp, axis=1)
    h = np.where(r_sq >= 0, np.sqrt(np.maximum(r_sq, 0.0)) * math.cos(math.pi / sides), -1.0)
    theta = 2 * math.pi * np.arange(sides) / sides
    normals = (np.cos(theta)[None, :, None] * e1[:, None, :] + np.sin(theta)[None, :, None] * e2[:, None, :])
    g = np.repeat(h[:, None], sides, axis=1)
    params = canlinear_colloc_to_interpolate(mass_kg * q1, mass_kg * q2, c, normals, g, None, None, grid,
                                             identical=False)

    class DiscThrustConstraint(toppra.constraint.LinearConstraint):
        def __init__(self):
            super().__init__()
            self.identical = False
            self.dof = 3

        def compute_constraint_params(self, path, gridpoints, *args, **kwargs):
            return params[:5] + (None, None)

    return DiscThrustConstraint()


def make_speed_bound(toppra, x_bounds: np.ndarray):
    """Bounds ``x_bounds[i, 0] <= x_i <= x_bounds[i, 1]`` on the squared path speed at each gridpoint."""
    bounds = np.asarray(x_bounds, float)

    class SpeedBound(toppra.constraint.LinearConstraint):
        def __init__(self):
            super().__init__()
            self.dof = 3

        def compute_constraint_params(self, path, gridpoints, *args, **kwargs):
            return None, None, None, None, None, None, bounds

    return SpeedBound()


@functools.lru_cache(maxsize=None)
def plan_time_path_class(AbstractGeometricPath):
    """A toppra path class: a planned :class:`~perchbench.trajectory.Trajectory` parameterised by its own
    time, q(s) = p(s) for s in [0, duration], so dq/ds = v(s), d2q/ds2 = a(s) exactly (no arc-length
    table, defined through stops and reversals, where v = 0)."""

    class PlanTimePath(AbstractGeometricPath):
        def __init__(self, trajectory):
            self.trajectory = trajectory

        def __call__(self, path_positions, order=0):
            if order not in (0, 1, 2, 3):
                raise ValueError(f"invalid order {order}")
            out = self.trajectory.sample(path_positions)
            return (out.position_m, out.velocity_mps, out.acceleration_mps2, out.jerk_mps3)[order]

        @property
        def dof(self):
            return 3

        @property
        def path_interval(self):
            return np.array([0.0, float(self.trajectory.duration)])

    return PlanTimePath
