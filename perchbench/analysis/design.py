"""``pd-geometric`` gains derived with python-control from stated design targets.

The cascade is designed by **pole placement** on the loops of :mod:`perchbench.analysis.loops`, with
the bandwidth of each pole pair as large as the **margin targets** allow on the full linearised loops
of a *design scenario* (default ``mismatch``: 30 ms motor lag, 10 ms delay, +20 % inertia, +15 % mass):

1. **Attitude + rate (roll, pitch).** With ideal motors the pair (outer P ``k_R``, inner P ``k_p``) is
   state feedback on the double integrator ``theta'' = dOmega_c``:
   ``dOmega_c = k_p (k_R (theta_c - theta) - theta')``, i.e. ``K = [k_p k_R, k_p]``. The poles
   ``s^2 + 2 zeta_a w_a s + w_a^2`` are placed with ``control.acker`` (``k_p = K[1]``,
   ``k_R = K[0] / K[1]``). ``w_a`` is the largest on a log grid for which, with the design scenario's
   lag and delay (Pade) and the inertia error, the rate loop has phase margin >=
   ``rate_phase_margin_deg`` and gain margin >= ``rate_gain_margin_db``, the attitude loop phase margin >=
   ``attitude_phase_margin_deg`` and gain margin >= ``attitude_gain_margin_db``, and both closed loops
   are stable. ``k_i = integral_zero_radps * k_p`` (the PI zero, trims torque offsets only); ``k_d`` and
   the filter are kept from the tracker's config (not a design variable).
2. **Yaw** uses the same construction at ``w_yaw = yaw_ratio * w_a`` (yaw torque is the rotors'
   reaction torque: small authority), ``k_i = 0``; its margins are checked, not searched.
3. **Position (x, y, z).** Pole placement on ``x'' = a_c`` (``K = [k_x, k_v]``) for
   ``s^2 + 2 zeta_p w_p s + w_p^2``; ``w_p`` is the largest at most ``w_a / position_separation`` such that
   every position loop (hover x, y, z; perch stage II x, y, z) has phase margin >=
   ``position_phase_margin_deg``, gain margin >= ``position_gain_margin_db`` and is stable.

Because the tracker inverts the nominal inertia (``tau = J dOmega_c``) the loops are normalised by J:
the gains follow the vehicle through its motor lag (when the design scenario keeps the vehicle's own),
the control rate and the design scenario's mismatch. ``perchbench analyze --tracker pd-geometric
--design`` prints the result as TOML (``docs/analysis.md``). These are ``pd-geometric``'s default gains:
``gains = "design"`` in its TOML calls :func:`designed_gains` at set-up.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from perchbench.analysis.gain_cache import cached
from perchbench.config import merge_config
from perchbench.errors import UserInputError
from perchbench.problem.scenario import Scenario
from perchbench.problem.vehicle import Vehicle

if TYPE_CHECKING:
    from perchbench.analysis.loops import AnalysisSettings
    from perchbench.analysis.margins import LoopMargins

# python-control and the loop models are imported where a design runs: a run whose gains come from the
# cache (perchbench.analysis.gain_cache) never loads them.


@dataclass(frozen=True)
class DesignTargets:
    """Design targets: the ``[design]`` table of ``trackers/pd_geometric.toml`` (these defaults are that
    table; a test keeps them equal), ``--set pd-geometric.design.KEY=VALUE`` on any run, or
    ``--set design.KEY=VALUE`` with ``perchbench analyze --design``."""

    rate_phase_margin_deg: float = 30.0
    rate_gain_margin_db: float = 6.0
    attitude_phase_margin_deg: float = 30.0
    attitude_gain_margin_db: float = 3.0
    attitude_zeta: float = 1.0
    yaw_ratio: float = 0.35
    integral_zero_radps: float = 0.4
    position_zeta: float = 0.9
    position_separation: float = 3.0
    position_phase_margin_deg: float = 20.0
    position_gain_margin_db: float = 3.0
    omega_min_radps: float = 1.0
    omega_max_radps: float = 150.0

    @classmethod
    def from_overrides(cls, overrides: dict[str, Any] | None) -> "DesignTargets":
        values = merge_config(asdict(cls()), overrides, "design")
        for key, value in values.items():
            if value < 0 or (value == 0 and key not in ("integral_zero_radps",)):
                raise UserInputError(f"design: parameter '{key}' must be positive, got {value}")
        if values["omega_min_radps"] >= values["omega_max_radps"]:
            raise UserInputError("design: need omega_min_radps < omega_max_radps")
        return cls(**values)


@dataclass
class DesignResult:
    gains: dict[str, Any]
    attitude_omega_radps: float
    yaw_omega_radps: float
    position_omega_radps: float
    margins: dict[str, LoopMargins]
    scenario: str

    def toml(self, header: str = "") -> str:
        lines = [f"# {line}" for line in header.splitlines()] if header else []
        lines.append(f"# pole placement: attitude w_a = {self.attitude_omega_radps:.2f} rad/s, "
                     f"yaw {self.yaw_omega_radps:.2f} rad/s, position w_p = {self.position_omega_radps:.2f} rad/s "
                     f"(design scenario '{self.scenario}')")
        for key in ("k_x", "k_v", "k_R", "k_p", "k_i", "k_d"):
            lines.append(f"{key} = [{', '.join(_fmt(v) for v in self.gains[key])}]")
        return "\n".join(lines) + "\n"

    def set_flags(self, tracker: str = "pd-geometric") -> str:
        """The ``--set`` flags that fly these gains."""
        return " ".join(f"--set {tracker}.{k}=[{','.join(_fmt(v) for v in self.gains[k])}]"
                        for k in ("k_x", "k_v", "k_R", "k_p", "k_i"))


def _fmt(v: float) -> str:
    text = f"{v:.4g}"
    return text if any(c in text for c in ".en") else text + ".0"


def place_double_integrator(omega: float, zeta: float) -> tuple[float, float]:
    """State feedback ``K = [k0, k1]`` placing ``s^2 + 2 zeta omega s + omega^2`` for ``x'' = u``."""
    a = np.array([[0.0, 1.0], [0.0, 0.0]])
    b = np.array([[0.0], [1.0]])
    poles = np.roots([1.0, 2 * zeta * omega, omega ** 2])
    import control as ct

    k = np.asarray(ct.acker(a, b, poles)).reshape(-1)
    return float(k[0]), float(k[1])


def _attitude_gains(omega: float, zeta: float) -> tuple[float, float]:
    """(k_R, k_p) of the attitude/rate cascade for the pole pair (omega, zeta)."""
    k0, k1 = place_double_integrator(omega, zeta)
    return k0 / k1, k1


def _ok(m, pm: float, gm: float) -> bool:
    return m.stable and m.phase_margin_deg >= pm and m.gain_margin_db >= gm


@dataclass(frozen=True)
class _Quick:
    """Classical margins and closed-loop stability only (what the search needs; fast)."""

    phase_margin_deg: float
    gain_margin_db: float
    stable: bool


def _quick_margins(open_loop) -> _Quick:
    import control as ct

    gm, pm, *_ = ct.stability_margins(open_loop)
    gm_db = math.inf if not np.isfinite(gm) else 20 * math.log10(gm)
    stable = bool(np.all(np.real(ct.poles(ct.feedback(open_loop, 1))) < 0))
    return _Quick(float(pm) if np.isfinite(pm) else math.inf, gm_db, stable)


def _largest(ok, lo: float, hi: float, n_scan: int = 24, n_bisect: int = 10) -> float | None:
    """Largest ``w`` in ``[lo, hi]`` with ``ok(w)``: a descending log scan, then bisection above the
    first feasible point (the margins fall with the bandwidth; the scan guards against a non-monotone
    stretch at the top)."""
    if hi < lo:
        return None
    grid = np.geomspace(lo, hi, n_scan)[::-1]
    for i, w in enumerate(grid):
        if ok(float(w)):
            if i == 0:
                return float(w)
            a, b = math.log(w), math.log(grid[i - 1])  # ok(a), not ok(b)
            for _ in range(n_bisect):
                mid = 0.5 * (a + b)
                if ok(math.exp(mid)):
                    a = mid
                else:
                    b = mid
            return float(math.exp(a))
    return None


def design_pd_geometric(base_config: dict[str, Any], vehicle: Vehicle, scenario: Scenario,
                        targets: DesignTargets = DesignTargets(),
                        settings: AnalysisSettings | None = None, margins: bool = True) -> DesignResult:
    """Derive ``k_R, k_p, k_i, k_x, k_v`` (module docstring); other keys come from ``base_config``.
    ``settings``: the loop models' (default :class:`~perchbench.analysis.loops.AnalysisSettings`).
    ``margins``: also report the full margins (disk margins included) of the designed loops in
    ``DesignResult.margins``; False leaves it empty (the gains are the same, the search never uses them)."""
    from perchbench.analysis.loops import AnalysisSettings, LoopContext, pd_geometric_loops
    from perchbench.analysis.margins import loop_margins

    settings = AnalysisSettings() if settings is None else settings
    ctx = LoopContext(vehicle, scenario, float(base_config["rate_hz"]), settings)
    omega_grid = settings.omega
    cfg = dict(base_config)
    k_d = np.broadcast_to(np.asarray(cfg["k_d"], dtype=float), (3,))

    def evaluate(c: dict[str, Any], which: set, full: bool = False) -> dict:
        out = {}
        for lp in pd_geometric_loops(c, ctx, points=("hover", "perch")):
            if lp.open_loop is None or (lp.loop, lp.axis) not in which and lp.loop not in which:
                continue
            if lp.point == "perch" and lp.loop != "position":
                continue  # identical to hover
            out[lp.label] = loop_margins(lp.open_loop, omega_grid) if full else _quick_margins(lp.open_loop)
        return out

    def attitude_config(w_a: float, w_yaw: float) -> dict[str, Any]:
        k_r, k_p = _attitude_gains(w_a, targets.attitude_zeta)
        k_ry, k_py = _attitude_gains(w_yaw, targets.attitude_zeta)
        c = dict(cfg)
        c["k_R"] = [k_r, k_r, k_ry]
        c["k_p"] = [k_p, k_p, k_py]
        c["k_i"] = [targets.integral_zero_radps * k_p] * 2 + [0.0]
        c["k_d"] = list(k_d)
        return c

    def attitude_ok(w: float) -> bool:
        m = evaluate(attitude_config(w, targets.yaw_ratio * w),
                     {("rate", "pitch"), ("attitude", "pitch"), ("rate", "roll"), ("attitude", "roll")})
        return all(_ok(v, targets.rate_phase_margin_deg, targets.rate_gain_margin_db)
                   for k, v in m.items() if "/rate/" in k) and \
            all(_ok(v, targets.attitude_phase_margin_deg, targets.attitude_gain_margin_db)
                for k, v in m.items() if "/attitude/" in k)

    w_a = _largest(attitude_ok, targets.omega_min_radps, targets.omega_max_radps)
    if w_a is None:
        raise UserInputError(
            f"design: no attitude bandwidth in [{targets.omega_min_radps}, {targets.omega_max_radps}] rad/s "
            f"meets the margin targets under scenario '{scenario.name}'")
    w_yaw = targets.yaw_ratio * w_a
    cfg = attitude_config(w_a, w_yaw)

    def position_config(w: float) -> dict[str, Any]:
        k_x, k_v = place_double_integrator(float(w), targets.position_zeta)
        return dict(cfg, k_x=[k_x] * 3, k_v=[k_v] * 3)

    def position_ok(w: float) -> bool:
        m = evaluate(position_config(w), {"position"})
        return all(_ok(v, targets.position_phase_margin_deg, targets.position_gain_margin_db) for v in m.values())

    w_p = _largest(position_ok, targets.omega_min_radps, w_a / targets.position_separation)
    if w_p is not None:
        cfg = position_config(w_p)
    if w_p is None:
        raise UserInputError(f"design: no position bandwidth meets the margin targets under scenario '{scenario.name}'")
    loops = evaluate(cfg, {"rate", "attitude", "position"}, full=True) if margins else {}
    gains = {k: [float(v) for v in np.broadcast_to(np.asarray(cfg[k], dtype=float), (3,))]
             for k in ("k_x", "k_v", "k_R", "k_p", "k_i", "k_d")}
    return DesignResult(gains, w_a, w_yaw, w_p, loops, scenario.name)


DESIGNED_KEYS = ("k_x", "k_v", "k_R", "k_p", "k_i")
"""The ``pd-geometric`` parameters that ``gains = "design"`` derives (``k_d`` and the filter are kept)."""


def designed_gains(config: dict[str, Any], vehicle: Vehicle) -> dict[str, list[float]]:
    """The gains of ``gains = "design"`` in a ``pd-geometric`` config: :func:`design_pd_geometric` for the
    config's ``[design]`` targets and ``design_scenario`` on ``vehicle`` (the vehicle the tracker is built
    for). A pure function of those inputs: memoised per process and kept on disk
    (:mod:`perchbench.analysis.gain_cache`), so only the first run on a vehicle and settings designs
    (~1-2 s); later runs and their workers read the same gains, bit for bit."""
    from perchbench.problem.scenario import load_scenario

    targets = DesignTargets.from_overrides(config.get("design"))
    k_d = tuple(float(v) for v in np.broadcast_to(np.asarray(config["k_d"], dtype=float), (3,)))
    scenario = load_scenario(str(config["design_scenario"]))
    gains = _designed(vehicle, scenario, targets, float(config["rate_hz"]), k_d,
                      float(config["derivative_filter_hz"]))
    return {k: list(v) for k, v in gains}


@functools.lru_cache(maxsize=32)
def _designed(vehicle: Vehicle, scenario: Scenario, targets: DesignTargets, rate_hz: float,
              k_d: tuple[float, ...], derivative_filter_hz: float) -> tuple:
    def design() -> dict[str, list[float]]:
        base = {"rate_hz": rate_hz, "k_d": list(k_d), "derivative_filter_hz": derivative_filter_hz,
                **{k: [0.0] * 3 for k in DESIGNED_KEYS}}
        result = design_pd_geometric(base, vehicle, scenario, targets, margins=False)
        return {k: [float(v) for v in result.gains[k]] for k in DESIGNED_KEYS}

    def valid(value) -> bool:
        return isinstance(value, dict) and all(
            isinstance(value.get(k), list) and len(value[k]) == 3
            and all(isinstance(v, float) and math.isfinite(v) for v in value[k]) for k in DESIGNED_KEYS)

    inputs = {"vehicle": vehicle, "scenario": scenario, "targets": targets, "rate_hz": rate_hz, "k_d": k_d,
              "derivative_filter_hz": derivative_filter_hz}
    gains = cached("pd-geometric-gains", inputs, design, valid)
    return tuple((k, tuple(gains[k])) for k in DESIGNED_KEYS)
