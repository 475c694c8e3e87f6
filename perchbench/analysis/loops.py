"""Linearised loop models of the trackers, built with python-control.

Every loop is a SISO model about an operating point, from the tracker's actual config gains, the
nominal vehicle the tracker was built with, and the scenario's plant (mass, inertia and thrust scale,
motor lag, actuation delay). The loops are decoupled per axis: about any attitude with zero body
rates the trackers cancel ``Omega x J Omega`` exactly and the small-angle error ``e_R`` is the rotation
vector between ``R_c`` and ``R`` in body axes, so roll, pitch and yaw are independent to first order.

**Actuator.** The tracker's torque and thrust demands reach the rigid body through::

    G_act(s) = 1 / (tau_m s + 1) * e^(-s T_d),    T_d = actuation_delay_s (+ h/2 for the zero-order hold)

``tau_m`` is the scenario's ``motor_time_constant_s`` (or the vehicle's when the scenario keeps it),
the motor lag acts per motor and so, being linear, on every torque and on the collective thrust.
``e^(-s T_d)`` is replaced by its Pade approximation of order ``pade_order`` (python-control
``pade``). With ``zoh = true`` (default) the control period ``h = 1/rate_hz`` adds ``h/2`` of delay
(the zero-order hold's phase lag ``-w h/2``).

**Plant ratios.** The tracker inverts its nominal model; the plant differs by
``r_J = J_nominal / J_plant = 1 / inertia_scale`` (rotation) and ``r_T = thrust_scale / mass_scale``
(translation: the thrust the tracker computes for ``m`` accelerates ``m * mass_scale``).

**pd-geometric** (``trackers/pd_geometric.py``), per body axis ``i`` (roll, pitch, yaw)::

    rate loop      L_rate = C(s) * r_J G_act(s) / s,   C(s) = k_p + k_i / s + k_d s / (tau_f s + 1)
                   (tau = J dOmega_c cancels J; tau_f = 1 / (2 pi derivative_filter_hz))
    attitude loop  L_att  = k_R * T_rate(s) / s,       T_rate = L_rate / (1 + L_rate)
    position loop  L_pos  = (k_x + k_v s) / s^2 * r_T * A(s)

where ``A(s)`` is the path from the commanded to the achieved acceleration along the world axis:

* **hover** (``R = I``): horizontal x and y go through the attitude: ``theta_c = a_c / g`` and
  ``a = g r_T theta``, so ``A = T_att`` of pitch (x) or roll (y); vertical z is the collective thrust
  ``T_c = m |a_c - g|``, ``A = G_act``: *direct thrust authority*.
* **perch, stage II** (``R ~ R_P``, ``b_z = -x``, thrust ``T`` along ``-x``, ``R_c`` still from the
  position loop): the roles swap. ``b_zc = f / |f|`` tilts towards ``+z`` by ``delta a_z / (T/m)``
  about body y and the tilt gives ``z'' = (T/m) delta``: the ``T/m`` cancels, so the vertical axis is
  the hover horizontal loop (``A = T_att`` of pitch); x (normal to the wall) is now the thrust axis
  (``A = G_act``); y goes through roll as in hover. **The vertical axis loses its direct thrust
  authority**: it is as fast as the attitude loop allows, and the phase lag of the rate and attitude
  loops (motor lag + delay twice filtered) is in its path.
* **perch, stage III** (``R_c = R_P`` fixed, the last ``epsilon_m`` before contact): the position loop
  only sets ``T_c = m |a_c - g|``. With the thrust along ``-x``, ``d|f| / d f = f / |f| = -x``: to
  first order ``a_c,y`` and ``a_c,z`` have **no effect at all**; the y and z loops are open (loop gain
  zero, no margins to compute) and y, z are double integrators driven only by the attitude error that
  the attitude loop holds at ``R_P`` (``y'' = -(T/m) e_roll``, ``z'' = (T/m) e_pitch``). Only x stays
  closed through the thrust. This is why stage III is kept short (``epsilon_m = 2 cm``): whatever
  vertical error remains at the switch is carried ballistically to the wall.

**se3** (``trackers/se3.py``), per body axis::

    attitude loop  L_att = (k_Omega s + k_R) / (J_plant s^2) * G_act       (at the torque input)
                   T_att = k_R G / (1 + (k_R + k_Omega s) G),  G = G_act / (J_plant s^2)
                   (the reference enters through k_R only: Omega_d is feed-forward)
    position loop  L_pos = (k_x + k_v s) / (m s^2) * r_T * A(s)            (A as above)

Each :class:`Loop` carries the open loop broken at its own input with the inner loops closed and the
outer loops open (the classical cascade analysis) and the closed loop from its reference to its output.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Any

import control as ct
import numpy as np

from perchbench.config import merge_config
from perchbench.errors import UserInputError
from perchbench.problem.scenario import Scenario
from perchbench.problem.vehicle import Vehicle

BODY_AXES = ("roll", "pitch", "yaw")
WORLD_AXES = ("x", "y", "z")
OPERATING_POINTS = ("hover", "perch")
"""``perch`` gives the stage II loops and the stage III statement (loops ``None``)."""


@dataclass(frozen=True)
class AnalysisSettings:
    """How the loops are modelled (``--set analysis.KEY=VALUE``)."""

    pade_order: int = 3
    zoh: bool = True
    omega_min_radps: float = 1e-2
    omega_max_radps: float = 1e4
    n_omega: int = 3000

    @classmethod
    def from_overrides(cls, overrides: dict[str, Any] | None) -> "AnalysisSettings":
        values = merge_config(asdict(cls()), overrides, "analysis")
        if values["pade_order"] < 1 or values["pade_order"] > 6:
            raise UserInputError(f"analysis: parameter 'pade_order' must be 1..6 (higher orders are ill-conditioned), got {values['pade_order']}")
        if not 0 < values["omega_min_radps"] < values["omega_max_radps"]:
            raise UserInputError("analysis: need 0 < omega_min_radps < omega_max_radps")
        if values["n_omega"] < 100:
            raise UserInputError(f"analysis: parameter 'n_omega' must be >= 100, got {values['n_omega']}")
        return cls(**values)

    @property
    def omega(self) -> np.ndarray:
        return np.logspace(np.log10(self.omega_min_radps), np.log10(self.omega_max_radps), self.n_omega)


@dataclass(frozen=True)
class LoopContext:
    """The nominal vehicle (what the tracker inverts), the scenario's plant and the modelling settings."""

    vehicle: Vehicle
    scenario: Scenario
    rate_hz: float = 500.0
    settings: AnalysisSettings = field(default_factory=AnalysisSettings)

    @property
    def plant(self) -> Vehicle:
        return self.scenario.plant_vehicle(self.vehicle)

    @property
    def motor_time_constant_s(self) -> float:
        return float(self.plant.motor_time_constant_s)

    @property
    def delay_s(self) -> float:
        """Total modelled delay: actuation delay plus half a control period with ``zoh``."""
        return float(self.scenario.actuation_delay_s) + (0.5 / self.rate_hz if self.settings.zoh else 0.0)

    @property
    def inertia_ratio(self) -> np.ndarray:
        """``J_nominal / J_plant`` per body axis (diagonal)."""
        return np.diag(self.vehicle.inertia_kgm2) / np.diag(self.plant.inertia_kgm2)

    @property
    def thrust_ratio(self) -> float:
        """``r_T = thrust_scale * m_nominal / m_plant``."""
        return float(self.scenario.thrust_scale * self.vehicle.mass_kg / self.plant.mass_kg)

    def actuator(self) -> ct.StateSpace:
        """``G_act(s)``: motor lag times the Pade approximation of the delay (unit DC gain)."""
        g = ct.tf([1.0], [1.0])
        tau = self.motor_time_constant_s
        if tau > 0:
            g = g * ct.tf([1.0], [tau, 1.0])
        if self.delay_s > 0:
            num, den = ct.pade(self.delay_s, self.settings.pade_order)
            g = g * ct.tf(num, den)
        return ct.ss(g)


