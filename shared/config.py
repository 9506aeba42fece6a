"""Frozen-dataclass configuration loaded from TOML.

Every stage owns a small frozen dataclass with defaults (units in the field names or comments).
`load(cls, source)` builds one from a TOML file, a TOML string or a dict, recursing into nested
dataclasses, refusing unknown keys and wrong types with a message naming the field.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration value is missing, unknown or of the wrong type; the message names the field."""


def in_toml_terms(message: str) -> str:
    """A `ConfigError` message with its dotted field in the TOML file's own terms:
    "vision.bogus: unknown setting" -> "[vision] bogus: unknown setting",
    "vision.planner.gain: ..." -> "[vision.planner] gain: ...", "motion: ..." -> "[motion]: ..."."""
    field, sep, rest = message.partition(": ")
    if not sep or " " in field or not field:
        return message
    table, dot, key = field.rpartition(".")
    if dot:
        return f"[{table}] {key}: {rest}"
    return f"[{field}]: {rest}"


def _coerce(value: Any, tp: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table, got {type(value).__name__}")
        return from_dict(tp, value, where)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(value, a, where)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(errors[0] if errors else f"{where}: bad value {value!r}")
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{where}: expected an array, got {type(value).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{where}: expected {len(args)} values, got {len(value)}")
        return tuple(
            _coerce(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=True))
        )
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{where}: must be finite, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true/false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    return value


def from_dict(cls: type[T], data: dict[str, Any], where: str = "") -> T:
    """Build the frozen dataclass `cls` from a (possibly partial) dict; missing keys keep defaults."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = set(data) - set(fields)
    if unknown:
        name = sorted(unknown)[0]
        raise ConfigError(f"{where + '.' if where else ''}{name}: unknown setting")
    kwargs = {}
    for name, value in data.items():
        kwargs[name] = _coerce(value, hints[name], f"{where + '.' if where else ''}{name}")
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{where or cls.__name__}: {e}") from None


def load(
    cls: type[T], source: str | Path | dict[str, Any] | None = None, section: str | None = None
) -> T:
    """Load `cls` from a TOML path, TOML text, or dict (None gives the defaults).

    `section` selects a table of the document (e.g. "preview").
    """
    if source is None:
        return cls()
    if isinstance(source, dict):
        data = source
    else:
        p = Path(source)
        text = p.read_text() if (isinstance(source, Path) or p.suffix == ".toml") else str(source)
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(f"{source}: not valid TOML: {e}") from None
    if section is not None:
        data = data.get(section, {})
    return from_dict(cls, data, section or "")


def replace(obj: T, **changes: Any) -> T:
    """`dataclasses.replace` for frozen configs, with the same type checks as `load`."""
    d = dataclasses.asdict(obj)  # type: ignore[arg-type]
    d.update(changes)
    return from_dict(type(obj), d)
