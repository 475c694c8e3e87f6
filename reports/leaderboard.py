"""The leaderboard: one score card per suite x planner x tracker x settings from suite runs
(:mod:`perchbench.suites`), stamped with the suite, its hash and the machine and versions that flew it.

Score card (over every flight of the suite: all its scenarios, vehicles, surfaces and seeds):

* ``perched`` and its 95 % Wilson interval;
* contact error (cm, distance of the contact from the perch point in the surface plane): median and
  p95 over the flights that reached the surface;
* attitude error (deg, thrust axis against the normal at contact): median over the same flights;
* planning time (ms, CPU of one plan): median and p95 over the launches;
* failures by reason.

Rank within a suite (the headline): success first (the rate, a gate as in lsy_drone_racing), then the
median contact error, then the median planning time. ``official`` is false for a run with another ``n``
than the suite's; ``settings`` is ``defaults`` or a hash of the planner and tracker settings changed.

:func:`results_table` renders the short ranked table (the README's) from a ``leaderboard.csv`` alone
(:func:`read_leaderboard`); ``perchbench suite table FILE`` prints it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from perchbench.errors import UserInputError
from perchbench.results_schema import load, read_config
from perchbench.suites import SUITE_FILE
from perchbench.reports.tables import wilson_interval

COLUMNS = ("rank", "suite", "hash", "official", "planner", "tracker", "settings", "flights", "perched", "success_pct",
           "success_low_pct", "success_high_pct", "contact_error_median_cm", "contact_error_p95_cm",
           "attitude_error_median_deg", "plan_ms_median", "plan_ms_p95", "failures")
"""The columns of ``leaderboard.csv`` (one row per suite x planner x tracker x settings)."""


def committed_leaderboard(folder: Path) -> Path | None:
    """``folder/leaderboard.csv`` where ``folder`` holds a leaderboard and no suite run (the committed
    results of ``docs/results/``), else None."""
    folder = Path(folder)
    path = folder / "leaderboard.csv"
    return path if path.is_file() and not (folder / SUITE_FILE).is_file() else None


def suite_rows(folder: Path) -> tuple[dict, pd.DataFrame, list[dict]]:
    """(suite.json, every result row of the suite run in ``folder``, the config.json of each of its runs)."""
    folder = Path(folder)
    path = folder / SUITE_FILE
    if not path.is_file():
        raise UserInputError(f"{folder} is not a suite run (no {SUITE_FILE}); make one with `perchbench suite run`")
    record = json.loads(path.read_text())
    frames, configs = [], []
    for run in record["runs"]:
        sub = folder / run["folder"]
        if not (sub / "results.csv").is_file():
            raise UserInputError(f"suite run {folder}: {run['folder']} has no results.csv yet; finish it with "
                                 "`perchbench suite run`")
        frames.append(load(sub).assign(run_vehicle=run["vehicle"], run_surface=run["surface"]))
        configs.append(read_config(sub / "config.json"))
    rows = pd.concat(frames, ignore_index=True)
    return record, rows.assign(suite=record["suite"], hash=record["hash"], official=record["official"],
                               settings=record["settings"]), configs


def score_cards(frames: list[pd.DataFrame]) -> pd.DataFrame:
    """The score card (module docstring) of every suite x planner x tracker x settings of the rows, ranked."""
    rows = pd.concat(frames, ignore_index=True)
    out = []
    keys = ["suite", "hash", "official", "planner", "tracker", "settings"]
    for key, g in rows.groupby(keys, sort=False):
        n = len(g)
        ok = int(g["success"].sum())
        low, high = wilson_interval(ok, n)
        contact = g["contact_error_cm"].dropna()
        attitude = g["attitude_error_deg"].dropna()
        plan = g["plan_time_ms"].dropna()
        reasons = g.loc[~g["success"], "reason"].value_counts()
        out.append({**dict(zip(keys, key)), "flights": n, "perched": ok, "success_pct": 100.0 * ok / n,
                    "success_low_pct": 100.0 * low, "success_high_pct": 100.0 * high,
                    "contact_error_median_cm": _quantile(contact, 0.5), "contact_error_p95_cm": _quantile(contact, 0.95),
                    "attitude_error_median_deg": _quantile(attitude, 0.5),
                    "plan_ms_median": _quantile(plan, 0.5), "plan_ms_p95": _quantile(plan, 0.95),
                    "failures": ", ".join(f"{r} {c}" for r, c in sorted(reasons.items())) or "-"})
    table = pd.DataFrame(out)
    table = table.sort_values(["suite", "success_pct", "contact_error_median_cm", "plan_ms_median"],
                              ascending=[True, False, True, True], na_position="last", kind="stable")
    table["rank"] = table.groupby("suite").cumcount() + 1
    return table[list(COLUMNS)].reset_index(drop=True)


def _quantile(values: pd.Series, q: float) -> float:
    return float(np.quantile(values, q)) if len(values) else float("nan")


def stamp(record: dict, configs: list[dict]) -> list[str]:
    """The header lines of a suite's table: the suite, and the versions and machine its first run recorded."""
    first = configs[0]
    versions = first.get("versions", {})
    timing = first.get("timing", {})
    loads = sorted({c.get("timing", {}).get("load_average_1min") for c in configs} - {None})
    ends = sorted({c.get("timing", {}).get("load_average_1min_end") for c in configs} - {None})
    solvers = ", ".join(f"{k} {versions[k]}" for k in ("casadi", "osqp", "daqp", "numba", "torch", "numpy", "scipy")
                        if versions.get(k))
    commit = versions.get("perchbench_commit") or "unknown"
    return [f"**{record['suite']}** (version {record['version']}, hash `{record['hash']}`"
            + ("" if record["official"] else f", **unofficial**: n = {record['n']}") + f"): {record['description']}",
            "",
            f"perchbench {versions.get('perchbench', '?')} (commit {commit}), Python {versions.get('python', '?')}; {solvers}.",
            f"Machine: {timing.get('cpu_model', '?')}, {timing.get('cpu_count', '?')} cores, {timing.get('workers', '?')} "
            f"workers, load average at the start {', '.join(f'{x:.2f}' for x in loads) or '?'}"
            + (f", at the end {', '.join(f'{x:.2f}' for x in ends)}" if ends else "")
            + f"; created {first.get('created_utc', '?')}."]


