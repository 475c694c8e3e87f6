"""Benchmark suites: fixed, versioned protocols (launch set, seeds, n, scenarios, vehicles, surfaces,
success criteria) that make one run comparable with another, and the machinery that runs one.

A suite is a TOML file in ``presets/suites/`` (or any path)::

    [suite]
    name = "paper-v1"              # <family>-v<version>: a changed definition is a new version
    version = 1
    description = "..."
    launches = "paper"             # launch set preset or TOML
    n = 1000                       # launches per seed
    seeds = [7]
    scenarios = ["nominal", "mismatch"]
    vehicles = ["default"]         # presets, or TOML files beside the suite file
    surfaces = ["wall"]
    hash = "..."                   # definition_hash() of everything above and below, resolved

    [criteria]                     # the success criteria (perchbench.metrics.SuccessCriteria), written out
    contact_error_max_cm = 5.0
    ...

The hash covers the suite's table and the *resolved* contents of what it names (each scenario's,
vehicle's, surface's and the launch set's fields, the criteria), so an edited seed or a preset that
changed since the suite was written is refused when the suite loads: a changed definition needs a new
version. :func:`run_suite` flies one ``compare`` run per (vehicle, surface, seed) into a sub-folder of the
suite folder (resumable like ``compare``) and writes ``suite.json``; a run with ``n`` other than the
suite's is marked unofficial. ``reports/leaderboard.py`` turns suite folders into the leaderboard.
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from perchbench.errors import UserInputError
from perchbench.metrics import SuccessCriteria
from perchbench.tomlio import load_toml

PRESET_DIR = Path(__file__).parent / "presets" / "suites"
SUITE_FILE = "suite.json"
"""The record a suite run writes into its folder (what the leaderboard reads)."""
_KEYS = ("name", "version", "description", "launches", "n", "seeds", "scenarios", "vehicles", "surfaces", "hash")
_NAME = re.compile(r"^[a-z0-9][a-z0-9-]*-v[0-9]+$")


@dataclass(frozen=True)
class Suite:
    """A loaded suite (module docstring); ``folder``: where its file lies (vehicle files resolve there)."""

    name: str
    version: int
    description: str
    launches: str
    n: int
    seeds: tuple[int, ...]
    scenarios: tuple[str, ...]
    vehicles: tuple[str, ...]
    surfaces: tuple[str, ...]
    criteria: dict[str, float]
    hash: str
    folder: Path = field(default=PRESET_DIR, compare=False)

    def vehicle_source(self, vehicle: str) -> str:
        """A vehicle of the suite as ``load_vehicle`` takes it: a preset name, or its file beside the suite."""
        return str(self.folder / vehicle) if vehicle.endswith(".toml") else vehicle

    def runs(self) -> list[tuple[str, str, int]]:
        """(vehicle, surface, seed) of every compare run of the suite, in order."""
        return [(v, s, seed) for v in self.vehicles for s in self.surfaces for seed in self.seeds]

    @staticmethod
    def run_folder(vehicle: str, surface: str, seed: int) -> str:
        """The sub-folder of one run: ``<vehicle>-<surface>-seed<seed>`` (a vehicle file by its stem)."""
        return f"{Path(vehicle).stem if vehicle.endswith('.toml') else vehicle}-{surface}-seed{seed}"


def suite_presets() -> list[str]:
    return sorted(p.stem for p in PRESET_DIR.glob("*.toml"))


def definition(table: dict, criteria: dict, folder: Path) -> dict:
    """What the hash covers: the suite table (without its hash), the criteria and the resolved contents of
    every launch set, scenario, vehicle and surface it names."""
    from perchbench.problem.launches import load_launch_set
    from perchbench.problem.scenario import load_scenario
    from perchbench.problem.surface import load_surface
    from perchbench.problem.vehicle import load_vehicle

    def vehicle(name: str):
        return load_vehicle(str(folder / name) if name.endswith(".toml") else name).to_dict()

    return {
        "suite": {k: table[k] for k in _KEYS if k != "hash"},
        "criteria": SuccessCriteria(**criteria).to_dict(),
        "resolved": {
            "launch_set": load_launch_set(table["launches"]).to_dict(),
            "scenarios": {s: load_scenario(s).to_dict() for s in table["scenarios"]},
            "vehicles": {v: vehicle(v) for v in table["vehicles"]},
            "surfaces": {s: load_surface(s).to_dict() for s in table["surfaces"]},
        },
    }


def definition_hash(table: dict, criteria: dict, folder: Path) -> str:
    """SHA-256 (first 16 hex digits) of :func:`definition` as canonical JSON."""
    text = json.dumps(definition(table, criteria, folder), sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def load_suite(name_or_path: str) -> Suite:
    """A suite preset (``perchbench suite list``) or file; its fields checked and its hash verified."""
    path = Path(name_or_path)
    if name_or_path in suite_presets():
        path = PRESET_DIR / f"{name_or_path}.toml"
    elif not path.is_file():
        raise UserInputError(f"suite {name_or_path!r} not found: not a preset ({', '.join(suite_presets())}) "
                             "or a TOML file")
    data = load_toml(path)
    where = f"suite {path.name}"
    table = data.get("suite")
    if not isinstance(table, dict):
        raise UserInputError(f"{where}: needs a [suite] table")
    unknown = sorted(set(data) - {"suite", "criteria"}) + sorted(set(table) - set(_KEYS))
    if unknown:
        raise UserInputError(f"{where}: unknown key(s) {', '.join(unknown)}; allowed in [suite]: {', '.join(_KEYS)}")
    missing = [k for k in _KEYS if k not in table]
    if missing:
        raise UserInputError(f"{where}: [suite] lacks {', '.join(missing)}")
    name = table["name"]
    if not (isinstance(name, str) and _NAME.match(name) and name.endswith(f"-v{table['version']}")):
        raise UserInputError(f"{where}: name must be '<family>-v<version>' (lower case) with version "
                             f"{table['version']!r}, got {name!r}")
    if not (isinstance(table["n"], int) and not isinstance(table["n"], bool) and 1 <= table["n"] <= 1_000_000):
        raise UserInputError(f"{where}: n must be a whole number in [1, 1000000], got {table['n']!r}")
    from perchbench.results_schema import SEED_MAX

    for key in ("seeds", "scenarios", "vehicles", "surfaces"):
        if not (isinstance(table[key], list) and table[key]):
            raise UserInputError(f"{where}: {key} must be a non-empty list")
    if not all(isinstance(s, int) and not isinstance(s, bool) and 0 <= s <= SEED_MAX for s in table["seeds"]):
        raise UserInputError(f"{where}: seeds must be whole numbers in [0, {SEED_MAX}], got {table['seeds']!r}")
    criteria = data.get("criteria", {})
    if not isinstance(criteria, dict):
        raise UserInputError(f"{where}: [criteria] must be a table")
    SuccessCriteria(**criteria)  # its own one-line errors
    expected = definition_hash(table, criteria, path.parent)
    if table["hash"] != expected:
        raise UserInputError(f"{where}: its definition does not match its hash {table['hash']!r} (now {expected!r}): "
                             "the file or a preset it names changed; a changed suite needs a new version")
    return Suite(name=name, version=int(table["version"]), description=str(table["description"]),
                 launches=str(table["launches"]), n=int(table["n"]), seeds=tuple(table["seeds"]),
                 scenarios=tuple(table["scenarios"]), vehicles=tuple(table["vehicles"]),
                 surfaces=tuple(table["surfaces"]), criteria=dict(SuccessCriteria(**criteria).to_dict()),
                 hash=expected, folder=path.parent)


def settings_hash(overrides: dict) -> str:
    """``defaults`` for a run with no planner / tracker settings changed, else a short hash of them."""
    if not overrides:
        return "defaults"
    text = json.dumps(overrides, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:8]


@dataclass
class SuiteRun:
    """What a suite run was asked to do (``suite.json`` records it)."""

    suite: Suite
    planners: list[str]
    trackers: list[str]
    out: Path
    n: int | None = None
    overrides: dict[str, dict] = field(default_factory=dict)
    workers: int = 1
    executor: str = "local"
    ray_address: str | None = None
    batch_size: int = 64
    progress: bool = True
    command: str = ""

    @property
    def official(self) -> bool:
        """The suite's own n (settings other than the defaults are marked, not unofficial)."""
        return self.n is None or self.n == self.suite.n

    def record(self) -> dict[str, Any]:
        s = self.suite
        return {"suite": s.name, "version": s.version, "hash": s.hash, "official": self.official,
                "n": self.n or s.n, "planners": self.planners, "trackers": self.trackers,
                "settings": settings_hash(self.overrides), "overrides": self.overrides,
                "runs": [{"folder": s.run_folder(v, surface, seed), "vehicle": Path(v).stem if v.endswith(".toml") else v,
                          "surface": surface, "seed": seed} for v, surface, seed in s.runs()],
                "description": s.description}


