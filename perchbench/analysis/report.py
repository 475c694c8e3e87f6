"""``perchbench analyze``: the loops' margins as ``analysis.md`` (+ ``analysis.json``) and Bode plots (PNG).

Output folder layout::

    analysis.md                 the summary: model, gains, margins per loop, the perch-attitude notes
    analysis.json               the same numbers, machine-readable
    bode-<point>-<loop>.png     |L(jw)| and arg L(jw) of every axis of one loop at one operating point
"""

from __future__ import annotations

import json
import math
import sys
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from perchbench.analysis.loops import AnalysisSettings, Loop, LoopContext, tracker_loops
from perchbench.analysis.margins import LoopMargins, loop_margins
from perchbench.errors import UserInputError
from perchbench.results import check_output_folder
from perchbench.problem.launches import Target
from perchbench.registry import tracker_class
from perchbench.problem.scenario import load_scenario
from perchbench.problem.vehicle import load_vehicle


def _num(v: float, digits: int = 1) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    if math.isinf(v):
        return "∞"
    return f"{v:.{digits}f}"


def bode_figures(loops: list[Loop], omega: np.ndarray, margins: dict[str, LoopMargins], out: Path,
                 scenario: str = "") -> list[Path]:
    """One PNG per (operating point, loop) with every axis; crossovers marked."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups: dict[tuple[str, str], list[Loop]] = {}
    for lp in loops:
        if lp.open_loop is not None:
            groups.setdefault((lp.point, lp.loop), []).append(lp)
    paths = []
    for (point, loop), members in groups.items():
        fig, (ax_m, ax_p) = plt.subplots(2, 1, sharex=True, figsize=(7, 6))
        for lp in members:
            resp = np.asarray(lp.open_loop(1j * omega)).reshape(-1)
            mag = 20 * np.log10(np.abs(resp))
            phase = np.degrees(np.unwrap(np.angle(resp)))
            # shift the unwrapped phase so that it starts in (-360, 0]
            phase -= 360.0 * np.ceil(phase[0] / 360.0)
            line, = ax_m.semilogx(omega, mag, label=lp.axis)
            ax_p.semilogx(omega, phase, color=line.get_color())
            m = margins.get(lp.label)
            if m is not None and np.isfinite(m.gain_crossover_radps):
                ax_m.axvline(m.gain_crossover_radps, color=line.get_color(), ls=":", lw=0.8)
                ax_p.axvline(m.gain_crossover_radps, color=line.get_color(), ls=":", lw=0.8)
        ax_m.axhline(0.0, color="k", lw=0.6)
        ax_p.axhline(-180.0, color="k", lw=0.6)
        ax_m.set_ylabel("|L| (dB)")
        ax_p.set_ylabel("arg L (deg)")
        ax_p.set_xlabel("frequency (rad/s)")
        ax_m.set_ylim(-80, 80)
        ax_p.set_ylim(-540, 90)
        ax_m.legend(loc="upper right")
        ax_m.set_title(f"{members[0].tracker}: {loop} loop at {point} (open loop L)"
                       + (f", plant scenario {scenario}" if scenario else ""))
        ax_m.grid(True, which="both", alpha=0.3)
        ax_p.grid(True, which="both", alpha=0.3)
        fig.tight_layout()
        path = out / f"bode-{point}-{loop}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def margins_table(loops: list[Loop], margins: dict[str, LoopMargins]) -> list[str]:
    lines = ["| point | loop | axis | acts through | w_c (rad/s) | GM (dB) | PM (deg) | disk α | disk GM (dB) "
             "| disk PM (deg) | M_s (dB) | BW (rad/s) | closed loop |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for lp in loops:
        m = margins.get(lp.label)
        if m is None:
            lines.append(f"| {lp.point} | {lp.loop} | {lp.axis} | {lp.authority} | – | – | – | – | – | – | – | – "
                         f"| open (no authority) |")
            continue
        lines.append(
            f"| {lp.point} | {lp.loop} | {lp.axis} | {lp.authority} | {_num(m.gain_crossover_radps)} "
            f"| {_num(m.gain_margin_db)} | {_num(m.phase_margin_deg)} | {_num(m.disk_margin, 2)} "
            f"| {_num(m.disk_gain_margin_db)} | {_num(m.disk_phase_margin_deg)} | {_num(m.sensitivity_peak_db)} "
            f"| {_num(m.bandwidth_radps)} | {'stable' if m.stable else '**unstable**'} |")
    return lines


def analyze(tracker: str, vehicle: str = "default", scenario: str = "nominal", out: Path | None = None,
            force: bool = False, overrides: dict[str, dict] | None = None, command: str = "") -> Path:
    """Build the loops of ``tracker``, compute their margins and write the output folder."""
    overrides = dict(overrides or {})
    cls = tracker_class(tracker)
    allowed = {tracker, "analysis"}
    for scope in overrides:
        if scope not in allowed:
            raise UserInputError(f"--set scope '{scope}' is not used by analyze; allowed: {', '.join(sorted(allowed))}")
    veh = load_vehicle(vehicle)
    sc = load_scenario(scenario)
    settings = AnalysisSettings.from_overrides(overrides.get("analysis"))
    config = cls(veh, Target.default(), overrides.get(tracker)).config
    ctx = LoopContext(veh, sc, float(config.get("rate_hz", 500.0)), settings)
    loops = tracker_loops(tracker, config, ctx)
    if out is None:
        stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
        out = Path("runs") / f"{stamp}-analyze-{tracker}"
    out = Path(out)
    check_output_folder(out, force)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UserInputError(f"cannot create the output folder {out}: {err.strerror or err}") from None

    omega = settings.omega
    margins = {lp.label: loop_margins(lp.open_loop, omega) for lp in loops if lp.open_loop is not None}
    figures = bode_figures(loops, omega, margins, out, sc.name)
    write_json(out / "analysis.json", tracker, config, ctx, loops, margins, command)
    (out / "analysis.md").write_text(markdown(tracker, config, ctx, loops, margins, figures, command))
    return out


def _context_dict(ctx: LoopContext) -> dict[str, Any]:
    return {
        "vehicle": ctx.vehicle.to_dict(),
        "scenario": ctx.scenario.to_dict(),
        "motor_time_constant_s": ctx.motor_time_constant_s,
        "delay_s": ctx.delay_s,
        "actuation_delay_s": ctx.scenario.actuation_delay_s,
        "zoh": ctx.settings.zoh,
        "pade_order": ctx.settings.pade_order,
        "rate_hz": ctx.rate_hz,
        "inertia_ratio": ctx.inertia_ratio.tolist(),
        "thrust_ratio": ctx.thrust_ratio,
    }


def write_json(path: Path, tracker: str, config: dict, ctx: LoopContext, loops: list[Loop],
               margins: dict[str, LoopMargins], command: str) -> None:
    def clean(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None if math.isnan(v) else ("inf" if v > 0 else "-inf")
        return v
    data = {
        "command": command,
        "tracker": tracker,
        "config": config,
        "context": _context_dict(ctx),
        "loops": [
            {"point": lp.point, "loop": lp.loop, "axis": lp.axis, "authority": lp.authority, "note": lp.note,
             "margins": None if lp.label not in margins else
             {k: clean(v) for k, v in margins[lp.label].to_dict().items()}}
            for lp in loops
        ],
    }
    path.write_text(json.dumps(data, indent=2))


def markdown(tracker: str, config: dict, ctx: LoopContext, loops: list[Loop], margins: dict[str, LoopMargins],
             figures: list[Path], command: str) -> str:
    sc = ctx.scenario
    h_half = 0.5 / ctx.rate_hz if ctx.settings.zoh else 0.0
    gain_keys = [k for k in ("k_x", "k_v", "k_R", "k_p", "k_i", "k_d", "k_Omega", "derivative_filter_hz")
                 if k in config]
    lines = [
        f"# Stability analysis: `{tracker}` on vehicle `{ctx.vehicle.name}`, scenario `{sc.name}`",
        "",
        f"`{command}`" if command else "",
        "",
        "## Model",
        "",
        f"- plant: mass × {sc.mass_scale:g}, inertia × {sc.inertia_scale:g}, thrust × {sc.thrust_scale:g} "
        f"(J_nominal/J_plant = {', '.join(f'{v:.3g}' for v in ctx.inertia_ratio)}; "
        f"r_T = {ctx.thrust_ratio:.3g})",
        f"- motor lag τ_m = {ctx.motor_time_constant_s * 1e3:g} ms (first order on every torque and the thrust)",
        f"- delay T_d = {sc.actuation_delay_s * 1e3:g} ms actuation + {h_half * 1e3:g} ms zero-order hold "
        f"({ctx.rate_hz:g} Hz) = {ctx.delay_s * 1e3:g} ms, Padé order {ctx.settings.pade_order}",
        "- loops linearised per axis (module `perchbench.analysis.loops`); each open loop `L` is broken at "
        "the loop's own input with the inner loops closed and the outer loops open",
        "",
        "| gain | value |",
        "|---|---|",
    ]
    lines += [f"| `{k}` | {config[k]} |" for k in gain_keys]
    lines += ["", "## Margins", "",
              "GM, PM: classical margins (smallest over all crossings); disk α: balanced disk margin "
              "(skew 0, `1/max|S - 1/2|`), disk GM/PM: the simultaneous gain/phase variation it tolerates; "
              "M_s: peak of |S|; BW: −3 dB bandwidth of the closed loop.", ""]
    lines += margins_table(loops, margins)
    unstable = [lp.label for lp in loops if lp.label in margins and not margins[lp.label].stable]
    lines += ["", "## Notes", ""]
    if unstable:
        lines.append(f"- **closed loop unstable in the linear model**: {', '.join(unstable)}")
    lines += [
        "- The inner (rate, attitude) loops are body-axis loops: with zero body rates the tracker cancels "
        "`Omega x J Omega`, so they are the same about hover and about the perch attitude.",
        "- **Perch attitude (b_z = −x).** Stage II (`R_c` from the position loop): the vertical axis z "
        "loses its direct thrust authority and acts through the pitch attitude loop, x (normal to the "
        "wall) becomes the thrust axis. Stage III (`R_c = R_P`, last `epsilon_m`): `T_c = m|a_c − g|` is "
        "the only output of the position loop and `d|f|/df = −x`, so y and z have zero loop gain: those "
        "loops are open (rows `perch-III`), y and z coast ballistically apart from the attitude error.",
    ]
    for lp in loops:
        if lp.open_loop is None:
            lines.append(f"- `{lp.label}`: {lp.note}")
    lines += ["", "## Bode plots", ""]
    lines += [f"![{p.stem}]({p.name})" for p in figures]
    return "\n".join(lines) + "\n"


def print_design(vehicle: str, scenario: str | None, overrides: dict[str, dict] | None, command: str = "") -> str:
    """``perchbench analyze --tracker pd-geometric --design``: the derived gains as TOML (also returned)."""
    from perchbench.analysis.design import DesignTargets, design_pd_geometric

    overrides = dict(overrides or {})
    allowed = {"pd-geometric", "analysis", "design"}
    for scope in overrides:
        if scope not in allowed:
            raise UserInputError(f"--set scope '{scope}' is not used by analyze --design; allowed: "
                                 f"{', '.join(sorted(allowed))}")
    veh = load_vehicle(vehicle)
    cls = tracker_class("pd-geometric")
    base = cls(veh, Target.default(), overrides.get("pd-geometric")).config
    sc = load_scenario(scenario or base["design_scenario"])
    targets = DesignTargets.from_overrides({**base["design"], **(overrides.get("design") or {})})
    settings = AnalysisSettings.from_overrides(overrides.get("analysis"))
    result = design_pd_geometric(base, veh, sc, targets, settings)
    header = (f"pd-geometric gains derived by perchbench.analysis.design for vehicle '{veh.name}'\n"
              f"{command}\n" if command else
              f"pd-geometric gains derived by perchbench.analysis.design for vehicle '{veh.name}'\n")
    header += "targets: " + ", ".join(f"{k}={v:g}" for k, v in targets.__dict__.items())
    text = result.toml(header.rstrip("\n"))
    worst = []
    for label, m in result.margins.items():
        worst.append(f"# {label}: PM {m.phase_margin_deg:.1f} deg, GM {m.gain_margin_db:.1f} dB, "
                     f"disk {m.disk_margin:.2f}, BW {m.bandwidth_radps:.1f} rad/s")
    text += "# margins on the design scenario:\n" + "\n".join(worst) + "\n"
    text += f"# fly them: {result.set_flags()}\n"
    sys.stdout.write(text)
    return text
