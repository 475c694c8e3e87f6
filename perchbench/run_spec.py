"""What defines a benchmark run: :class:`RunSpec`, its override tables, and the stored copy that
``--resume`` reads back.

The settings in :data:`SPEC_KEYS` decide a run's results; they are stored under ``spec`` in the run's
``config.json``. :func:`resume_spec` reads them back, checks their types (:func:`check_stored_spec`)
and refuses flags that disagree with them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

from perchbench.errors import UserInputError
from perchbench.feasibility import FEASIBILITY_MARGIN
from perchbench.results_schema import ResultsFileError, read_config

SPEC_KEYS = ("planners", "trackers", "scenarios", "n", "seed", "launches", "vehicle", "surface", "save_flights",
             "overrides", "feasibility_margin", "retime", "point_overrides")
"""The settings that define a run's results (stored in config.json, checked on resume)."""


SPEC_DEFAULTS = {"retime": "none", "point_overrides": {}, "surface": "wall"}
"""Values of settings that older config.json files do not store (their runs had them at this value)."""

SPEC_TYPES = {"planners": list, "trackers": list, "scenarios": list, "n": int, "seed": int, "launches": str,
              "vehicle": str, "surface": str, "save_flights": bool, "overrides": dict, "feasibility_margin": (int, float),
              "retime": str, "point_overrides": dict}
"""The type of every stored setting (checked on resume)."""


@dataclass
class RunSpec:
    """Everything that defines a run (the CLI builds one from its flags).

    ``scenarios`` holds preset names, TOML paths or :class:`~perchbench.problem.scenario.Scenario` objects
    (sweeps build those).
    ``surface``: a surface preset or TOML file (:mod:`perchbench.problem.surface`); the launches are drawn
    in front of it.
    ``retime``: ``none`` or ``toppra`` (every plan re-parameterised for the flown vehicle, perchbench.retime).
    ``threads_per_worker``: the BLAS / OpenMP / numba threads of each worker, for planning timings that do
    not depend on ``workers`` (:mod:`perchbench.timing`).
    ``point_overrides``: per scenario name, planner / tracker settings that apply on that scenario only
    (``{scenario: {scope: {key: value}}}``, on top of ``overrides``; sweeps over settings build these).
    """

    planners: list[str]
    trackers: list[str] = field(default_factory=lambda: ["pd-geometric"])
    scenarios: list = field(default_factory=lambda: ["nominal"])
    n: int = 50
    seed: int = 0
    launches: str = "paper"
    vehicle: str = "default"
    surface: str = "wall"
    out: Path | None = None
    save_flights: bool = False
    force: bool = False
    overrides: dict[str, dict] = field(default_factory=dict)
    batch_size: int = 64
    feasibility_margin: float = FEASIBILITY_MARGIN
    progress: bool = True
    command: str = ""
    skip_incompatible: bool = False
    workers: int = 1
    executor: str = "local"
    ray_address: str | None = None
    resume: bool = False
    extra_config: dict = field(default_factory=dict)
    retime: str = "none"
    point_overrides: dict[str, dict] = field(default_factory=dict)
    threads_per_worker: int = 1


def merge_overrides(base: dict, extra: dict | None) -> dict:
    """``base`` overrides ``{scope: {key: value}}`` with ``extra`` on top (nested tables merge)."""
    out = {scope: dict(table) for scope, table in base.items()}
    for scope, table in (extra or {}).items():
        out[scope] = _merge_tables(out.get(scope, {}), table)
    return out


