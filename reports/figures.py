"""Report figures (matplotlib, PNG, no display needed).

* ``paths3d-<planner>-<tracker>-<scenario>.png``: 3-D paths of the traced launches with the wall and the
  perch point (as the paper's Fig. 4), flown path solid and plan dashed;
* ``contacts.png`` (and ``contacts-2.png``, ... beyond :data:`PANELS_PER_FIGURE` combinations): one panel
  per planner x tracker x scenario with the contact points on the wall plane (y, z in cm), zoomed on the
  perched flights, the success circle (the contact-error criterion), n and the success rate with its
  95 % Wilson interval; contacts outside the view are marked at its edge, flights without contact counted;
* ``pitch.png`` (``pitch-2.png``, ...): pitch of the traced launches against the time to the end of the
  flight (contact for a perched one), unwrapped, one panel per combination with a legend.

Every figure stays within :data:`MAX_PIXELS` on its longer side whatever the number of combinations.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from perchbench.results import read_flight  # noqa: E402
from perchbench.rotations import from_quaternion, pitch_deg  # noqa: E402


def _flights(out_dir: Path) -> dict[tuple[str, str, str], list[tuple[int, dict]]]:
    """Traced flights grouped by (planner, tracker, scenario); names are planner-tracker-scenario-launch."""
    groups: dict = {}
    for path in sorted((out_dir / "flights").glob("*.csv")):
        parts = path.stem.rsplit("-", 1)
        if len(parts) != 2 or not parts[1].isdigit():
            continue
        groups.setdefault(parts[0], []).append((int(parts[1]), path))
    return groups


def _split_label(label: str, combos: list[tuple[str, str, str]]) -> tuple[str, str, str] | None:
    for c in combos:
        if label == "-".join(c):
            return c
    return None


def paths_figure(out_dir: Path, combo: tuple[str, str, str], flights: list[tuple[int, Path]],
                 point: np.ndarray, max_launches: int = 4) -> Path:
    fig = plt.figure(figsize=(6.5, 5.5))
    ax = fig.add_subplot(projection="3d")
    for launch, path in sorted(flights)[:max_launches]:
        f = read_flight(path)
        line, = ax.plot(f["x"], f["y"], f["z"], lw=1.6, label=f"launch {launch}")
        ax.plot(f["ref_x"], f["ref_y"], f["ref_z"], "--", lw=0.9, color=line.get_color())
        ax.scatter([f["x"][0]], [f["y"][0]], [f["z"][0]], color=line.get_color(), s=12)
    yy, zz = np.meshgrid(np.linspace(point[1] - 0.7, point[1] + 0.7, 2), np.linspace(point[2] - 0.7, point[2] + 0.7, 2))
    ax.plot_surface(np.zeros_like(yy), yy, zz, alpha=0.15, color="gray")
    ax.scatter([point[0]], [point[1]], [point[2]], marker="*", s=120, color="red", label="perch point")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title(" + ".join(combo[:2]) + f" / {combo[2]}: flown (solid), planned (dashed)", fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    path = out_dir / f"paths3d-{'-'.join(combo)}.png"
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


PANELS_PER_FIGURE = 12
"""Combinations per page of ``contacts*.png`` and ``pitch*.png`` (4 columns x 3 rows)."""
COLUMNS = 4
DPI = 110
MAX_PIXELS = 2500


def _pages(items: list, per_page: int = PANELS_PER_FIGURE) -> list[list]:
    return [items[i:i + per_page] for i in range(0, len(items), per_page)] or [[]]


def _grid(count: int, panel_in: tuple[float, float]):
    cols = min(COLUMNS, max(1, count))
    rows = max(1, -(-count // cols))
    fig, axes = plt.subplots(rows, cols, figsize=(panel_in[0] * cols, panel_in[1] * rows + 0.4), squeeze=False)
    for ax in axes.flat[count:]:
        ax.set_visible(False)
    return fig, axes.flat


def _page_path(out_dir: Path, stem: str, page: int) -> Path:
    return out_dir / (f"{stem}.png" if page == 0 else f"{stem}-{page + 1}.png")


def _axis_labels(ax, x: str, y: str) -> None:
    ax.tick_params(labelsize=7)
    ax.set_xlabel(x, fontsize=7)
    ax.set_ylabel(y, fontsize=7)


def _save_page(fig, out_dir: Path, stem: str, page: int) -> Path:
    fig.tight_layout()
    path = _page_path(out_dir, stem, page)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def _label(combo: tuple[str, str, str]) -> str:
    return " + ".join(combo[:2]) + f" / {combo[2]}"


def contacts_figure(out_dir: Path, rows: list[dict], criterion_cm: float = 5.0) -> list[Path]:
    """Contact panels (see the module docstring); returns the page paths."""
    from perchbench.reports.tables import percent_interval, wilson_interval
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["planner"], r["tracker"], r["scenario"]), []).append(r)
    for old in list(out_dir.glob("contacts-*.png")):
        old.unlink()
    paths = []
    theta = np.linspace(0, 2 * np.pi, 200)
    for page, combos in enumerate(_pages(list(groups))):
        fig, axes = _grid(len(combos), (3.0, 3.0))
        for ax, combo in zip(axes, combos):
            g = groups[combo]
            contact = [r for r in g if r.get("contact_y_cm", "") not in ("", None)]
            perched = [r for r in g if str(r["success"]) == "True"]
            y = np.array([float(r["contact_y_cm"]) for r in contact])
            z = np.array([float(r["contact_z_cm"]) for r in contact])
            ok = np.array([str(r["success"]) == "True" for r in contact], dtype=bool)
            # zoom on the perched flights (they lie inside the success circle); else show the circle
            half = max(1.3 * np.max(np.abs(np.r_[y[ok], z[ok]])), 0.5) if ok.any() else 1.2 * criterion_cm
            ax.scatter(y[ok], z[ok], s=10, alpha=0.7, color="tab:blue", label="perched", zorder=3)
            out = ~ok
            if out.any():
                ax.scatter(np.clip(y[out], -half, half), np.clip(z[out], -half, half), s=16, marker="x",
                           color="tab:red", label="contact, failed (outside: at the edge)")
            ax.plot(criterion_cm * np.cos(theta), criterion_cm * np.sin(theta), color="gray", lw=0.8, ls="--")
            ax.plot([0], [0], "r*", ms=9, zorder=1, alpha=0.6)
            ax.set_xlim(-half, half)
            ax.set_ylim(-half, half)
            ax.set_aspect("equal")
            lo, hi = wilson_interval(len(perched), len(g))
            no_contact = len(g) - len(contact)
            ax.set_title(f"{_label(combo)}\nn = {len(g)}, perched {len(perched)} {percent_interval(lo, hi)}"
                         + (f", {no_contact} no contact" if no_contact else ""), fontsize=7.5)
            _axis_labels(ax, "y - y* (cm)", "z - z* (cm)")
        fig.suptitle(f"Contact points on the wall (dashed: success circle, {criterion_cm:g} cm)", fontsize=9)
        paths.append(_save_page(fig, out_dir, "contacts", page))
    return paths


def pitch_figure(out_dir: Path, grouped: dict[tuple, list[tuple[int, Path]]]) -> list[Path]:
    """Pitch panels (see the module docstring); returns the page paths."""
    for old in list(out_dir.glob("pitch-*.png")):
        old.unlink()
    paths = []
    for page, combos in enumerate(_pages(list(grouped))):
        fig, axes = _grid(len(combos), (3.4, 2.4))
        for ax, combo in zip(axes, combos):
            for launch, path in sorted(grouped[combo]):
                f = read_flight(path)
                r = from_quaternion(np.stack([f["qw"], f["qx"], f["qy"], f["qz"]], -1))
                pitch = np.degrees(np.unwrap(np.radians(pitch_deg(r))))
                ax.plot(f["t"] - f["t"][-1], pitch, lw=1.0, label=f"launch {launch}")
            ax.axhline(90, color="gray", ls="--", lw=0.7)
            ax.set_title(_label(combo), fontsize=8)
            _axis_labels(ax, "time to the end of the flight (s)", "pitch (deg)")
            ax.legend(fontsize=6, loc="upper left")
        paths.append(_save_page(fig, out_dir, "pitch", page))
    return paths


def make_figures(out_dir: Path, rows: list[dict], point: np.ndarray, criterion_cm: float = 5.0) -> list[Path]:
    """Every figure of the report; returns their paths. ``criterion_cm``: the contact-error criterion
    (the success circle)."""
    combos = list(dict.fromkeys((r["planner"], r["tracker"], r["scenario"]) for r in rows))
    grouped = {}
    for label, flights in _flights(out_dir).items():
        combo = _split_label(label, combos)
        if combo is not None:
            grouped[combo] = flights
    paths = [paths_figure(out_dir, c, f, point) for c, f in grouped.items()]
    paths += contacts_figure(out_dir, rows, criterion_cm)
    if grouped:
        paths += pitch_figure(out_dir, {c: sorted(f)[:4] for c, f in grouped.items()})
    return paths
