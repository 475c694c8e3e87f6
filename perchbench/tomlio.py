"""Reading TOML files with errors a user can act on (one line, naming the file and the problem)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from perchbench.errors import UserInputError


def load_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file; a missing or malformed file raises :class:`UserInputError`."""
    path = Path(path)
    if not path.is_file():
        raise UserInputError(f"file not found: {path}")
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as err:
        raise UserInputError(f"malformed TOML in {path}: {err}") from None


def get_float(table: dict, key: str, where: str, *, default: float | None = None,
              minimum: float | None = None, exclusive_minimum: float | None = None) -> float:
    """Fetch a finite number from a TOML table, naming ``where.key`` when it is missing or bad."""
    if key not in table:
        if default is None:
            raise UserInputError(f"{where}: missing field '{key}'")
        return float(default)
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise UserInputError(f"{where}: field '{key}' must be a number, got {value!r}")
    value = float(value)
    if value != value or value in (float("inf"), float("-inf")):
        raise UserInputError(f"{where}: field '{key}' must be finite, got {value}")
    if minimum is not None and value < minimum:
        raise UserInputError(f"{where}: field '{key}' must be >= {minimum}, got {value}")
    if exclusive_minimum is not None and value <= exclusive_minimum:
        raise UserInputError(f"{where}: field '{key}' must be > {exclusive_minimum}, got {value}")
    return value


def get_vector(table: dict, key: str, where: str, *, length: int = 3, default=None) -> list[float]:
    """Fetch a list of ``length`` finite numbers from a TOML table."""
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
        raise UserInputError(f"{where}: field '{key}' must be a list of {length} finite numbers, got {value!r}")
    return [float(v) for v in value]


def reject_unknown(table: dict, allowed: set[str], where: str) -> None:
    """Raise on keys a table should not have, listing the allowed ones."""
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise UserInputError(
            f"{where}: unknown field(s) {', '.join(unknown)}; allowed: {', '.join(sorted(allowed))}"
        )
