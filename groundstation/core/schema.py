"""Validate plain TOML/JSON data into typed dataclasses, with errors that name the field.

`load(cls, data, where)` walks the dataclass' type hints: unknown keys, missing fields,
wrong types, NaN/inf and failed `__post_init__` checks all raise `ConfigError` with a
message such as ``config/demo.toml: drone[2].start: expected 3 numbers, got 2``.
Dataclasses may define ``validate(self) -> None`` raising ``ValueError`` for
cross-field rules; the message is prefixed with the field path.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, Literal, TypeVar, Union, get_args, get_origin, get_type_hints

from groundstation.core.errors import ConfigError

T = TypeVar("T")


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file; unreadable or malformed files raise ConfigError naming the file."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read file: {exc.strerror or exc}") from None
    try:
        return tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise ConfigError(f"{p}: not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: TOML does not parse: {exc}") from None


def load(cls: type[T], data: Any, where: str, path: str = "") -> T:
    """Build dataclass `cls` from `data`; `where` is the file name used in messages."""
    return _convert(cls, data, where, path)


def _fail(where: str, path: str, problem: str) -> ConfigError:
    loc = f"{where}: {path}" if path else where
    text = f"{loc}: {problem}"
    # keys come from outside (files, bus payloads): never let one break the one-line message
    return ConfigError("".join(c if c.isprintable() else repr(c)[1:-1] for c in text))


def _typename(value: Any) -> str:
    return {bool: "boolean", int: "integer", float: "number", str: "string",
            list: "array", dict: "table"}.get(type(value), type(value).__name__)


def _convert(tp: Any, value: Any, where: str, path: str) -> Any:
    origin = get_origin(tp)
    if tp is Any:
        return value
    if dataclasses.is_dataclass(tp):
        return _convert_dataclass(tp, value, where, path)
    if origin in (Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        errors: list[ConfigError] = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(arg, value, where, path)
            except ConfigError as exc:
                errors.append(exc)
        raise errors[0] if len(errors) == 1 else _fail(where, path, f"unexpected value {value!r}")
    if origin is Literal:
        allowed = get_args(tp)
        if value not in allowed:
            names = ", ".join(repr(a) for a in allowed)
            raise _fail(where, path, f"must be one of {names}, got {value!r}")
        return value
    if origin in (list, tuple):
        if not isinstance(value, list):
            raise _fail(where, path, f"expected an array, got {_typename(value)}")
        args = get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise _fail(where, path, f"expected {len(args)} entries, got {len(value)}")
            return tuple(_convert(a, v, where, f"{path}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
        item = args[0] if args else Any
        out = [_convert(item, v, where, f"{path}[{i}]") for i, v in enumerate(value)]
        return tuple(out) if origin is tuple else out
    if origin is dict:
        if not isinstance(value, dict):
            raise _fail(where, path, f"expected a table, got {_typename(value)}")
        _, vt = get_args(tp) or (str, Any)
        return {str(k): _convert(vt, v, where, f"{path}.{k}" if path else str(k)) for k, v in value.items()}
    if tp is bool:
        if not isinstance(value, bool):
            raise _fail(where, path, f"expected true or false, got {_typename(value)}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise _fail(where, path, f"expected an integer, got {_typename(value)} {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise _fail(where, path, f"expected a number, got {_typename(value)} {value!r}")
        if not math.isfinite(value):
            raise _fail(where, path, f"must be a finite number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise _fail(where, path, f"expected a string, got {_typename(value)}")
        return value
    raise TypeError(f"schema: unsupported type {tp!r} at {path}")


@functools.lru_cache(maxsize=None)
def _layout(cls: Any) -> tuple[dict[str, Any], dict[str, dataclasses.Field], dict[str, str]]:
    """(type hints, init fields, toml aliases) of a dataclass: resolving the hints costs ~0.3 ms, and a
    bus request is decoded in zenoh's thread while others wait behind it (an estop among them)."""
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    return hints, fields, dict(getattr(cls, "_aliases", {}))


def _convert_dataclass(cls: Any, value: Any, where: str, path: str) -> Any:
    if not isinstance(value, dict):
        raise _fail(where, path, f"expected a table, got {_typename(value)}")
    hints, fields, aliases = _layout(cls)  # aliases: toml key -> field name
    kwargs: dict[str, Any] = {}
    for key, v in value.items():
        name = aliases.get(key, key)
        sub = f"{path}.{key}" if path else key
        if name not in fields:
            toml_key = {n: k for k, n in aliases.items()}
            raise _fail(where, sub, f"unknown key (allowed: {', '.join(sorted(toml_key.get(k, k) for k in fields))})")
        kwargs[name] = _convert(hints[name], v, where, sub)
    for name, f in fields.items():
        if name not in kwargs and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            key = next((k for k, n in aliases.items() if n == name), name)
            raise _fail(where, f"{path}.{key}" if path else key, "missing required field")
    try:
        obj = cls(**kwargs)
        if hasattr(obj, "validate"):
            obj.validate()
    except ValueError as exc:
        msg = str(exc)
        # "field: problem" messages from validate() are joined onto the path
        if ": " in msg and not msg.startswith(" "):
            field, problem = msg.split(": ", 1)
            raise _fail(where, f"{path}.{field}" if path else field, problem) from None
        raise _fail(where, path, msg) from None
    return obj


def to_dict(obj: Any) -> Any:
    """Dataclass (possibly nested) to plain dict/list values, for JSON and `check` output."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj


__all__ = ["load", "read_toml", "to_dict", "ConfigError", "typing"]
