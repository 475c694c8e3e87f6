"""Margins and bandwidths of a loop, with python-control.

For an open loop ``L`` (negative unit feedback) on the frequency grid ``omega``:

* **gain and phase margins**, their crossover frequencies: ``control.stability_margins(L)`` (the
  smallest margins when there are several crossings). ``gain_margin_db = inf`` when the phase never
  reaches -180 deg.
* **disk margin** (balanced, skew 0): ``alpha = 1 / max_w |S(jw) - 1/2| = 1 / max_w |(S - T)/2|``
  with ``S = 1/(1 + L)``, ``T = L/(1 + L)``; ``control.disk_margins(L, omega, skew=0)`` when the
  installed python-control has it (>= 0.10.1), otherwise the same formula on the grid. The loop
  tolerates any simultaneous gain *and* phase change ``f`` inside the disk whose real-axis intercepts
  are ``[(1 - alpha/2)/(1 + alpha/2), (1 + alpha/2)/(1 - alpha/2)]``: the disk gain margin
  ``20 log10((1 + alpha/2)/(1 - alpha/2))`` dB (inf for ``alpha >= 2``) and the disk phase margin
  ``2 atan(alpha/2)`` (90 deg for ``alpha >= 2``).
* **sensitivity peak** ``M_s = max |S|`` (dB); ``1/M_s`` is the distance of ``L`` to -1.
* **bandwidth** of the closed loop: the first frequency where ``|T(jw)|`` falls 3 dB below ``|T(0)|``
  (interpolated on the grid), and the gain crossover ``w_c`` of ``L``.
* **stable**: every pole of the closed loop (``feedback(L, 1)``, Pade delays included) has a
  negative real part.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import control as ct
import numpy as np

HAS_DISK_MARGINS = hasattr(ct, "disk_margins")


@dataclass(frozen=True)
class LoopMargins:
    """Margins of one loop (SI: rad/s, dB, deg); ``nan`` where undefined."""

    gain_margin_db: float
    phase_margin_deg: float
    gain_crossover_radps: float
    phase_crossover_radps: float
    disk_margin: float
    disk_gain_margin_db: float
    disk_phase_margin_deg: float
    sensitivity_peak_db: float
    bandwidth_radps: float
    stable: bool

    def to_dict(self) -> dict:
        return asdict(self)


def _freq(sys, omega: np.ndarray) -> np.ndarray:
    return np.asarray(sys(1j * omega), dtype=complex).reshape(-1)


def disk_margin_from_sensitivity(l_jw: np.ndarray) -> tuple[float, float, float]:
    """Balanced disk margin ``(alpha, DGM dB, DPM deg)`` from samples of ``L(jw)`` (module docstring)."""
    s = 1.0 / (1.0 + l_jw)
    peak = float(np.max(np.abs(s - 0.5)))
    alpha = 1.0 / peak if peak > 0 else math.inf
    return alpha, *disk_gain_phase(alpha)


def disk_gain_phase(alpha: float) -> tuple[float, float]:
    """Disk gain margin (dB) and phase margin (deg) of a balanced disk margin ``alpha``."""
    if alpha >= 2.0:
        return math.inf, 90.0
    return 20 * math.log10((1 + alpha / 2) / (1 - alpha / 2)), math.degrees(2 * math.atan(alpha / 2))


def bandwidth(t_jw: np.ndarray, omega: np.ndarray, dc: float) -> float:
    """First frequency where ``|T|`` drops 3 dB below ``|dc|`` (nan if it never does)."""
    mag = np.abs(t_jw)
    level = abs(dc) / math.sqrt(2.0)
    below = np.flatnonzero(mag < level)
    if below.size == 0 or abs(dc) == 0:
        return math.nan
    k = below[0]
    if k == 0:
        return float(omega[0])
    # interpolate in log-log between the last sample above and the first below
    x0, x1 = math.log(omega[k - 1]), math.log(omega[k])
    y0, y1 = math.log(mag[k - 1]), math.log(mag[k])
    yl = math.log(level)
    return float(math.exp(x0 + (yl - y0) * (x1 - x0) / (y1 - y0)))


def loop_margins(open_loop, omega: np.ndarray) -> LoopMargins:
    """All the margins of ``open_loop`` on the grid ``omega`` (see the module docstring)."""
    gm, pm, _sm, wpc, wgc, _wms = ct.stability_margins(open_loop)
    gm_db = math.inf if not np.isfinite(gm) else 20 * math.log10(gm)
    l_jw = _freq(open_loop, omega)
    if HAS_DISK_MARGINS:
        dm, dgm, dpm = ct.disk_margins(open_loop, omega, skew=0.0)
        dm, dgm, dpm = float(dm), float(dgm), float(dpm)
    else:  # pragma: no cover - older python-control
        dm, dgm, dpm = disk_margin_from_sensitivity(l_jw)
    s_jw = 1.0 / (1.0 + l_jw)
    closed = ct.feedback(open_loop, 1)
    poles = ct.poles(closed)
    stable = bool(np.all(np.real(poles) < 0))
    t_jw = l_jw / (1.0 + l_jw)
    dc = float(np.real(ct.dcgain(closed)))
    return LoopMargins(
        gain_margin_db=float(gm_db),
        phase_margin_deg=float(pm) if np.isfinite(pm) else math.inf,
        gain_crossover_radps=float(wgc) if np.isfinite(wgc) else math.nan,
        phase_crossover_radps=float(wpc) if np.isfinite(wpc) else math.nan,
        disk_margin=dm,
        disk_gain_margin_db=dgm,
        disk_phase_margin_deg=dpm,
        sensitivity_peak_db=float(20 * np.log10(np.max(np.abs(s_jw)))),
        bandwidth_radps=bandwidth(t_jw, omega, dc),
        stable=stable,
    )


def step_metrics(sys, t_final: float, n: int = 4000) -> dict:
    """Rise time (10-90 %), overshoot (%) and 2 % settling time of a unit step of ``sys``."""
    t = np.linspace(0.0, t_final, n)
    resp = ct.step_response(sys, t)
    return response_metrics(resp.time, np.asarray(resp.outputs).reshape(-1))


def response_metrics(t: np.ndarray, y: np.ndarray, final: float | None = None) -> dict:
    """Rise time (10-90 % of ``final``), overshoot (%) and 2 % settling time of a step response."""
    y = np.asarray(y, dtype=float)
    yf = float(y[-1]) if final is None else float(final)
    if yf == 0:
        return {"rise_time_s": math.nan, "overshoot_pct": math.nan, "settling_time_s": math.nan}

    def first_cross(level: float) -> float:
        k = int(np.argmax(y / yf >= level))
        if y[k] / yf < level:
            return math.nan
        if k == 0:
            return float(t[0])
        y0, y1 = y[k - 1] / yf, y[k] / yf
        return float(t[k - 1] + (level - y0) * (t[k] - t[k - 1]) / (y1 - y0))

    rise = first_cross(0.9) - first_cross(0.1)
    overshoot = max(0.0, 100.0 * (float(np.max(y / yf)) - 1.0))
    outside = np.flatnonzero(np.abs(y / yf - 1.0) > 0.02)
    settle = float(t[outside[-1] + 1]) if outside.size and outside[-1] + 1 < len(t) else (
        math.nan if outside.size else float(t[0]))
    return {"rise_time_s": rise, "overshoot_pct": overshoot, "settling_time_s": settle}
