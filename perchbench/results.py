"""The results folder: ``results.csv`` (one row per launch x planner x tracker x scenario),
``config.json`` and ``flights/*.csv``. Rows are appended as each batch finishes, so a run that stops
early keeps everything it computed.
"""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path

import numpy as np

from perchbench.rotations import to_quaternion
from perchbench.simulation import FlightLog

RESULT_COLUMNS = (
    "planner", "tracker", "scenario", "seed", "launch", "success", "reason", "detail", "plan_time_ms",
    "retime_ms", "feasible", "time_to_contact_s", "contact_y_cm", "contact_z_cm", "contact_error_cm", "pitch_deg",
    "attitude_error_deg", "normal_speed_mps", "tangential_speed_mps", "body_rate_radps", "tracking_rms_cm",
    "x0", "y0", "z0", "vx0", "vy0", "vz0", "plan_duration_s",
)
TIMING_COLUMNS = ("plan_time_ms", "retime_ms")
FLIGHT_COLUMNS = ("t", "x", "y", "z", "vx", "vy", "vz", "qw", "qx", "qy", "qz", "wx", "wy", "wz",
                  "T1", "T2", "T3", "T4", "ref_x", "ref_y", "ref_z")


def _format(value) -> str:
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return "True" if value else "False"
    if isinstance(value, (float, np.floating)):
        return "" if math.isnan(value) else f"{float(value):.9g}"
    return str(value)


class ResultsWriter:
    """Appends rows to ``results.csv`` as they come (the file is complete after every append), and
    finally rewrites it in a canonical row order.

    Args:
        path: the CSV; created with the header (and ``rows``, already-known rows, e.g. on resume).
    """

    def __init__(self, path: Path, rows: list[dict] | None = None):
        self.path = Path(path)
        self._cells: dict[tuple, list[str]] = {}
        with self.path.open("w", newline="", encoding="utf-8") as fh:
            csv.writer(fh).writerow(RESULT_COLUMNS)
        if rows:
            self.append(rows)

    @staticmethod
    def key(row: dict) -> tuple:
        return (str(row["planner"]), str(row["tracker"]), str(row["scenario"]), int(row["launch"]))

    def append(self, rows: list[dict]) -> None:
        cells = [[_format(row.get(c)) for c in RESULT_COLUMNS] for row in rows]
        with self.path.open("a", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            for row, line in zip(rows, cells):
                w.writerow(line)
                self._cells[self.key(row)] = line
            fh.flush()
            os.fsync(fh.fileno())

    def rewrite_sorted(self, order: list[tuple]) -> None:
        """Rewrite the file with rows in ``order`` (keys (planner, tracker, scenario, launch)), then any
        others; atomically (a temporary file renamed over the old one)."""
        rank = {k: i for i, k in enumerate(order)}
        keys = sorted(self._cells, key=lambda k: (rank.get(k, len(rank)), k))
        tmp = self.path.with_suffix(".csv.tmp")
        with tmp.open("w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(RESULT_COLUMNS)
            for k in keys:
                w.writerow(self._cells[k])
        os.replace(tmp, self.path)


def read_results(path: Path) -> list[dict]:
    """Rows of a ``results.csv`` as dicts of strings (empty string = no value)."""
    with Path(path).open(newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def write_json(path: Path, data: dict) -> None:
    Path(path).write_text(json.dumps(data, indent=2, default=_json_default) + "\n", encoding="utf-8")


def _json_default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj)}")


def flight_filename(planner: str, tracker: str, scenario: str, launch: int) -> str:
    return f"{planner}-{tracker}-{scenario}-{launch}.csv"


def write_flight(path: Path, log: FlightLog) -> None:
    """Plant state at every plant step (columns ``FLIGHT_COLUMNS``): thrusts applied over the next
    step (N), body rates in the body frame (rad/s), quaternion (w, x, y, z), reference position (m)."""
    s = log.state
    quat = to_quaternion(s[:, 6:15].reshape(-1, 3, 3))
    data = np.hstack([log.t_s[:, None], s[:, 0:6], quat, s[:, 15:18], log.thrust_n, log.ref_position_m])
    with Path(path).open("w", encoding="utf-8") as fh:
        fh.write(",".join(FLIGHT_COLUMNS) + "\n")
        np.savetxt(fh, data, delimiter=",", fmt="%.9g")


def read_flight(path: Path) -> dict[str, np.ndarray]:
    """Columns of a flight CSV as arrays."""
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    with Path(path).open(encoding="utf-8") as fh:
        header = fh.readline().strip().split(",")
    return {name: data[:, i] for i, name in enumerate(header)}
