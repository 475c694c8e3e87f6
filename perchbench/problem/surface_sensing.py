"""What the vehicle knows of the surface: an estimate of its pose and velocity, late and in error.

A scenario's ``surface_*`` fields (:mod:`perchbench.problem.scenario`) describe the vehicle's estimate
of the perch surface. At each control tick ``t`` it is the surface as it was at ``t_m = t - delta``
(``surface_delay_s``) with an error on each axis::

    d_m = d(t_m) + e_p,     w_m = d'(t_m) + e_v,     Q_m = exp([e_a]x) Q(t_m)

(``d`` the displacement of the perch point, ``Q`` the rotation of the surface frame, the attitude error
a rotation vector in the world frame). Each error is a first-order Gauss-Markov process per axis with the
scenario's SD (``surface_position_noise_m``, ``surface_velocity_noise_mps``,
``surface_attitude_noise_rad``) and correlation time ``tau`` (``surface_noise_time_constant_s``; 0: white),
started from its stationary distribution: ``e_0 = sigma xi_0``, ``e_k = a e_(k-1) + sqrt(1 - a^2) sigma
xi_k`` with ``a = exp(-dt / tau)``, as an estimator's error drifts rather than jumps from tick to tick.
The measurement carries its time stamp, so the estimate of the surface now is its constant-velocity
prediction (:func:`~perchbench.problem.surface_motion.predict`)::

    D(t) = d_m + w_m delta,     D'(t) = w_m,     orientation Q_m

and that estimate is what the planners plan to (at launch: tick 0; at each replan: its tick) and what the
trackers and the replanner's stop rule see. A late estimate of a surface moving at constant velocity is
therefore exact; of an oscillating one it is wrong by what the prediction misses over ``delta``. The
estimate's acceleration is the surface's at ``t_m``, without error (what a tracker feeds forward: its
motion model, late). The contact, the metrics and the success are judged against the surface itself.

The errors of flight ``i`` come from its own generator (:meth:`Scenario.surface_rng`: run seed, launch
index, scenario name), drawn up front in tick order, so a flight's estimates do not depend on its batch.
A scenario without surface-sensing error never builds one: the surface is seen exactly.
"""

from __future__ import annotations

import math

import numpy as np

from perchbench.problem.scenario import Scenario
from perchbench.problem.surface_track import SurfacePoses, SurfaceTrack
from perchbench.rotations import expm_so3


class SurfaceSensor:
    """The measured surface of a batch of flights over ``n_ticks`` control ticks of ``tick_s`` seconds.

    Args:
        track: the surface's true motion per flight (:class:`SurfaceTrack`).
        scenario: the sensor's noise SDs and delay (its ``surface_*`` fields).
        launch_indices: (N,) each flight's launch index; seed: the run's seed (the noise streams).
    """

    def __init__(self, track: SurfaceTrack, scenario: Scenario, launch_indices, seed: int, n_ticks: int,
                 tick_s: float):
        self.track = track
        self.tick_s = float(tick_s)
        self.delay_s = scenario.surface_delay_s
        sd = np.repeat([scenario.surface_position_noise_m, scenario.surface_velocity_noise_mps,
                        scenario.surface_attitude_noise_rad], 3)
        xi = np.stack([scenario.surface_rng(seed, int(i)).standard_normal((int(n_ticks), 9))
                       for i in launch_indices])  # (N, ticks, 9)
        tau = scenario.surface_noise_time_constant_s
        a = math.exp(-self.tick_s / tau) if tau > 0 else 0.0
        kick = math.sqrt(1.0 - a * a)
        for k in range(1, xi.shape[1]):  # Gauss-Markov, in place: e_k = a e_(k-1) + kick xi_k (unit SD)
            xi[:, k] = a * xi[:, k - 1] + kick * xi[:, k]
        self.noise = xi * sd

    def at(self, tick: int) -> SurfacePoses:
        """The surface as the vehicles estimate it at control tick ``tick`` (N flights)."""
        truth = self.track.at(tick * self.tick_s - self.delay_s)
        return self._estimate(truth, self.noise[:, tick])

    def one(self, i: int, tick: int) -> SurfacePoses:
        """Flight ``i``'s estimate at ``tick`` (N = 1)."""
        truth = self.track.one(i, tick * self.tick_s - self.delay_s)
        return self._estimate(truth, self.noise[i:i + 1, tick])

    def _estimate(self, truth: SurfacePoses, noise: np.ndarray) -> SurfacePoses:
        d = truth.displacement_m + noise[:, 0:3]
        w = truth.velocity_mps + noise[:, 3:6]
        frame = expm_so3(noise[:, 6:9]) @ truth.frame
        now = d + w * self.delay_s
        return SurfacePoses(self.track.point_m + now, frame, now, w, truth.acceleration_mps2)


def launch_estimate(track: SurfaceTrack, scenario: Scenario, launch_indices, seed: int) -> SurfacePoses:
    """The estimates at launch (tick 0) of the flights of ``launch_indices``: what their plans aim at
    (the same draws as tick 0 of a :class:`SurfaceSensor` of the flights)."""
    return SurfaceSensor(track, scenario, launch_indices, seed, 1, 1.0).at(0)