@dataclass
class Loop:
    """One linearised loop.

    Attributes:
        tracker, point: tracker name and operating point (``hover`` or ``perch``).
        loop: ``rate``, ``attitude`` or ``position``; axis: body axis (roll, pitch, yaw) or world axis.
        open_loop: the loop transfer function ``L`` broken at the loop's input (inner loops closed),
            ``None`` when the linearisation says the loop is not closed at this point.
        closed_loop: reference -> output with the loop closed (``None`` with ``open_loop``).
        authority: how the loop acts (``thrust``, ``attitude``, ``torque``, ``rate``, ``none``).
        note: one line for the report.
    """

    tracker: str
    point: str
    loop: str
    axis: str
    open_loop: ct.StateSpace | None
    closed_loop: ct.StateSpace | None
    authority: str
    note: str = ""

    @property
    def label(self) -> str:
        return f"{self.point}/{self.loop}/{self.axis}"


def _integrator() -> ct.TransferFunction:
    return ct.tf([1.0], [1.0, 0.0])


def _gains(config: dict[str, Any], key: str) -> np.ndarray:
    return np.broadcast_to(np.asarray(config[key], dtype=float), (3,)).copy()


def rate_pid(k_p: float, k_i: float, k_d: float, derivative_filter_hz: float) -> ct.TransferFunction:
    """``C(s) = k_p + k_i/s + k_d s/(tau_f s + 1)`` (``tau_f = 0`` when the filter is off)."""
    c = ct.tf([k_p], [1.0])
    if k_i:
        c = c + ct.tf([k_i], [1.0, 0.0])
    if k_d:
        tau_f = 1.0 / (2 * np.pi * derivative_filter_hz) if derivative_filter_hz > 0 else 0.0
        if tau_f == 0.0:
            raise UserInputError("analysis: an unfiltered derivative (derivative_filter_hz = 0) has no "
                                 "proper linear model; give the filter a cut-off")
        c = c + ct.tf([k_d, 0.0], [tau_f, 1.0])
    return c


