"""An on-disk cache of designed gains, so that a run does not redo a design it has done before.

Designing ``pd-geometric``'s gains (:func:`perchbench.analysis.design.designed_gains`) imports
python-control and evaluates the loop margins a few dozen times: about 2 s, in every process that builds
the tracker. The result is a pure function of its inputs, so it is stored once, as JSON, under a key that
names all of them:

* the inputs themselves (the vehicle's and the design scenario's physical fields, the design targets,
  the control rate, ``k_d`` and the derivative filter), floats written exactly (``repr``);
* the code that maps them to gains: a SHA-256 of the source of the modules listed in
  :data:`DESIGN_SOURCES`, and the installed versions of python-control, numpy and scipy.

Any change of inputs, design code or those libraries is a different key, so a stale entry is never read.
A cached value is the designed one bit for bit (floats round-trip through JSON exactly).

Where: ``$PERCHBENCH_CACHE_DIR`` when set (an empty value turns the cache off), else
``$XDG_CACHE_HOME/perchbench`` or ``~/.cache/perchbench``; entries live in ``gains/<key>.json``. An
unreadable or malformed entry is ignored and rewritten; a folder that cannot be written only costs the
saving. Writes are atomic (a temporary file renamed into place), so workers designing at once are safe.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import os
import tempfile
from importlib import metadata
from pathlib import Path
from typing import Any, Callable

import numpy as np

CACHE_ENV = "PERCHBENCH_CACHE_DIR"
"""Environment variable naming the cache folder; set to an empty string to turn caching off."""

DESIGN_SOURCES = ("analysis/design.py", "analysis/loops.py", "analysis/margins.py", "analysis/gain_cache.py",
                  "problem/vehicle.py", "problem/scenario.py")
"""Modules (relative to the ``perchbench`` package) whose source is part of every key."""

_LIBRARIES = ("control", "numpy", "scipy")
_IGNORED_FIELDS = ("name", "description")  # labels, not physics


def cache_dir() -> Path | None:
    """The cache folder, or None when ``$PERCHBENCH_CACHE_DIR`` is set to an empty string."""
    explicit = os.environ.get(CACHE_ENV)
    if explicit is not None:
        return Path(explicit) if explicit.strip() else None
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "perchbench"


def _plain(value: Any) -> Any:
    """A JSON-ready, exact rendering of ``value`` (dataclasses, arrays, tuples, floats)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)
                if f.name not in _IGNORED_FIELDS}
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in sorted(value.items())}
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return repr(v) if not math.isfinite(v) else v
    if isinstance(value, (np.integer, np.bool_)):
        return value.item()
    return value


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """SHA-256 over the design modules' source and the versions of the libraries they call."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for rel in DESIGN_SOURCES:
        h.update(rel.encode())
        h.update((root / rel).read_bytes())
    for lib in _LIBRARIES:
        try:
            version = metadata.version(lib)
        except metadata.PackageNotFoundError:
            version = "absent"
        h.update(f"{lib}=={version}".encode())
    return h.hexdigest()


def cache_key(kind: str, inputs: dict[str, Any]) -> str:
    """The key of one entry: ``kind`` (what is cached), the exact inputs and :func:`code_fingerprint`."""
    text = json.dumps({"kind": kind, "inputs": _plain(inputs), "code": code_fingerprint()}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def cached(kind: str, inputs: dict[str, Any], compute: Callable[[], Any],
           valid: Callable[[Any], bool] = lambda value: True) -> Any:
    """``compute()``'s JSON-able value, read from the cache when an entry for (kind, inputs) exists and
    passes ``valid``, computed and written otherwise. Lists come back as lists (callers turn them into
    what they need)."""
    folder = cache_dir()
    if folder is None:
        return compute()
    path = folder / "gains" / f"{cache_key(kind, inputs)}.json"
    try:
        entry = json.loads(path.read_text())
        if entry.get("kind") == kind and "value" in entry and valid(entry["value"]):
            return entry["value"]
    except (OSError, ValueError, AttributeError, TypeError, KeyError):
        pass  # no entry, or one that is unreadable or malformed: design, and write it anew
    value = compute()
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".json")
        with os.fdopen(fd, "w") as f:
            json.dump({"kind": kind, "inputs": _plain(inputs), "value": value}, f, indent=1)
        os.replace(tmp, path)
        tmp = None
    except OSError:
        pass  # a folder that cannot be written only costs the saving
    finally:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
    return value