def breakdown(rows: pd.DataFrame) -> tuple[pd.DataFrame, list[str]]:
    """Perched share (%) per planner x tracker x settings (rows) and vehicle x surface x scenario (columns)
    of one suite's result rows, and what the columns name (``vehicle`` and ``surface`` only where the
    suite has several)."""
    parts = [c for c, label in (("run_vehicle", "vehicle"), ("run_surface", "surface")) if rows[c].nunique() > 1]
    cell = rows["scenario"]
    for c in reversed(parts):
        cell = rows[c] + " " + cell
    table = (rows.assign(cell=cell).groupby(["planner", "tracker", "settings", "cell"], sort=False)["success"]
             .mean().mul(100.0).unstack("cell"))
    return table[list(dict.fromkeys(cell))], [c.removeprefix("run_") for c in parts] + ["scenario"]


def markdown(table: pd.DataFrame, stamps: dict[str, list[str]], rows: pd.DataFrame | None = None) -> str:
    """The leaderboard as Markdown: per suite its stamp, its ranked score cards and (with the result
    ``rows``) the perched share per scenario and vehicle."""
    lines = ["# Leaderboard", ""]
    for suite, g in table.groupby("suite", sort=True):
        lines += [*stamps[suite], "",
                  "| rank | planner | tracker | settings | perched [95 % CI] | contact error median / p95 (cm) | "
                  "attitude error median (deg) | plan median / p95 (ms) | failures |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for r in g.itertuples():
            lines.append(f"| {r.rank} | {r.planner} | {r.tracker} | {r.settings} | {r.perched}/{r.flights} = "
                         f"{r.success_pct:.1f} % [{r.success_low_pct:.1f}, {r.success_high_pct:.1f}] | "
                         f"{_fmt(r.contact_error_median_cm)} / {_fmt(r.contact_error_p95_cm)} | "
                         f"{_fmt(r.attitude_error_median_deg)} | {_fmt(r.plan_ms_median)} / {_fmt(r.plan_ms_p95)} | "
                         f"{r.failures} |")
        lines.append("")
        if rows is not None:
            per, names = breakdown(rows[rows["suite"] == suite])
            lines += ["Perched (%) per " + " and ".join(names) + ":", "",
                      "| planner | tracker | settings | " + " | ".join(per.columns) + " |",
                      "|---|---|---|" + "---|" * len(per.columns)]
            for key, values in per.iterrows():
                lines.append("| " + " | ".join(key) + " | " + " | ".join(_fmt1(v) for v in values) + " |")
            lines.append("")
    lines.append("Ranked by success, then median contact error, then median planning time (reports/leaderboard.py).")
    return "\n".join(lines) + "\n"


def _fmt(x: float) -> str:
    return "-" if x != x else f"{x:.2f}"


def _fmt1(x: float) -> str:
    return "-" if x != x else f"{x:.1f}"


def build_leaderboard(folders: list[Path]) -> tuple[pd.DataFrame, str]:
    """(score cards, Markdown) of the suite runs in ``folders`` (one suite or several; runs of the same
    suite, e.g. the built-ins' and a plug-in's, merge into one table). Two runs of one suite with
    different hashes are refused."""
    frames, stamps, hashes = [], {}, {}
    for folder in folders:
        record, rows, configs = suite_rows(folder)
        if hashes.setdefault(record["suite"], record["hash"]) != record["hash"]:
            raise UserInputError(f"{folder}: suite {record['suite']} with hash {record['hash']}, another run has "
                                 f"{hashes[record['suite']]}: the suite changed between them")
        frames.append(rows)
        stamps.setdefault(record["suite"], stamp(record, configs))
    table = score_cards(frames)
    return table, markdown(table, stamps, pd.concat(frames, ignore_index=True))


def write_leaderboard(folders: list[Path], out: Path) -> str:
    """Write ``leaderboard.md`` and ``leaderboard.csv`` into ``out``; returns the Markdown."""
    table, text = build_leaderboard(folders)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "leaderboard.md").write_text(text)
    table.to_csv(out / "leaderboard.csv", index=False, float_format="%.6g")
    return text