def _closed(open_loop: ct.StateSpace) -> ct.StateSpace:
    return ct.feedback(open_loop, 1)


def _at_points(inner: list[Loop], points, position_loops) -> list[Loop]:
    """The body-axis loops (the same at every operating point) and the position loops of each point."""
    out: list[Loop] = []
    for point in points:
        out += [replace(lp, point=point) for lp in inner]
        out += position_loops(point)
    return out


def _position_loops(tracker: str, point: str, k_x: np.ndarray, k_v: np.ndarray, scale: float,
                    ctx: LoopContext, attitude_closed: dict[str, ct.StateSpace]) -> list[Loop]:
    """Position loops per world axis; ``scale`` is 1 (pd: acceleration) or 1/m (se3: force)."""
    act = ctx.actuator()
    r_t = ctx.thrust_ratio
    out = []
    for i, axis in enumerate(WORLD_AXES):
        pd = ct.ss(ct.tf([k_v[i] * scale, k_x[i] * scale], [1.0, 0.0, 0.0]))
        if point == "hover":
            path = {"x": ("attitude", "pitch"), "y": ("attitude", "roll"), "z": ("thrust", None)}[axis]
        else:
            path = {"x": ("thrust", None), "y": ("attitude", "roll"), "z": ("attitude", "pitch")}[axis]
        kind, body = path
        a = act if kind == "thrust" else attitude_closed[body]
        note = ("collective thrust (direct)" if kind == "thrust"
                else f"through the {body} attitude loop (tilt of the thrust axis)")
        if point == "perch" and axis == "z":
            note += "; no direct thrust authority at the perch attitude"
        lo = ct.ss(pd * (r_t * a))
        out.append(Loop(tracker, point, "position", axis, lo, _closed(lo), kind, note))
    if point == "perch":
        for axis, body in (("y", "roll"), ("z", "pitch")):
            out.append(Loop(tracker, "perch-III", "position", axis, None, None, "none",
                            f"stage III (R_c = R_P): d|f|/df = -x, a_c,{axis} has no first-order effect; "
                            f"open loop, {axis} driven only by the {body} attitude error"))
    return out