def _merge_tables(a: dict, b: dict) -> dict:
    out = dict(a)
    for key, value in b.items():
        out[key] = _merge_tables(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def default_out_dir(spec: RunSpec) -> Path:
    """``runs/<UTC time stamp>-<planner, or "compare" for several>``."""
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    label = spec.planners[0] if len(spec.planners) == 1 else "compare"
    return Path("runs") / f"{stamp}-{label}"


# ----------------------------------------------------------------------------------- resuming
def check_stored_spec(stored: dict, where: str) -> None:
    """Raise :class:`ResultsFileError` unless ``stored`` has every setting of :data:`SPEC_KEYS`, and no
    other, with its type (:data:`SPEC_TYPES`) and non-empty component lists."""
    missing = [k for k in SPEC_KEYS if k not in stored]
    if missing:
        raise ResultsFileError(f"{where}: spec lacks {', '.join(missing)}")
    unknown = sorted(str(k) for k in stored if k not in SPEC_KEYS)
    if unknown:
        raise ResultsFileError(f"{where}: spec has unknown key(s) {', '.join(unknown)}; allowed: {', '.join(SPEC_KEYS)}")
    for key, kind in SPEC_TYPES.items():
        value = stored[key]
        if not isinstance(value, kind) or (isinstance(value, bool) and kind is not bool):
            raise ResultsFileError(f"{where}: spec.{key} has the wrong type ({type(value).__name__})")
    for key in ("planners", "trackers"):
        if not stored[key] or not all(isinstance(v, str) for v in stored[key]):
            raise ResultsFileError(f"{where}: spec.{key} must be a non-empty list of names")
    if not stored["scenarios"] or not all(isinstance(v, (str, dict)) for v in stored["scenarios"]):
        raise ResultsFileError(f"{where}: spec.scenarios must be a non-empty list of names or tables")
    for key in ("overrides", "point_overrides"):
        if not all(isinstance(v, dict) for v in stored[key].values()):
            raise ResultsFileError(f"{where}: spec.{key} must map names to tables")


RESOLVED_KEYS = ("launch_set", "surface", "vehicle", "planners", "trackers", "scenarios", "simulation", "criteria", "retime",
                 "replanning", "feasibility_margin")
"""The sections of ``config.json`` holding the resolved settings (defaults included) that decide the rows;
a resumed run must resolve to the same ones (:func:`settings_difference`)."""


def resolved_settings(config: dict, sections=RESOLVED_KEYS) -> dict:
    """The ``sections`` of a ``config.json`` dict that it has (a file older than a section has none of
    it), without the planners' build times."""
    out = {k: config[k] for k in sections if k in config}
    if isinstance(out.get("planners"), dict):
        out["planners"] = {name: (entry.get("config") if isinstance(entry, dict) else entry)
                           for name, entry in out["planners"].items()}
    return out


def settings_difference(stored, now, path: str = "") -> str | None:
    """The first setting where ``stored`` and ``now`` (JSON-like values) differ, as
    ``"PATH: STORED in the folder, NOW now"``; None when they agree."""
    if isinstance(stored, dict) and isinstance(now, dict):
        for key in sorted(set(stored) | set(now), key=str):
            where = f"{path}.{key}" if path else str(key)
            if key not in stored or key not in now:
                return (f"{where}: {'none' if key not in stored else _short(stored[key])} in the folder, "
                        f"{'none' if key not in now else _short(now[key])} now")
            diff = settings_difference(stored[key], now[key], where)
            if diff:
                return diff
        return None
    if isinstance(stored, list) and isinstance(now, list) and len(stored) == len(now):
        for k, (a, b) in enumerate(zip(stored, now)):
            diff = settings_difference(a, b, f"{path}[{k}]")
            if diff:
                return diff
        return None
    return None if stored == now else f"{path}: {_short(stored)} in the folder, {_short(now)} now"


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def resume_spec(out: Path, given: dict) -> dict:
    """The run settings stored in ``out/config.json``; ``given`` (flags the user set) must agree."""
    where = str(Path(out) / "config.json")
    if not Path(out).is_dir():
        raise UserInputError(f"nothing to resume in {out}: folder not found")
    if not (Path(out) / "config.json").is_file():
        raise UserInputError(f"nothing to resume in {out}: no config.json")
    config = read_config(Path(out) / "config.json")
    stored = config.get("spec")
    if not stored:
        raise UserInputError(f"cannot resume {out}: config.json has no run settings")
    stored = {**SPEC_DEFAULTS, **stored}
    check_stored_spec(stored, where)
    for key, value in given.items():
        if value is None:
            continue
        if stored.get(key) != value:
            raise UserInputError(f"--resume {out}: {key} is {stored.get(key)!r} in that run, not {value!r}; "
                                 f"leave it out or give the same value")
    return {**{k: stored[k] for k in SPEC_KEYS}, "extra_config": {k: config[k] for k in ("sweep",) if k in config}}
