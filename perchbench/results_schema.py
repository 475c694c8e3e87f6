"""What a results folder's files must hold, and the readers that check it: every row of ``results.csv``
(types, ranges, known names, a complete last line) and the shape of ``config.json``.

A file that breaks the schema is refused with :class:`ResultsFileError` (a one-line input error naming
the file, the line and the column), never silently dropped or kept: ``--resume`` and ``report`` read
through here, so neither computes on, nor reports, a torn or edited row.

Rows are returned as dicts of strings exactly as stored (``""`` = no value), so that a resumed file is
rewritten byte for byte.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from perchbench.errors import UserInputError
from perchbench.metrics import REASONS, TRACKER_COLUMNS
from perchbench.tomlio import read_utf8

RESULT_COLUMNS = (
    "planner", "tracker", "scenario", "seed", "launch", "success", "reason", "detail", "plan_time_ms",
    "plan_cpu_ms", "retime_ms", "feasible", "time_to_contact_s", "contact_y_cm", "contact_z_cm", "contact_error_cm", "pitch_deg",
    "attitude_error_deg", "normal_speed_mps", "tangential_speed_mps", "body_rate_radps", "tracking_rms_cm",
    "x0", "y0", "z0", "vx0", "vy0", "vz0", "plan_duration_s",
    "replans", "replan_ms_median", "replan_ms_max", "replan_overruns", "replan_failures",
    "surface", "incline_deg", "contact_u_cm", "contact_v_cm",
    "rel_normal_speed_mps", "rel_tangential_speed_mps", "surface_speed_mps",
    "mpc_ms_median", "mpc_ms_max", "mpc_overruns",
)
REPLAN_COLUMNS = ("replans", "replan_ms_median", "replan_ms_max", "replan_overruns", "replan_failures")
SURFACE_COLUMNS = ("surface", "incline_deg", "contact_u_cm", "contact_v_cm")
MOTION_COLUMNS = ("rel_normal_speed_mps", "rel_tangential_speed_mps", "surface_speed_mps")
LATER_COLUMNS = ("retime_ms", "plan_cpu_ms") + REPLAN_COLUMNS + SURFACE_COLUMNS + MOTION_COLUMNS + TRACKER_COLUMNS
"""Columns a file written by an earlier perchbench may lack (they read as empty)."""

NAME_COLUMNS = ("planner", "tracker", "scenario")
REQUIRED_NUMBERS = ("plan_time_ms", "x0", "y0", "z0", "vx0", "vy0", "vz0")
NON_NEGATIVE_NUMBERS = ("plan_time_ms", "plan_cpu_ms", "retime_ms", "time_to_contact_s", "contact_error_cm", "attitude_error_deg",
                        "tangential_speed_mps", "body_rate_radps", "tracking_rms_cm", "plan_duration_s",
                        "rel_tangential_speed_mps", "surface_speed_mps") + REPLAN_COLUMNS + TRACKER_COLUMNS
OPTIONAL_NUMBERS = tuple(c for c in RESULT_COLUMNS if c not in NAME_COLUMNS + REQUIRED_NUMBERS
                         + ("seed", "launch", "success", "reason", "detail", "feasible", "surface"))
LAUNCH_COLUMNS = ("x0", "y0", "z0", "vx0", "vy0", "vz0")


class ResultsFileError(UserInputError):
    """A results folder file that breaks the schema (one line: file, line, column, what is allowed)."""


@dataclass(frozen=True)
class RowExpectations:
    """What the rows of one run must agree with (``--resume``); empty fields are not checked.

    Attributes:
        planners, trackers, scenarios: the names of the run.
        seed: the run's seed; n: launches are ``0 .. n-1``.
        launch_states: per launch index, (x0, y0, z0, vx0, vy0, vz0) of the run's launch set: a row whose
            launch columns differ is not a row of this run.
        point_launch_states: the same per scenario name, for the sweep points whose launches differ (a
            surface of their own).
    """

    planners: frozenset[str] = frozenset()
    trackers: frozenset[str] = frozenset()
    scenarios: frozenset[str] = frozenset()
    seed: int | None = None
    n: int | None = None
    launch_states: dict[int, tuple[float, ...]] = field(default_factory=dict)
    point_launch_states: dict[str, dict[int, tuple[float, ...]]] = field(default_factory=dict)


def read_results(path: Path, expect: RowExpectations | None = None) -> list[dict]:
    """Every row of ``path`` as a dict of strings, checked against the schema (and ``expect``).

    Raises :class:`ResultsFileError` on: a file that is not UTF-8 text or holds NUL bytes; a header
    that is not :data:`RESULT_COLUMNS`; a row of the wrong length, with a bad number, name, boolean or
    reason, or a success flag that disagrees with its reason; a last line without its line end (a torn
    write); two rows for one (planner, tracker, scenario, launch); and rows that disagree with ``expect``.
    """
    path = Path(path)
    text = read_utf8(path, error=ResultsFileError)
    if "\x00" in text:
        raise ResultsFileError(f"{path} line {text[:text.index(chr(0))].count(chr(10)) + 1}: binary data (NUL bytes); "
                               "not a perchbench results.csv")
    if not text:
        raise ResultsFileError(f"{path} is empty: no header line")
    if not text.endswith("\n"):
        raise ResultsFileError(f"{path} line {text.count(chr(10)) + 1}: incomplete last line (no line end; the file "
                               "was cut); delete that line to keep the rest")
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header = next(reader)
        columns = _check_header(path, header)
        rows, seen = [], {}
        for cells in reader:
            line = reader.line_num
            if not cells:
                raise ResultsFileError(f"{path} line {line}: empty line")
            if len(cells) != len(columns):
                raise ResultsFileError(f"{path} line {line}: {len(cells)} cells, the header has {len(columns)}")
            row = {c: "" for c in RESULT_COLUMNS}
            row.update(zip(columns, cells))
            _check_row(path, line, row, expect)
            key = (row["planner"], row["tracker"], row["scenario"], int(row["launch"]))
            if key in seen:
                raise ResultsFileError(f"{path} line {line}: a second row for {'/'.join(map(str, key))} "
                                       f"(the first is on line {seen[key]})")
            seen[key] = line
            rows.append(row)
    except csv.Error as err:
        raise ResultsFileError(f"{path} line {reader.line_num}: not CSV ({err})") from None
    return rows


def _check_header(path: Path, header: list[str]) -> list[str]:
    in_order = [c for c in RESULT_COLUMNS if c in header] == header
    if not in_order or not set(RESULT_COLUMNS) - set(header) <= set(LATER_COLUMNS):
        missing = [c for c in RESULT_COLUMNS if c not in header]
        extra = [c for c in header if c not in RESULT_COLUMNS]
        what = (f"missing {', '.join(missing[:5])}" if missing else "") + (
            f"{'; ' if missing else ''}unknown {', '.join(repr(c)[:30] for c in extra[:5])}" if extra else "")
        raise ResultsFileError(f"{path} line 1: not the results.csv header ({what or 'columns out of order'}); "
                               f"expected {','.join(RESULT_COLUMNS[:4])},...")
    return header


def _bad(path: Path, line: int, column: str, value: str, allowed: str) -> ResultsFileError:
    return ResultsFileError(f"{path} line {line}: column '{column}' is {value!r:.40}; allowed: {allowed} "
                            "(fix or delete that line)")


def _number(text: str) -> float | None:
    try:
        value = float(text)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


SEED_MAX = 10 ** 18 - 1
"""The largest seed (and launch index) a results file holds: whole numbers of at most 18 digits, read as
int64. Runs refuse larger seeds before any work."""


def _whole(text: str) -> int | None:
    return int(text) if text.isascii() and text.isdigit() and len(text) <= len(str(SEED_MAX)) else None


def _check_row(path: Path, line: int, row: dict, expect: RowExpectations | None) -> None:
    for c in NAME_COLUMNS:
        if not row[c] or row[c] != row[c].strip():
            raise _bad(path, line, c, row[c], "a non-empty name")
    for c in ("seed", "launch"):
        if _whole(row[c]) is None:
            raise _bad(path, line, c, row[c], "a whole number >= 0")
    if row["success"] not in ("True", "False"):
        raise _bad(path, line, "success", row["success"], "True or False")
    if row["reason"] not in REASONS:
        raise _bad(path, line, "reason", row["reason"], ", ".join(REASONS))
    if (row["success"] == "True") != (row["reason"] == "perched"):
        raise _bad(path, line, "success", row["success"], f"{row['reason'] == 'perched'} with reason '{row['reason']}'")
    if row["feasible"] not in ("", "True", "False"):
        raise _bad(path, line, "feasible", row["feasible"], "True, False or empty")
    for c in REQUIRED_NUMBERS + OPTIONAL_NUMBERS:
        text = row[c]
        if text == "" and c in OPTIONAL_NUMBERS:
            continue
        value = _number(text)
        if value is None:
            raise _bad(path, line, c, text, "a finite number" + ("" if c in REQUIRED_NUMBERS else " or empty"))
        if c in NON_NEGATIVE_NUMBERS and value < 0:
            raise _bad(path, line, c, text, "a number >= 0")
    contact = row["time_to_contact_s"] != ""
    if contact != (row["reason"] in ("perched", "missed", "bad_attitude", "too_fast")):
        raise _bad(path, line, "time_to_contact_s", row["time_to_contact_s"],
                   f"{'a time' if not contact else 'empty'} with reason '{row['reason']}'")
    if expect is not None:
        _check_expected(path, line, row, expect)


def _check_expected(path: Path, line: int, row: dict, expect: RowExpectations) -> None:
    for c, names in zip(NAME_COLUMNS, (expect.planners, expect.trackers, expect.scenarios)):
        if names and row[c] not in names:
            raise _bad(path, line, c, row[c], f"a {c} of this run ({', '.join(sorted(names))[:200]})")
    if expect.seed is not None and int(row["seed"]) != expect.seed:
        raise _bad(path, line, "seed", row["seed"], f"{expect.seed}, the seed of this run")
    launch = int(row["launch"])
    if expect.n is not None and launch >= expect.n:
        raise _bad(path, line, "launch", row["launch"], f"0 .. {expect.n - 1}, the launches of this run")
    state = expect.point_launch_states.get(row["scenario"], expect.launch_states).get(launch)
    if state is not None:
        for c, want in zip(LAUNCH_COLUMNS, state):
            if not math.isclose(float(row[c]), want, rel_tol=1e-8, abs_tol=1e-9):
                raise _bad(path, line, c, row[c], f"{want:.9g}, launch {launch} of this run's launch set")


def to_frame(rows: list[dict]):
    """Rows of :func:`read_results` as a ``pandas.DataFrame`` with typed columns: names as strings,
    ``seed``/``launch`` int64, ``success`` bool, ``feasible`` pandas ``boolean`` (missing: ``<NA>``),
    every other number float64 (missing: NaN). Columns in :data:`RESULT_COLUMNS` order."""
    import pandas as pd

    frame = pd.DataFrame(rows, columns=list(RESULT_COLUMNS))
    for c in ("seed", "launch"):
        frame[c] = frame[c].astype("int64")
    frame["success"] = frame["success"] == "True"
    frame["surface"] = frame["surface"].fillna("wall")  # a file older than surfaces flew the wall
    frame["incline_deg"] = frame["incline_deg"].replace("", None).fillna(90.0)
    frame["feasible"] = frame["feasible"].map({"True": True, "False": False, "": None}).astype("boolean")
    for c in REQUIRED_NUMBERS + OPTIONAL_NUMBERS:
        frame[c] = pd.to_numeric(frame[c].replace("", None), errors="raise").astype("float64")
    return frame


def load(out_dir: str | Path):
    """``out_dir/results.csv`` as a typed ``pandas.DataFrame`` (:func:`to_frame`), checked row by row
    (:func:`read_results`: a torn or edited file raises :class:`ResultsFileError`)."""
    return to_frame(read_results(Path(out_dir) / "results.csv"))


# ----------------------------------------------------------------------------------- config.json
def read_config(path: Path, *, required: bool = True) -> dict:
    """``config.json`` as a dict, its report fields type-checked (:data:`CONFIG_SHAPE`); ``{}`` when it is
    absent and not ``required``. Raises :class:`ResultsFileError` on a file that is not UTF-8 JSON, not
    an object, or has a field of the wrong type."""
    path = Path(path)
    if not path.is_file():
        if required:
            raise ResultsFileError(f"{path} not found")
        return {}
    text = read_utf8(path, error=ResultsFileError)
    try:
        data = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as err:
        raise ResultsFileError(f"{path} is not valid JSON ({str(err)[:80]}); it may have been cut") from None
    if not isinstance(data, dict):
        raise ResultsFileError(f"{path} must hold a JSON object, got {type(data).__name__}")
    check_shape(data, CONFIG_SHAPE, str(path))
    return data


NUMBER = (int, float)
CONFIG_SHAPE: dict[str, Any] = {
    "command": str, "n": int, "seed": int, "workers": int,
    "launch_set": {"name": str, "target": {"point": [NUMBER], "floor_z": NUMBER}},
    "vehicle": {"name": str},
    "criteria": {"contact_error_max_cm": NUMBER, "pitch_error_max_deg": NUMBER, "normal_speed_max_mps": NUMBER},
    "surface": {"name": str, "incline_deg": NUMBER, "heading_deg": NUMBER},
    "planners": {"*": {"build_time_ms": (int, float, type(None))}},
    "retime": {"method": str, "config": (dict, type(None))},
    "sweep": {"base_scenario": str, "params": [{"name": str, "values": [NUMBER], "label": str}],
              "points": [{"scenario": str, "values": {"*": NUMBER}}]},
    "spec": dict,
    "timing": {"workers": int, "threads_per_worker": int, "cpu_model": str, "cpu_count": (int, type(None)),
               "load_average_1min": (int, float, type(None)), "load_average_1min_end": (int, float, type(None))},
}
"""The fields ``report`` and ``--resume`` read, with their types (a dict: a nested object whose ``"*"``
key applies to every member; a one-element list: a list of that). Absent fields are allowed."""


def check_shape(value: Any, shape: Any, where: str) -> None:
    """Raise :class:`ResultsFileError` where ``value`` does not have ``shape`` (see :data:`CONFIG_SHAPE`)."""
    if isinstance(shape, dict):
        if not isinstance(value, dict):
            raise ResultsFileError(f"{where} must be an object, got {type(value).__name__}")
        for key, sub in shape.items():
            members = value.items() if key == "*" else ([(key, value[key])] if key in value else [])
            for name, item in members:
                check_shape(item, sub, f"{where}: {name}")
    elif isinstance(shape, list):
        if not isinstance(value, list):
            raise ResultsFileError(f"{where} must be a list, got {type(value).__name__}")
        for i, item in enumerate(value):
            check_shape(item, shape[0], f"{where}[{i}]")
    else:
        kinds = shape if isinstance(shape, tuple) else (shape,)
        ok = isinstance(value, kinds) and not (isinstance(value, bool) and bool not in kinds)
        if ok and isinstance(value, float) and not math.isfinite(value):
            ok = False
        if not ok:
            names = "/".join(k.__name__ for k in kinds).replace("NoneType", "null")
            raise ResultsFileError(f"{where} must be {names}, got {json.dumps(value)[:40]}")
