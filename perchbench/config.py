"""Component configuration: each planner and tracker ships a TOML file beside its module with every
parameter and its default, and declares a settings schema: a frozen dataclass whose fields are those
parameters, with their types and allowed values (:func:`setting`). Users override any of them with
``--set NAME.KEY=VALUE`` (NAME: the planner or tracker). Overrides are checked against the schema:
unknown keys, values of the wrong type, numbers out of range and strings outside the choices are
errors that name the key and say what is allowed. The checked settings stay a plain dict (the
component's ``config``, which ``config.json`` records).
"""

from __future__ import annotations

import copy
import math
import typing
from dataclasses import dataclass, field, fields, is_dataclass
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


def setting(allowed: Range | None = None, *, choices: tuple[str, ...] = (), any_length: bool = False) -> Any:
    """A field of a settings schema, with its allowed values: ``allowed`` for a number (each element of
    a list of numbers), ``choices`` for a string. A list keeps the length of its default (a vector, a
    range) unless ``any_length``. The field has no default: the component's TOML gives it.

    Example: ``epsilon_m: float = setting(NON_NEGATIVE)``, ``gains: str = setting(choices=("design", "manual"))``.
    """
    return field(metadata={"range": allowed, "choices": tuple(choices), "any_length": any_length})


def _has_type(value: Any, kind: Any) -> bool:
    """Whether a TOML value is of a schema type (``bool``, ``int``, ``float``, ``str``, ``list[T]``)."""
    if kind is bool:
        return isinstance(value, bool)
    if kind is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if kind in (float, str):
        return isinstance(value, kind)
    if typing.get_origin(kind) is list:
        (item,) = typing.get_args(kind) or (Any,)
        return isinstance(value, list) and (item is Any or all(_has_type(v, item) for v in value))
    raise TypeError(f"settings type {kind!r} is not supported (bool, int, float, str, list[...], a settings dataclass)")


def _numeric(kind: Any) -> bool:
    return kind in (int, float) or (typing.get_origin(kind) is list and typing.get_args(kind)[:1] in ((int,), (float,)))


def check_schema_defaults(schema: type, defaults: dict[str, Any], source: str) -> None:
    """Raise ``TypeError`` unless ``defaults`` (a component's TOML, named ``source``) gives every field of
    the settings dataclass ``schema`` a value of its declared type, within its range and choices, and
    has no other key. A mismatch is a bug of the component, not of the user's input."""
    hints = typing.get_type_hints(schema)
    names = [f.name for f in fields(schema)]
    missing = [n for n in names if n not in defaults]
    extra = sorted(set(defaults) - set(names))
    if missing or extra:
        raise TypeError(f"{source} does not match {schema.__name__}: "
                        + "; ".join(([f"no default for {', '.join(missing)}"] if missing else [])
                                    + ([f"{', '.join(extra)} not declared"] if extra else [])))
    for f in fields(schema):
        kind, value = hints[f.name], defaults[f.name]
        allowed, choices = f.metadata.get("range"), f.metadata.get("choices", ())
        if is_dataclass(kind):
            if not isinstance(value, dict):
                raise TypeError(f"{source}: '{f.name}' must be a table ({kind.__name__})")
            check_schema_defaults(kind, value, f"{source} [{f.name}]")
            continue
        if not _has_type(value, kind):
            raise TypeError(f"{source}: '{f.name}' = {value!r} is not of the declared type {kind!r}")
        if allowed is not None and not _numeric(kind):
            raise TypeError(f"{schema.__name__}.{f.name}: a range needs a number or a list of numbers")
        if choices and kind is not str:
            raise TypeError(f"{schema.__name__}.{f.name}: choices need a str setting")
        values = value if isinstance(value, list) else [value]
        if (allowed is not None and not all(allowed.contains(v) for v in values)) or (choices and value not in choices):
            raise TypeError(f"{source}: the default of '{f.name}', {value!r}, is not allowed by {schema.__name__}")


def _either(choices: tuple[str, ...]) -> str:
    quoted = [repr(c) for c in choices]
    return quoted[0] if len(quoted) == 1 else f"{', '.join(quoted[:-1])} or {quoted[-1]}"


def check_settings(schema: type, config: dict[str, Any], where: str, prefix: str = "") -> None:
    """Raise :class:`UserInputError` for a value of ``config`` outside its field's range or choices in
    the settings dataclass ``schema`` (nested schemas are tables; their keys read ``TABLE.KEY``)."""
    hints = typing.get_type_hints(schema)
    for f in fields(schema):
        key, value = prefix + f.name, config[f.name]
        if is_dataclass(hints[f.name]):
            check_settings(hints[f.name], value, where, f"{key}.")
            continue
        allowed, choices = f.metadata.get("range"), f.metadata.get("choices", ())
        if allowed is not None:
            for v in value if isinstance(value, list) else [value]:
                if not allowed.contains(v):
                    raise UserInputError(f"{where}: parameter '{key}' must be in {allowed}, got {v!r:.40}")
        if choices and value not in choices:
            raise UserInputError(f"{where}: parameter '{key}' must be {_either(choices)}, got {value!r}")