RESULTS_COLUMNS = ("rank", "suite", "official", "planner", "tracker", "settings", "flights", "perched",
                   "success_pct", "success_low_pct", "success_high_pct", "contact_error_median_cm", "plan_ms_median")
"""The columns of ``leaderboard.csv`` that :func:`results_table` reads."""


def read_leaderboard(path: Path) -> pd.DataFrame:
    """A ``leaderboard.csv`` (or the folder holding one) as written by :func:`write_leaderboard`; a missing
    file, a file that is not CSV or one without the columns :func:`results_table` reads is a one-line
    :class:`~perchbench.errors.UserInputError`."""
    path = Path(path)
    if path.is_dir():
        path = path / "leaderboard.csv"
    if not path.is_file():
        raise UserInputError(f"leaderboard not found: {path} (write one with `perchbench suite report DIR --out FOLDER`)")
    try:
        table = pd.read_csv(path, dtype={"suite": str, "hash": str, "planner": str, "tracker": str, "settings": str})
    except (ValueError, pd.errors.EmptyDataError) as err:  # ParserError and UnicodeDecodeError among them
        raise UserInputError(f"{path} is not a leaderboard.csv ({' '.join(str(err).split())[:80]})") from None
    missing = [c for c in RESULTS_COLUMNS if c not in table.columns]
    if missing:
        raise UserInputError(f"{path} is not a leaderboard.csv: no column(s) {', '.join(missing)}")
    if table.empty:
        raise UserInputError(f"{path} has no rows")
    numeric = ["rank", "flights", "perched", "success_pct", "success_low_pct", "success_high_pct",
               "contact_error_median_cm", "plan_ms_median"]
    for column in numeric:
        values = pd.to_numeric(table[column], errors="coerce")
        if values[table[column].notna()].isna().any():
            raise UserInputError(f"{path}: column '{column}' holds a value that is not a number")
        table[column] = values
    if table[["rank", "flights", "perched"]].isna().any().any():
        raise UserInputError(f"{path}: rank, flights and perched must be given in every row")
    official = table["official"].astype(str)
    if not official.isin(["True", "False"]).all():
        raise UserInputError(f"{path}: column 'official' must be True or False")
    return table.assign(official=official == "True")


def results_table(table: pd.DataFrame) -> str:
    """The ranked table of a leaderboard (:func:`read_leaderboard`) in the README's short form: rank,
    planner, tracker, perched with its 95 % Wilson interval, median contact error (cm, over the flights
    that reached the surface), median planning time (ms). A ``suite`` column is added where the table
    holds several suites, ``settings`` where a row's are not the defaults; an unofficial row's rank says so."""
    several = table["suite"].nunique() > 1
    settings = bool((table["settings"] != "defaults").any())
    head = (["suite"] if several else []) + ["rank", "planner", "tracker"] + (["settings"] if settings else []) + [
        "perched [95 % CI]", "contact error median (cm)", "plan median (ms)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in table.sort_values(["suite", "rank"], kind="stable").itertuples():
        cells = ([r.suite] if several else []) + [f"{int(r.rank)}" + ("" if r.official else " (unofficial)"),
                                                  r.planner, r.tracker] + ([r.settings] if settings else [])
        cells += [f"{int(r.perched)}/{int(r.flights)} = {r.success_pct:.1f} % [{r.success_low_pct:.1f}, "
                  f"{r.success_high_pct:.1f}]", _fmt(r.contact_error_median_cm), _fmt(r.plan_ms_median)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
