"""Template tracker: copy this file to write your own (it is a complete, working tracker).

``OpenLoopTracker`` applies the motor thrusts that differential flatness says the plan needs, with no
feedback at all::

    tau_ref = J dOmega_ref + Omega_ref x J Omega_ref,    [T1..T4] = A^-1 [tau_ref; T_ref]

On the nominal plant, started on the plan, it follows the plan up to integration error; any model
error or disturbance drifts it away. That makes it a useful yardstick for how much a feedback tracker
is doing. It shows what a tracker implements: a ``config_file`` with ``rate_hz`` and the settings
schema that declares its keys (``config_schema``, a dataclass extending
:class:`~perchbench.tracking.TrackerSettings`), ``reset`` (tabulate the references once with
:class:`~perchbench.reference.ReferenceTable`), ``command`` (batched: N states in, (N, 4) thrusts
out) and, for replanning, ``switch_plan`` (re-tabulate one flight from a control tick on). Register a copy in your package with::

    [project.entry-points."perchbench.trackers"]
    open-loop = "mypkg.template:OpenLoopTracker"
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perchbench.model import State, numpy_backend
from perchbench.reference import ReferenceTable
from perchbench.tracking import Tracker, TrackerSettings


@dataclass(frozen=True)
class OpenLoopSettings(TrackerSettings):
    """The settings of ``open-loop``: one field per key of ``template.toml`` (which holds the defaults).
    ``rate_hz`` comes from :class:`TrackerSettings`; declare more as ``name: type = setting(...)``
    (:func:`perchbench.config.setting`)."""


class OpenLoopTracker(Tracker):
    """Flatness feed-forward motor thrusts, no feedback (parameters in ``template.toml``)."""

    name = "open-loop"
    config_file = Path(__file__).with_name("template.toml")
    config_schema = OpenLoopSettings

    def reset(self, trajectories, launches, horizon_s: float) -> None:
        # tabulated at half the command interval, so each hold interval can use its midpoint
        ref = ReferenceTable.build(trajectories, self.vehicle, 0.5 / self.rate_hz, horizon_s + 1.0 / self.rate_hz)
        torque = numpy_backend.body_torque(self.vehicle.inertia_kgm2, ref.body_rate_radps, ref.body_accel_radps2)
        wrench = np.concatenate([torque, ref.thrust_n[..., None]], axis=-1)
        self._motors = numpy_backend.motor_commands(self.vehicle.inverse_allocation_matrix, wrench)  # (N, K, 4)
        self._ref = ref

    def switch_plan(self, index: int, trajectory, from_t_s: float, until_t_s: float) -> None:
        # a replan takes over: re-tabulate this flight from the switch on (needed for --replan)
        ref = self._ref
        k0, k1 = ref.index(from_t_s), int(np.ceil(until_t_s / ref.dt_s)) + 2
        ref.splice(index, trajectory, k0, k1, self.vehicle)
        k1 = min(k1, len(ref.t_s) - 1)
        torque = numpy_backend.body_torque(self.vehicle.inertia_kgm2, ref.body_rate_radps[index, k0:k1 + 1],
                                           ref.body_accel_radps2[index, k0:k1 + 1])
        wrench = np.concatenate([torque, ref.thrust_n[index, k0:k1 + 1, None]], axis=-1)
        self._motors[index, k0:k1 + 1] = numpy_backend.motor_commands(self.vehicle.inverse_allocation_matrix, wrench)

    def command(self, t_s: float, state: State) -> np.ndarray:
        # the plan's thrust at the middle of the hold interval (second-order accurate feed-forward)
        k = min(self._ref.index(t_s) + 1, len(self._ref.t_s) - 1)
        return np.clip(self._motors[:, k], self.vehicle.thrust_min_n, self.vehicle.thrust_max_n)
