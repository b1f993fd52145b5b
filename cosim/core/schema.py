"""Typed loading of TOML tables into frozen dataclasses.

A configuration dataclass declares its keys as fields made with :func:`opt`,
which records the documentation, the unit and the allowed range.  :func:`build`
turns a TOML table into the dataclass, refusing unknown keys, wrong types and
out-of-range values with a :class:`~cosim.errors.ConfigError` that names the
file, the dotted key and the value.

A dataclass may define ``_check(self) -> list[tuple[str, object, str]]``
returning ``(key, value, message)`` for cross-field problems; :func:`build`
raises the first one.

Supported field types: ``bool``, ``int``, ``float``, ``str``, unions of these
with ``None`` (``float | None``) or with each other (``float | str``),
``tuple[X, ...]``, fixed ``tuple[X, Y]``, ``dict[str, X]`` and nested
dataclasses (TOML sub-tables and arrays of tables).
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from pathlib import Path
from typing import Any, Union

from cosim.core.errors import ConfigError

_MISSING = dataclasses.MISSING


def opt(
    default: Any = _MISSING,
    doc: str = "",
    *,
    unit: str | None = None,
    min: float | None = None,  # noqa: A002 - mirrors the TOML vocabulary
    max: float | None = None,  # noqa: A002
    min_open: bool = False,
    max_open: bool = False,
    choices: tuple[Any, ...] | None = None,
    factory: Any = None,
    finite: bool = True,
) -> Any:
    """A dataclass field with documentation and validation metadata.

    Parameters
    ----------
    default
        Default value (omit for a required key).
    doc
        One line for the README and error messages.
    unit
        Unit of the value as the user writes it (SI unless stated).
    min, max
        Inclusive bounds (exclusive with ``min_open`` / ``max_open``).
    choices
        Allowed values for a string (or any) key.
    factory
        Default factory, for mutable defaults.
    finite
        Refuse an infinite number (``inf``); false where ``inf`` means something (no cut-off).
    """
    metadata = {
        "doc": doc,
        "unit": unit,
        "min": min,
        "max": max,
        "min_open": min_open,
        "max_open": max_open,
        "choices": choices,
        "finite": finite,
    }
    if factory is not None:
        return dataclasses.field(default_factory=factory, metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(tp) if a is not type(None))
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"array of {_type_name(args[0])}"
        return "array [" + ", ".join(_type_name(a) for a in args) + "]"
    if origin is dict:
        return f"table of {_type_name(typing.get_args(tp)[1])}"
    if dataclasses.is_dataclass(tp):
        return "table"
    if tp is type(None):
        return "nothing"
    return getattr(tp, "__name__", str(tp))


def _convert(tp: Any, value: Any, key: str, source: Any) -> Any:
    """Convert ``value`` to type ``tp`` or raise a ConfigError naming ``key``."""
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType):
        args = typing.get_args(tp)
        # Strings first match str, numbers match float/int, tables match dataclasses.
        table_error = None
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(arg, value, key, source)
            except ConfigError as exc:
                if isinstance(value, dict) and dataclasses.is_dataclass(arg) and table_error is None:
                    table_error = exc  # a table for a table type: its own error names the key that is wrong
                continue
        if table_error is not None:
            raise table_error
        raise ConfigError(source, key, value, f"expected {_type_name(tp)}")
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(source, key, value, f"expected {_type_name(tp)}")
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{key}[{i}]", source) for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(source, key, value, f"expected {_type_name(tp)} ({len(args)} values)")
        return tuple(_convert(a, v, f"{key}[{i}]", source) for i, (a, v) in enumerate(zip(args, value)))
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(source, key, value, f"expected {_type_name(tp)}")
        _, vt = typing.get_args(tp)
        return {str(k): _convert(vt, v, f"{key}.{k}", source) for k, v in value.items()}
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(source, key, value, "expected a table")
        return build(tp, value, source, prefix=key)
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(source, key, value, "expected true or false")
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise ConfigError(source, key, value, "expected an integer")
    if tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        raise ConfigError(source, key, value, "expected a number")
    if tp is str:
        if isinstance(value, str):
            return value
        raise ConfigError(source, key, value, "expected a string")
    if tp is Any:
        return value
    raise TypeError(f"unsupported configuration type {tp!r} for {key}")  # programming error


def _check_range(meta: typing.Mapping[str, Any], value: Any, key: str, source: Any) -> None:
    if value is None:
        return
    if isinstance(value, tuple):
        for i, v in enumerate(value):
            _check_range(meta, v, f"{key}[{i}]", source)
        return
    choices = meta.get("choices")
    if choices is not None and isinstance(value, str) and value not in choices:
        allowed = ", ".join(repr(c) for c in choices)
        raise ConfigError(source, key, value, f"must be one of {allowed}")
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if meta.get("finite", True) and value in (math.inf, -math.inf):
            raise ConfigError(source, key, value, "must be a finite number")
        lo, hi = meta.get("min"), meta.get("max")
        if lo is not None:
            bad = value <= lo if meta.get("min_open") else value < lo
            if bad or value != value:  # NaN is never in range
                rel = ">" if meta.get("min_open") else ">="
                raise ConfigError(source, key, value, f"must be {rel} {lo}")
        if hi is not None:
            bad = value >= hi if meta.get("max_open") else value > hi
            if bad or value != value:
                rel = "<" if meta.get("max_open") else "<="
                raise ConfigError(source, key, value, f"must be {rel} {hi}")


def build(cls: type, table: typing.Mapping[str, Any], source: str | Path | None, prefix: str = "") -> Any:
    """Build dataclass ``cls`` from a TOML table.

    Parameters
    ----------
    cls
        A (frozen) dataclass whose fields were made with :func:`opt`.
    table
        The parsed TOML table.
    source
        File name (or description) used in error messages.
    prefix
        Dotted key of the table, e.g. ``"traffic"``.

    Returns
    -------
    An instance of ``cls``.

    Raises
    ------
    ConfigError
        For unknown keys, missing required keys, wrong types, values out of
        range and the dataclass's own ``_check`` findings.
    """
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    dot = f"{prefix}." if prefix else ""
    for key, value in table.items():
        if key not in fields:
            allowed = ", ".join(sorted(fields))
            raise ConfigError(source, f"{dot}{key}", value, f"unknown key; allowed keys here: {allowed}")
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        full = f"{dot}{name}"
        if name in table:
            value = _convert(hints[name], table[name], full, source)
            _check_range(f.metadata, value, full, source)
            kwargs[name] = value
        elif f.default is _MISSING and f.default_factory is _MISSING:  # type: ignore[misc]
            if dataclasses.is_dataclass(hints[name]):
                kwargs[name] = build(hints[name], {}, source, prefix=full)
            else:
                raise ConfigError(source, full, None, "required key is missing")
    obj = cls(**kwargs)
    checker = getattr(obj, "_check", None)
    if checker is not None:
        for key, value, message in checker():
            raise ConfigError(source, f"{dot}{key}", value, message)
    return obj


def describe(cls: type, prefix: str = "") -> list[tuple[str, str, str, str]]:
    """Rows ``(key, type, default, doc)`` documenting ``cls`` and its sub-tables."""
    rows: list[tuple[str, str, str, str]] = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if not f.init or "doc" not in f.metadata:
            continue
        full = f"{prefix}.{f.name}" if prefix else f.name
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            rows.extend(describe(tp, full))
            continue
        if f.default is not _MISSING:
            default = repr(f.default)
        elif f.default_factory is not _MISSING:  # type: ignore[misc]
            default = repr(f.default_factory())  # type: ignore[misc]
        else:
            default = "(required)"
        doc = f.metadata.get("doc", "")
        unit = f.metadata.get("unit")
        if unit:
            doc = f"{doc} [{unit}]"
        rows.append((full, _type_name(tp), default, doc))
    return rows


def markdown_table(rows: list[tuple[str, str, str, str]]) -> str:
    """The rows of :func:`describe` as a markdown table (key, type, default, meaning [unit])."""
    out = ["| key | type | default | meaning [unit] |", "|---|---|---|---|"]
    for key, tp, default, doc in rows:
        if len(default) > 60:
            default = default[:57] + "..."
        cells = [f"`{key}`", tp, f"`{default}`", doc]
        out.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return "\n".join(out) + "\n"


def to_plain(obj: Any) -> Any:
    """Turn a configuration dataclass into plain dicts/lists (for TOML output)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        out = {}
        for f in dataclasses.fields(obj):
            if not f.init:
                continue
            value = getattr(obj, f.name)
            if value is None:
                continue
            out[f.name] = to_plain(value)
        return out
    if isinstance(obj, tuple):
        return [to_plain(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_plain(v) for k, v in obj.items()}
    return obj


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value) if not isinstance(value, float) or value == value else "nan"
    if isinstance(value, str):
        escaped = value.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
        return f'"{escaped}"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items()) + " }"
    raise TypeError(f"cannot write {value!r} as TOML")


