"""Component configuration: each planner and tracker ships a TOML file beside its module with every
parameter and its default; users override any of them with ``--set NAME.KEY=VALUE`` (NAME: the planner or tracker).
Overrides are checked against the defaults: unknown keys and values of the wrong type are errors that
name the key and list what is allowed.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from perchbench.errors import UserInputError
from perchbench.tomlio import load_toml


@dataclass(frozen=True)
class Range:
    """The allowed values of a numeric setting: ``low <= v <= high`` (``<`` where ``*_open``); None: unbounded.
    A list setting is checked element by element."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False

    def contains(self, value: float) -> bool:
        if not math.isfinite(value):
            return False
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            return False
        return self.high is None or (value < self.high if self.high_open else value <= self.high)

    def __str__(self) -> str:
        low = "(-inf" if self.low is None else ("(" if self.low_open else "[") + f"{self.low:g}"
        high = "inf)" if self.high is None else f"{self.high:g}" + (")" if self.high_open else "]")
        return f"{low}, {high}"


POSITIVE = Range(0.0, None, low_open=True)
NON_NEGATIVE = Range(0.0)
FRACTION = Range(0.0, 1.0, high_open=True)
COUNT = Range(1, 10_000)


def check_ranges(config: dict[str, Any], ranges: dict[str, Range], where: str) -> None:
    """Raise :class:`UserInputError` for a setting outside its :class:`Range` (keys ``TABLE.KEY`` reach into tables)."""
    for key, allowed in ranges.items():
        node: Any = config
        for part in key.split("."):
            node = node.get(part) if isinstance(node, dict) else None
        if node is None or isinstance(node, (bool, str)):
            continue
        for value in node if isinstance(node, list) else [node]:
            if isinstance(value, (int, float)) and not isinstance(value, bool) and not allowed.contains(value):
                raise UserInputError(f"{where}: parameter '{key}' must be in {allowed}, got {value!r:.40}")


def load_defaults(path: Path) -> dict[str, Any]:
    """The defaults table of a component (the whole TOML file)."""
    return load_toml(path)


def merge_config(defaults: dict[str, Any], overrides: dict[str, Any] | None, where: str) -> dict[str, Any]:
    """``defaults`` updated by ``overrides`` (nested tables merge), type-checked against the defaults."""
    out = copy.deepcopy(defaults)
    for key, value in (overrides or {}).items():
        if key not in defaults:
            raise UserInputError(
                f"{where}: unknown parameter '{key}'; allowed: {', '.join(sorted(defaults))}"
            )
        default = defaults[key]
        if isinstance(default, dict):
            if not isinstance(value, dict):
                raise UserInputError(f"{where}: parameter '{key}' is a table")
            out[key] = merge_config(default, value, f"{where}.{key}")
            continue
        if isinstance(value, dict):
            raise UserInputError(f"{where}: parameter '{key}' is a value, not a table")
        out[key] = _coerce(default, value, f"{where}: parameter '{key}'")
    return out


def _coerce(default: Any, value: Any, what: str) -> Any:
    if isinstance(default, bool):
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ("true", "false"):
            return value.lower() == "true"
        raise UserInputError(f"{what} must be true or false, got {value!r}")
    if isinstance(default, (int, float)):
        try:
            number = float(value) if not isinstance(value, bool) else None
        except (TypeError, ValueError):
            number = None
        if number is None or number != number or abs(number) == float("inf"):
            raise UserInputError(f"{what} must be a finite number, got {value!r}")
        if isinstance(default, int) and not isinstance(default, bool):
            if number != int(number):
                raise UserInputError(f"{what} must be an integer, got {value!r}")
            return int(number)
        return number
    if isinstance(default, list):
        if isinstance(value, str):
            value = [v for v in value.strip("[]").split(",") if v.strip()]
        if not isinstance(value, list) or (default and len(value) != len(default)):
            raise UserInputError(f"{what} must be a list of {len(default)} values, got {value!r}")
        return [_coerce(default[0], v, what) if default else v for v in value]
    if isinstance(default, str):
        return str(value)
    return value


def parse_assignment(text: str) -> tuple[str, str, str]:
    """Split ``SCOPE.KEY=VALUE`` into (scope, key, value).

    The scope is a planner or tracker name (``minsnap.normal_speed_mps=1.2``,
    ``pd-geometric.epsilon_m=0.05``), ``criteria`` (success thresholds) or ``simulation`` (plant settings).
    """
    lhs = text.split("=", 1)[0]
    if "=" not in text or "." not in lhs:
        raise UserInputError(f"--set expects SCOPE.KEY=VALUE (scope: a planner or tracker name, criteria, simulation), got '{text}'")
    value = text.split("=", 1)[1]
    scope, key = lhs.split(".", 1)
    if not scope or not key:
        raise UserInputError(f"--set expects SCOPE.KEY=VALUE, got '{text}'")
    return scope.strip(), key.strip(), value.strip()


def parse_key_values(items: list[str] | None) -> dict[str, str]:
    """``["KEY=VALUE", ...]`` -> {KEY: VALUE} (strings; :func:`merge_config` converts and checks them)."""
    out = {}
    for item in items or []:
        if "=" not in item:
            raise UserInputError(f"expected KEY=VALUE, got '{item}'")
        key, _, value = item.partition("=")
        out[key.strip()] = value.strip()
    return out
