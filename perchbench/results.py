"""The results folder: ``results.csv`` (one row per launch x planner x tracker x scenario),
``config.json`` and ``flights/*.csv``.

Every file is written whole to a temporary file in the same folder, flushed to disk and renamed over
the old one (:func:`write_atomic`), so a reader, a kill or a full disk only ever meets the old file or
the new one, never a torn one. ``results.csv`` is re-committed this way as each batch finishes, so a run
that stops early keeps every row it computed. The readers that check the files are in
:mod:`perchbench.results_schema`.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path

import numpy as np

from perchbench.errors import UserInputError
from perchbench.results_schema import RESULT_COLUMNS, read_results  # noqa: F401  (the results-folder API)
from perchbench.rotations import to_quaternion
from perchbench.simulation import FlightLog

TIMING_COLUMNS = ("plan_time_ms", "plan_cpu_ms", "retime_ms", "replan_ms_median", "replan_ms_max", "replan_overruns",
                  "mpc_ms_median", "mpc_ms_max", "mpc_overruns")
"""The columns measured by the clock (the overruns too: replans or MPC solves slower than their period): they differ
between runs; every other column is the same for the same seed and inputs."""
FLIGHT_COLUMNS = ("t", "x", "y", "z", "vx", "vy", "vz", "qw", "qx", "qy", "qz", "wx", "wy", "wz",
                  "T1", "T2", "T3", "T4", "ref_x", "ref_y", "ref_z", "cmd1", "cmd2", "cmd3", "cmd4", "plan")


def _format(value) -> str:
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return "True" if value else "False"
    if isinstance(value, (float, np.floating)):
        return "" if math.isnan(value) else f"{float(value):.9g}"
    return str(value)


def write_atomic(path: Path, text: str) -> None:
    """Replace ``path`` by a file holding ``text``: written to ``.NAME.tmp`` beside it, flushed and synced,
    then renamed (``os.replace``, atomic on POSIX). On any error the old file is untouched and the
    temporary one removed; the error propagates."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with tmp.open("w", encoding="utf-8", newline="") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            tmp.unlink()
        except OSError:
            pass
        raise
    try:  # the rename itself reaches the disk with the folder's entry
        fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError:
        pass


def check_output_folder(out: Path, force: bool) -> None:
    """Refuse a results folder that cannot be used, before anything is created: a file, an existing
    non-empty folder (without ``force``), a name too long for the file system, or a place where no
    folder can be made."""
    out = Path(out)
    for part in out.parts:
        if len(os.fsencode(part)) > 255:
            raise UserInputError(f"--out: the name {part[:40]!r}... is longer than 255 bytes")
    if len(os.fsencode(str(out.absolute()))) > 3800:
        raise UserInputError("--out: the path is too long")
    if out.exists() and not out.is_dir():
        raise UserInputError(f"--out {out} is a file; allowed: a new folder, an empty one, or an existing one with --force")
    if out.is_dir():
        if any(out.iterdir()) and not force:
            raise UserInputError(f"output folder {out} exists; pass --force to overwrite it or choose another --out")
        parent = out
    else:
        parent = out.absolute().parent
        while not parent.exists():
            parent = parent.parent
        if not parent.is_dir():
            raise UserInputError(f"--out {out}: {parent} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise UserInputError(f"--out {out}: no permission to write in {parent}")


def _csv_line(cells: list[str]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(cells)
    return buf.getvalue()


class ResultsWriter:
    """Keeps the rows of ``results.csv`` and commits the whole file atomically (:func:`write_atomic`)
    after every :meth:`append`; :meth:`rewrite_sorted` commits it in the canonical row order.

    Args:
        path: the CSV; committed at once with the header and ``rows`` (already-known rows, e.g. on resume,
            as read by :func:`perchbench.results_schema.read_results`).
    """

    def __init__(self, path: Path, rows: list[dict] | None = None):
        self.path = Path(path)
        self._lines: dict[tuple, str] = {}
        self._header = _csv_line(list(RESULT_COLUMNS))
        self.append(rows or [])

    @staticmethod
    def key(row: dict) -> tuple:
        return (str(row["planner"]), str(row["tracker"]), str(row["scenario"]), int(row["launch"]))

    def __len__(self) -> int:
        return len(self._lines)

    def append(self, rows: list[dict]) -> None:
        """Add (or replace, by key) ``rows`` and commit the file; on an error the file on disk keeps the
        rows of the previous commit, and so does this writer."""
        before = dict(self._lines)
        for row in rows:
            self._lines[self.key(row)] = _csv_line([_format(row.get(c)) for c in RESULT_COLUMNS])
        try:
            self._commit(list(self._lines))
        except BaseException:
            self._lines = before
            raise

    def rewrite_sorted(self, order: list[tuple]) -> None:
        """Commit the file with rows in ``order`` (keys (planner, tracker, scenario, launch)), then any others."""
        rank = {k: i for i, k in enumerate(order)}
        self._commit(sorted(self._lines, key=lambda k: (rank.get(k, len(rank)), k)))

    def _commit(self, keys: list[tuple]) -> None:
        write_atomic(self.path, self._header + "".join(self._lines[k] for k in keys))


def write_json(path: Path, data: dict) -> None:
    """``data`` as indented JSON, written atomically."""
    write_atomic(path, json.dumps(data, indent=2, default=json_default, allow_nan=False) + "\n")


def json_default(obj):
    """JSON for the numpy values and paths of a config dict."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj)}")


def flight_filename(planner: str, tracker: str, scenario: str, launch: int) -> str:
    return f"{planner}-{tracker}-{scenario}-{launch}.csv"


def flight_table(log: FlightLog) -> np.ndarray:
    """(K, len(FLIGHT_COLUMNS)) array of a flight log: position (m), velocity (m/s), quaternion
    (w, x, y, z), body rates in the body frame (rad/s), ``T1..T4`` the thrusts the motors produce at
    ``t`` (N; the motor state, which lags the command on a plant with motor lag), reference position
    (m), ``cmd1..cmd4`` the thrusts commanded to the motors over the step that starts at ``t`` (N,
    after the actuation delay, clipping and the thrust error), and ``plan``, the plan in effect (0: the
    launch plan, j: the j-th replan that took over; it changes on the row where a plan takes over)."""
    s = log.state
    quat = to_quaternion(s[:, 6:15].reshape(-1, 3, 3))
    produced = log.thrust_n if log.produced_thrust_n is None else log.produced_thrust_n
    plan = np.zeros(len(log.t_s)) if log.plan is None else log.plan
    return np.hstack([log.t_s[:, None], s[:, 0:6], quat, s[:, 15:18], produced, log.ref_position_m, log.thrust_n,
                      plan[:, None]])


def write_flight(path: Path, log: FlightLog) -> None:
    """:func:`flight_table` as CSV with 17 significant digits, so that every float64 reads back exactly."""
    buf = io.StringIO()
    buf.write(",".join(FLIGHT_COLUMNS) + "\n")
    np.savetxt(buf, flight_table(log), delimiter=",", fmt="%.17g")
    write_atomic(path, buf.getvalue())


def read_flight(path: Path) -> dict[str, np.ndarray]:
    """Columns of a flight CSV as arrays."""
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    with Path(path).open(encoding="utf-8") as fh:
        header = fh.readline().strip().split(",")
    return {name: data[:, i] for i, name in enumerate(header)}