def _toml_key(key: str) -> str:
    return key if key.replace("_", "").replace("-", "").isalnum() else _toml_value(key)


def dumps_toml(data: typing.Mapping[str, Any], _prefix: str = "") -> str:
    """Write nested plain data as TOML text (tables, arrays of tables, inline values)."""
    simple, tables, arrays = [], [], []
    for k, v in data.items():
        if isinstance(v, dict) and v and all(isinstance(x, dict) for x in v.values()) and _prefix:
            tables.append((k, v))
        elif isinstance(v, dict) and not _prefix:
            tables.append((k, v))
        elif isinstance(v, dict) and any(isinstance(x, (dict, list)) for x in v.values()):
            tables.append((k, v))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            arrays.append((k, v))
        else:
            simple.append((k, v))
    lines = [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in simple]
    for k, v in tables:
        name = f"{_prefix}.{_toml_key(k)}" if _prefix else _toml_key(k)
        lines.append("")
        lines.append(f"[{name}]")
        lines.append(dumps_toml(v, name).strip("\n"))
    for k, items in arrays:
        name = f"{_prefix}.{_toml_key(k)}" if _prefix else _toml_key(k)
        for item in items:
            lines.append("")
            lines.append(f"[[{name}]]")
            lines.append(dumps_toml(item, name).strip("\n"))
    return "\n".join(line for line in lines) + "\n"
