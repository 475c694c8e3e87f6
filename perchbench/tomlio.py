"""Reading TOML files with errors a user can act on (one line, naming the file and the problem)."""

from __future__ import annotations

import re
import sys
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from perchbench.errors import UserInputError


MAX_FILE_BYTES = 1 << 20
"""Input TOML files larger than this (1 MiB) are refused: no vehicle, scenario or launch set needs more."""

NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9 _.+=;:,@-]{0,199}")
"""Names that become parts of file names (scenarios, vehicles, launch sets): no path separators, no
leading dot, at most 200 characters (a flight file name adds the planner, tracker and launch)."""


def read_utf8(path: str | Path, *, max_bytes: int | None = None, error: type[UserInputError] = UserInputError) -> str:
    """The text of a file, or ``error`` (one line naming the file) when it is missing, not a file,
    unreadable, larger than ``max_bytes``, or not UTF-8 (with the line of the first bad byte)."""
    path = Path(path)
    try:
        if not path.is_file():
            raise error(f"file not found: {path}" if not path.exists() else f"not a file: {path}")
        if max_bytes is not None and path.stat().st_size > max_bytes:
            raise error(f"{path} is larger than {max_bytes} bytes; not an input file")
        raw = path.read_bytes()
    except OSError as err:
        raise error(f"cannot read {path}: {err.strerror or err}") from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as err:
        line = raw[:err.start].count(b"\n") + 1
        raise error(f"{path} line {line}: not UTF-8 text") from None


def load_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file; a missing, unreadable, oversized, non-UTF-8 or malformed file raises
    :class:`UserInputError` naming the file."""
    text = read_utf8(path, max_bytes=MAX_FILE_BYTES)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise UserInputError(f"malformed TOML in {path}: {err}") from None
    except RecursionError:
        raise UserInputError(f"malformed TOML in {path}: nested too deeply") from None


def get_table(data: dict, key: str, where: str, *, required: bool = True) -> dict:
    """The sub-table ``[key]`` of a TOML document (``{}`` when absent and not ``required``)."""
    if key not in data:
        if required:
            raise UserInputError(f"{where}: missing table [{key}]")
        return {}
    value = data[key]
    if not isinstance(value, dict):
        raise UserInputError(f"{where}: '{key}' must be a table [{key}], got {type(value).__name__} {value!r:.40}")
    return value


def get_name(table: dict, key: str, where: str, default: str) -> str:
    """A name field (see :data:`NAME_PATTERN`), or ``default`` when absent."""
    value = table.get(key, default)
    if not isinstance(value, str):
        raise UserInputError(f"{where}: field '{key}' must be a string, got {value!r:.40}")
    return check_name(value, f"{where}: field '{key}'")


def check_name(value: str, what: str) -> str:
    """``value`` if it is a valid name (:data:`NAME_PATTERN`), else :class:`UserInputError`."""
    if not isinstance(value, str) or not NAME_PATTERN.fullmatch(value):
        raise UserInputError(f"{what} must be 1-200 characters of letters, digits, spaces and _ . + = ; : , @ - "
                             f"(no path separators, not starting with a dot), got {value!r:.60}")
    return value


def get_string(table: dict, key: str, where: str, default: str = "") -> str:
    """A free-text field (descriptions), or ``default`` when absent."""
    value = table.get(key, default)
    if not isinstance(value, str):
        raise UserInputError(f"{where}: field '{key}' must be a string, got {value!r:.40}")
    return value


def get_float(table: dict, key: str, where: str, *, default: float | None = None,
              minimum: float | None = None, exclusive_minimum: float | None = None,
              maximum: float | None = None) -> float:
    """Fetch a finite number from a TOML table, naming ``where.key`` when it is missing or bad."""
    if key not in table:
        if default is None:
            raise UserInputError(f"{where}: missing field '{key}'")
        return float(default)
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise UserInputError(f"{where}: field '{key}' must be a number, got {value!r:.40}")
    value = float(value)
    if value != value or value in (float("inf"), float("-inf")):
        raise UserInputError(f"{where}: field '{key}' must be finite, got {value}")
    if minimum is not None and value < minimum:
        raise UserInputError(f"{where}: field '{key}' must be >= {minimum}, got {value}")
    if exclusive_minimum is not None and value <= exclusive_minimum:
        raise UserInputError(f"{where}: field '{key}' must be > {exclusive_minimum}, got {value}")
    if maximum is not None and value > maximum:
        raise UserInputError(f"{where}: field '{key}' must be <= {maximum}, got {value}")
    return value


def get_vector(table: dict, key: str, where: str, *, length: int = 3, default=None,
               magnitude_max: float | None = None) -> list[float]:
    """Fetch a list of ``length`` finite numbers (each of magnitude <= ``magnitude_max``) from a TOML table."""
    if key not in table:
        if default is None:
            raise UserInputError(f"{where}: missing field '{key}'")
        return [float(v) for v in default]
    value = table[key]
    ok = isinstance(value, list) and len(value) == length and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and v == v and abs(v) != float("inf")
        for v in value
    )
    if not ok:
        raise UserInputError(f"{where}: field '{key}' must be a list of {length} finite numbers, got {value!r:.60}")
    if magnitude_max is not None and any(abs(v) > magnitude_max for v in value):
        raise UserInputError(f"{where}: field '{key}' entries must lie in [-{magnitude_max:g}, {magnitude_max:g}], "
                             f"got {value!r:.60}")
    return [float(v) for v in value]


def reject_unknown(table: dict, allowed: set[str], where: str) -> None:
    """Raise on keys a table should not have, listing the allowed ones."""
    if not isinstance(table, dict):
        raise UserInputError(f"{where} must be a table, got {type(table).__name__}")
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise UserInputError(
            f"{where}: unknown field(s) {', '.join(unknown)}; allowed: {', '.join(sorted(allowed))}"
        )