def checked_settings(schema: type, defaults: dict[str, Any], overrides: dict[str, Any] | None, where: str,
                     source: str) -> dict[str, Any]:
    """``defaults`` updated by ``overrides``, checked against the settings dataclass ``schema``: unknown
    keys, wrong types (:func:`merge_config`; the defaults are of the declared types), values outside a
    range or the choices (:func:`check_settings`) raise :class:`UserInputError`. ``source`` names the
    defaults (the TOML file) for :func:`check_schema_defaults`."""
    check_schema_defaults(schema, defaults, source)
    any_length = {f.name for f in fields(schema) if f.metadata.get("any_length")}
    config = merge_config(defaults, overrides, where, any_length)
    check_settings(schema, config, where)
    return config


def load_defaults(path: Path) -> dict[str, Any]:
    """The defaults table of a component (the whole TOML file)."""
    return load_toml(path)


def merge_config(defaults: dict[str, Any], overrides: dict[str, Any] | None, where: str,
                 any_length: set[str] | frozenset[str] = frozenset()) -> dict[str, Any]:
    """``defaults`` updated by ``overrides`` (nested tables merge), type-checked against the defaults; a
    list keeps its default's length but for the keys in ``any_length``."""
    out = copy.deepcopy(defaults)
    for key, value in (overrides or {}).items():
        if key not in defaults:
            allowed = f"allowed: {', '.join(sorted(defaults))}" if defaults else "it takes no parameters"
            raise UserInputError(f"{where}: unknown parameter '{key}'; {allowed}")
        default = defaults[key]
        if isinstance(default, dict):
            if not isinstance(value, dict):
                raise UserInputError(f"{where}: parameter '{key}' is a table")
            out[key] = merge_config(default, value, f"{where}.{key}")
            continue
        if isinstance(value, dict):
            raise UserInputError(f"{where}: parameter '{key}' is a value, not a table")
        out[key] = _coerce(default, value, f"{where}: parameter '{key}'", key in any_length)
    return out


def _coerce(default: Any, value: Any, what: str, any_length: bool = False) -> Any:
    """``value`` as the type of ``default`` (a list of its element type, of its length unless
    ``any_length``), or UserInputError naming ``what``."""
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
        if _is_per_axis(default) and _is_bare_number(value):
            return [_coerce(default[0], value, what)] * len(default)  # one number for every axis
        if isinstance(value, str):
            value = [v for v in value.strip("[]").split(",") if v.strip()]
        if not isinstance(value, list) or (default and not any_length and len(value) != len(default)):
            either = "one number (for every axis) or " if _is_per_axis(default) else ""
            raise UserInputError(f"{what} must be {either}a list of {len(default)} values, got {value!r}")
        return [_coerce(default[0], v, what) if default else v for v in value]
    if isinstance(default, str):
        return str(value)
    return value


def _is_per_axis(default: list) -> bool:
    """Three numbers, one per axis (gains, a diagonal inertia, a vector): one number given for them applies
    to all three."""
    return len(default) == 3 and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in default)


def _is_bare_number(value: Any) -> bool:
    """A number, or a string that is one number without brackets (``--set se3.k_x=32``)."""
    if isinstance(value, bool):
        return False
    if isinstance(value, (int, float)):
        return True
    if isinstance(value, str) and not any(c in value for c in "[],"):
        try:
            float(value)
        except ValueError:
            return False
        return True
    return False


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


def load_settings_file(path) -> dict[str, dict]:
    """A ``--settings`` file: a TOML document of one table per scope, the same overrides as ``--set``
    (``[rl]`` / ``thrust_margin = 0.25`` is ``--set rl.thrust_margin=0.25``; a nested table such as
    ``[pd-geometric.design]`` is a key of a table). Values keep their TOML types; the run checks them
    against the defaults as it checks ``--set``. A key outside a table raises :class:`UserInputError`."""
    data = load_toml(path)
    for scope, table in data.items():
        if not isinstance(table, dict):
            raise UserInputError(f"settings file {path}: '{scope}' is a value outside any table; put each setting "
                                 "under the table of its scope, e.g. [rl] or [pd-geometric]")
    return data


def parse_key_values(items: list[str] | None) -> dict[str, str]:
    """``["KEY=VALUE", ...]`` -> {KEY: VALUE} (strings; :func:`merge_config` converts and checks them)."""
    out = {}
    for item in items or []:
        if "=" not in item:
            raise UserInputError(f"expected KEY=VALUE, got '{item}'")
        key, _, value = item.partition("=")
        out[key.strip()] = value.strip()
    return out
