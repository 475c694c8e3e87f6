"""``perchbench animate``: a GIF of one traced flight: the vehicle (body axes and rotor discs) flying to
the wall along its plan, from a results folder's flight CSV alone (matplotlib + Pillow, no display).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.animation import FuncAnimation, PillowWriter  # noqa: E402

from perchbench.errors import UserInputError  # noqa: E402
from perchbench.results import read_flight  # noqa: E402
from perchbench.problem.surface import WALL, Surface
from perchbench.rotations import from_quaternion  # noqa: E402

ARM_M = 0.17
"""Drawn arm length (m): the ``default`` vehicle's; the drawing is a symbol, not to scale for other vehicles."""


def find_flight(out_dir: Path, launch: int, planner: str | None = None, tracker: str | None = None,
                scenario: str | None = None) -> Path:
    """The flight CSV of ``launch`` in ``out_dir/flights`` matching the given names (the first in name
    order when several match); a one-line error lists what there is otherwise."""
    flights = sorted((Path(out_dir) / "flights").glob(f"*-{launch}.csv"))
    wanted = [f for f in flights if all(part is None or f"-{part}-" in f"-{f.stem}-" for part in (planner, tracker, scenario))]
    if not wanted:
        have = sorted({f.stem.rsplit("-", 1)[0] for f in (Path(out_dir) / "flights").glob("*.csv")})
        raise UserInputError(f"no traced flight of launch {launch} in {out_dir}/flights matching "
                             f"{planner or '*'} / {tracker or '*'} / {scenario or '*'}; traced: "
                             f"{', '.join(have[:8]) or 'none'} (launches 0-3, or all with --save-flights)")
    return wanted[0]


def animate(flight_csv: Path, out_gif: Path, fps: int = 20, max_frames: int = 90, point=(0.0, 0.0, 0.0),
            surface: Surface = WALL, seed: int = 0, launch: int = 0) -> Path:
    """Write ``out_gif``: the flight of ``flight_csv`` in real time where it has at most ``max_frames``
    frames at ``fps``, faster otherwise, with the perch ``surface`` through ``point`` (its plate, or a
    square of the view's size); a moving surface is drawn where it is at each frame (its motion that
    ``launch`` of a run of ``seed`` flew); returns the path."""
    f = read_flight(flight_csv)
    t = f["t"]
    frames = np.unique(np.linspace(0, len(t) - 1, min(max_frames, max(2, int(t[-1] * fps) + 1))).astype(int))
    pos = np.stack([f["x"], f["y"], f["z"]], axis=1)
    ref = np.stack([f["ref_x"], f["ref_y"], f["ref_z"]], axis=1)
    point = np.asarray(point, dtype=float)
    track = None
    if surface.moves:
        from perchbench.problem.surface_track import SurfaceTrack

        track = SurfaceTrack.of_launches(surface, point, [launch], seed)
        travelled = np.concatenate([track.one(0, float(tk)).point_m for tk in (t[0], t[-1])])
    rot = from_quaternion(np.stack([f["qw"], f["qx"], f["qy"], f["qz"]], axis=1))
    d = ARM_M / np.sqrt(2.0)
    rotors = np.array([[-d, -d, 0], [d, d, 0], [-d, d, 0], [d, -d, 0]])
    circle = 0.06 * np.stack([np.cos(np.linspace(0, 2 * np.pi, 24)), np.sin(np.linspace(0, 2 * np.pi, 24)),
                              np.zeros(24)], axis=1)

    fig = plt.figure(figsize=(5.0, 4.4))
    ax = fig.add_subplot(projection="3d")
    lo = np.minimum(pos.min(0), ref.min(0)) - 0.25
    hi = np.maximum(pos.max(0), ref.max(0)) + 0.25
    for q in ([point] if track is None else travelled):
        lo, hi = np.minimum(lo, q - 0.1), np.maximum(hi, q + 0.1)
    span = (hi - lo).max()
    centre = (hi + lo) / 2
    ax.set_xlim(centre[0] - span / 2, centre[0] + span / 2)
    ax.set_ylim(centre[1] - span / 2, centre[1] + span / 2)
    ax.set_zlim(centre[2] - span / 2, centre[2] + span / 2)
    half = np.array(surface.plate_size_m) / 2 if surface.plate_size_m is not None else np.full(2, span / 2)
    su, sv = np.meshgrid(np.linspace(-half[0], half[0], 2), np.linspace(-half[1], half[1], 2))

    def draw_surface(at: np.ndarray, frame: np.ndarray) -> list:
        plane = at + su[..., None] * frame[:, 1] + sv[..., None] * frame[:, 2]
        return [ax.plot_surface(plane[..., 0], plane[..., 1], plane[..., 2], alpha=0.2, color="gray"),
                ax.scatter([at[0]], [at[1]], [at[2]], marker="*", s=80, color="red")]

    drawn = draw_surface(point, surface.frame)
    ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], "--", lw=0.8, color="tab:gray", label="plan")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    flown, = ax.plot([], [], [], lw=1.4, color="tab:blue", label="flown")
    axes_lines = [ax.plot([], [], [], lw=2.0, color=c)[0] for c in ("tab:red", "tab:green", "tab:blue")]
    discs = [ax.plot([], [], [], lw=1.0, color="k")[0] for _ in range(4)]
    title = ax.set_title("", fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    name = Path(flight_csv).stem

    def draw(k: int):
        p, r = pos[k], rot[k]
        if track is not None:  # the surface where it is now
            pose = track.one(0, float(t[k]))
            for artist in drawn:
                artist.remove()
            drawn[:] = draw_surface(pose.point_m[0], pose.frame[0])
        flown.set_data_3d(pos[:k + 1, 0], pos[:k + 1, 1], pos[:k + 1, 2])
        for i, line in enumerate(axes_lines):  # body x, y, z (thrust) axes
            tip = p + 0.25 * r[:, i]
            line.set_data_3d([p[0], tip[0]], [p[1], tip[1]], [p[2], tip[2]])
        for rotor, disc in zip(rotors, discs):
            ring = p + (rotor + circle) @ r.T
            disc.set_data_3d(ring[:, 0], ring[:, 1], ring[:, 2])
        title.set_text(f"{name}: t = {t[k]:.2f} s")
        return [flown, *axes_lines, *discs, title]

    anim = FuncAnimation(fig, draw, frames=frames, blit=False)
    out_gif = Path(out_gif)
    anim.save(out_gif, writer=PillowWriter(fps=fps), dpi=80)
    plt.close(fig)
    return out_gif