def pd_geometric_loops(config: dict[str, Any], ctx: LoopContext, points=OPERATING_POINTS) -> list[Loop]:
    """Rate, attitude and position loops of ``pd-geometric`` (module docstring)."""
    k_p, k_i, k_d = _gains(config, "k_p"), _gains(config, "k_i"), _gains(config, "k_d")
    k_R, k_x, k_v = _gains(config, "k_R"), _gains(config, "k_x"), _gains(config, "k_v")
    fc = float(config["derivative_filter_hz"])
    act = ctx.actuator()
    r_j = ctx.inertia_ratio
    inner: list[Loop] = []
    att_closed: dict[str, ct.StateSpace] = {}
    for i, axis in enumerate(BODY_AXES):
        c = rate_pid(k_p[i], k_i[i], k_d[i], fc)
        l_rate = ct.ss(c * (r_j[i] * act) * _integrator())
        t_rate = _closed(l_rate)
        l_att = ct.ss(k_R[i] * t_rate * _integrator())
        t_att = _closed(l_att)
        att_closed[axis] = t_att
        inner.append(Loop("pd-geometric", "", "rate", axis, l_rate, t_rate, "torque",
                          "PID on the body rate, tau = J dOmega_c"))
        inner.append(Loop("pd-geometric", "", "attitude", axis, l_att, t_att, "rate",
                          "P on e_R, rate loop closed"))
    return _at_points(inner, points, lambda point: _position_loops("pd-geometric", point, k_x, k_v, 1.0, ctx,
                                                                   att_closed))


def se3_loops(config: dict[str, Any], ctx: LoopContext, points=OPERATING_POINTS) -> list[Loop]:
    """Attitude (PD) and position loops of ``se3`` (module docstring)."""
    k_R, k_W = _gains(config, "k_R"), _gains(config, "k_Omega")
    k_x, k_v = _gains(config, "k_x"), _gains(config, "k_v")
    act = ctx.actuator()
    j_plant = np.diag(ctx.plant.inertia_kgm2)
    inner: list[Loop] = []
    att_closed: dict[str, ct.StateSpace] = {}
    for i, axis in enumerate(BODY_AXES):
        g = ct.ss(act * ct.tf([1.0], [j_plant[i], 0.0, 0.0]))
        l_att = ct.ss(ct.tf([k_W[i], k_R[i]], [1.0]) * g) if k_W[i] else ct.ss(k_R[i] * g)
        # T_att = k_R G / (1 + L_att) = k_R / (k_Omega s + k_R) * L_att / (1 + L_att)
        t_att = ct.ss(ct.tf([k_R[i]], [k_W[i], k_R[i]]) * _closed(l_att))
        att_closed[axis] = t_att
        inner.append(Loop("se3", "", "attitude", axis, l_att, t_att, "torque",
                          "PD on e_R, e_Omega (broken at the torque input)"))
    return _at_points(inner, points, lambda point: _position_loops("se3", point, k_x, k_v,
                                                                   1.0 / ctx.vehicle.mass_kg, ctx, att_closed))


LOOP_BUILDERS = {"pd-geometric": pd_geometric_loops, "se3": se3_loops}


def tracker_loops(tracker: str, config: dict[str, Any], ctx: LoopContext, points=OPERATING_POINTS) -> list[Loop]:
    """The loops of a tracker by registry name; only the cascaded linear trackers have a model."""
    if tracker not in LOOP_BUILDERS:
        raise UserInputError(f"no loop model for tracker '{tracker}'; analyzable: {', '.join(sorted(LOOP_BUILDERS))}")
    return LOOP_BUILDERS[tracker](config, ctx, points)