def run_suite(run: SuiteRun) -> Path:
    """Fly every (vehicle, surface, seed) of the suite as one ``compare`` run in its sub-folder of
    ``run.out`` (a sub-folder that exists is resumed: only missing rows are flown) and write
    ``suite.json``. A folder of another suite, version or settings is refused. Returns ``run.out``."""
    from perchbench.harness import Harness, RunSpec, resume_spec

    out = Path(run.out)
    record = run.record()
    stored_path = out / SUITE_FILE
    if stored_path.is_file():
        stored = json.loads(stored_path.read_text())
        for key in ("suite", "hash", "n", "planners", "trackers", "settings"):
            if stored.get(key) != record[key]:
                raise UserInputError(f"{out} holds a run of {stored.get('suite')!r} with {key} = {stored.get(key)!r}, "
                                     f"not {record[key]!r}; use another --out")
    elif out.exists() and any(out.iterdir()):
        raise UserInputError(f"{out} exists and holds no suite run; use another --out")
    out.mkdir(parents=True, exist_ok=True)
    stored_path.write_text(json.dumps(record, indent=2) + "\n")
    s = run.suite
    overrides = {**run.overrides, "criteria": dict(s.criteria)}
    for vehicle, surface, seed in s.runs():
        folder = out / s.run_folder(vehicle, surface, seed)
        common = dict(workers=run.workers, progress=run.progress, batch_size=run.batch_size, executor=run.executor,
                      ray_address=run.ray_address, command=run.command, skip_incompatible=True)
        if (folder / "config.json").is_file():
            stored_spec = resume_spec(folder, {"planners": run.planners, "trackers": run.trackers, "n": run.n or s.n,
                                               "seed": seed})
            spec = RunSpec(**stored_spec, out=folder, resume=True, **common)
        else:
            spec = RunSpec(planners=list(run.planners), trackers=list(run.trackers), scenarios=list(s.scenarios),
                           n=run.n or s.n, seed=seed, launches=s.launches, vehicle=s.vehicle_source(vehicle),
                           surface=surface, out=folder, overrides=overrides,
                           extra_config={"suite": {k: record[k] for k in ("suite", "version", "hash", "official")}},
                           **common)
        Harness(spec).run()
    return out


def suite_dict(suite: Suite) -> dict:
    """The suite's fields as plain data (``suite list``)."""
    out = asdict(suite)
    out["folder"] = str(out["folder"])
    return out
