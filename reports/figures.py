"""Report figures (matplotlib, PNG, no display needed).

* ``paths3d-<planner>-<tracker>-<scenario>.png``: 3-D paths of the traced launches with the wall and the
  perch point (as the paper's Fig. 4), flown path solid and plan dashed;
* ``contacts.png``: contact points of every flight on the wall plane (y, z in cm), one marker style per
  planner x tracker x scenario;
* ``pitch.png``: pitch over time of the traced launches, one panel per planner x tracker x scenario.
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


def contacts_figure(out_dir: Path, rows: list[dict]) -> Path:
    fig, ax = plt.subplots(figsize=(5.5, 5.0))
    groups: dict = {}
    for r in rows:
        if r.get("contact_y_cm", "") not in ("", None):
            groups.setdefault((r["planner"], r["tracker"], r["scenario"]), []).append(r)
    markers = "o^sDvP*X"
    for i, (combo, g) in enumerate(groups.items()):
        y = [float(r["contact_y_cm"]) for r in g]
        z = [float(r["contact_z_cm"]) for r in g]
        ax.scatter(y, z, s=14, marker=markers[i % len(markers)], alpha=0.7, label=" + ".join(combo[:2]) + f" / {combo[2]}")
    ax.axhline(0, color="gray", lw=0.5)
    ax.axvline(0, color="gray", lw=0.5)
    ax.plot([0], [0], "r*", ms=12)
    ax.set_xlabel("contact y - y* (cm)")
    ax.set_ylabel("contact z - z* (cm)")
    ax.set_title("Contact points on the wall", fontsize=10)
    ax.set_aspect("equal", adjustable="datalim")
    if groups:
        ax.legend(fontsize=7)
    path = out_dir / "contacts.png"
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def pitch_figure(out_dir: Path, grouped: dict[tuple, list[tuple[int, Path]]]) -> Path:
    n = max(1, len(grouped))
    fig, axes = plt.subplots(n, 1, figsize=(6.5, 2.2 * n + 0.6), squeeze=False, sharex=True)
    for ax, (combo, flights) in zip(axes[:, 0], grouped.items()):
        for launch, path in sorted(flights):
            f = read_flight(path)
            r = from_quaternion(np.stack([f["qw"], f["qx"], f["qy"], f["qz"]], -1))
            ax.plot(f["t"], pitch_deg(r), lw=1.0, label=f"launch {launch}")
        ax.axhline(90, color="gray", ls="--", lw=0.7)
        ax.set_ylabel("pitch (deg)")
        ax.set_title(" + ".join(combo[:2]) + f" / {combo[2]}", fontsize=9)
    axes[-1, 0].set_xlabel("t (s)")
    path = out_dir / "pitch.png"
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def make_figures(out_dir: Path, rows: list[dict], point: np.ndarray) -> list[Path]:
    """Every figure of the report; returns their paths."""
    combos = list(dict.fromkeys((r["planner"], r["tracker"], r["scenario"]) for r in rows))
    grouped = {}
    for label, flights in _flights(out_dir).items():
        combo = _split_label(label, combos)
        if combo is not None:
            grouped[combo] = flights
    paths = [paths_figure(out_dir, c, f, point) for c, f in grouped.items()]
    paths.append(contacts_figure(out_dir, rows))
    if grouped:
        paths.append(pitch_figure(out_dir, {c: sorted(f)[:4] for c, f in grouped.items()}))
    return paths
