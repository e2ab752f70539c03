"""Build frozen dataclasses from plain YAML data, with errors that name the field.

A small, strict converter: every key must be a dataclass field (unknown keys
are errors), every value must have the annotated type (ints are accepted
where floats are expected, booleans never pass as numbers), fields without a
default are required.  Each dataclass may check its own invariants in
``__post_init__`` by raising ``ValueError``; the message is re-raised as a
``SchemaError`` carrying the dotted path of the offending field.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from pathlib import Path
from typing import Any, Literal, Union

import yaml


class SchemaError(ValueError):
    """Invalid data for a dataclass schema; ``path`` names the field."""

    def __init__(self, path: str, reason: str):
        self.path = path or "<root>"
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")


def _describe(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _convert(kind: Any, value: Any, path: str) -> Any:
    origin = typing.get_origin(kind)
    args = typing.get_args(kind)
    if origin in (Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        options = [a for a in args if a is not type(None)]
        if len(options) == 1:
            return _convert(options[0], value, path)
        errors = []
        for option in options:
            try:
                return _convert(option, value, path)
            except SchemaError as error:
                errors.append(error.reason)
        raise SchemaError(path, " or ".join(errors))
    if origin is Literal:
        if value not in args:
            choices = ", ".join(repr(a) for a in args)
            raise SchemaError(path, f"must be one of {choices}, got {_describe(value)}")
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise SchemaError(path, f"must be a list, got {_describe(value)}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], item, f"{path}[{i}]") for i, item in enumerate(value))
        if len(value) != len(args):
            raise SchemaError(path, f"must be a list of {len(args)} items, got {_describe(value)}")
        return tuple(_convert(a, item, f"{path}[{i}]") for i, (a, item) in enumerate(zip(args, value)))
    if dataclasses.is_dataclass(kind):
        return build(kind, value, path)
    if kind is bool:
        if not isinstance(value, bool):
            raise SchemaError(path, f"must be true or false, got {_describe(value)}")
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise SchemaError(path, f"must be an integer, got {_describe(value)}")
        return value
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SchemaError(path, f"must be a number, got {_describe(value)}")
        if not math.isfinite(value):
            raise SchemaError(path, f"must be finite, got {_describe(value)}")
        return float(value)
    if kind is str:
        if not isinstance(value, str) or not value:
            raise SchemaError(path, f"must be a non-empty string, got {_describe(value)}")
        return value
    raise TypeError(f"schema: unsupported annotation {kind!r} at {path}")  # programming error


def build(cls: type, data: Any, path: str = "") -> Any:
    """Return ``cls(**data)`` after checking keys and value types recursively."""
    if not isinstance(data, dict):
        raise SchemaError(path, f"must be a mapping, got {_describe(data)}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    prefix = f"{path}." if path else ""
    unknown = sorted(str(k) for k in data if k not in fields)
    if unknown:
        raise SchemaError(prefix + unknown[0],
                          f"unknown key (allowed: {', '.join(sorted(fields))})")
    values = {}
    for name, field in fields.items():
        if name in data:
            values[name] = _convert(hints[name], data[name], prefix + name)
        elif field.default is dataclasses.MISSING and field.default_factory is dataclasses.MISSING:
            raise SchemaError(prefix + name, "required field is missing")
    try:
        return cls(**values)
    except SchemaError as error:
        raise SchemaError(prefix + error.path if path else error.path, error.reason) from None
    except ValueError as error:
        # __post_init__ messages start with the field name they concern: "field: reason".
        field, _, reason = str(error).partition(": ")
        if field in fields and reason:
            raise SchemaError(prefix + field, reason) from None
        raise SchemaError(path, str(error)) from None


def load_yaml(cls: type, path: str | Path) -> Any:
    """``build(cls, ...)`` from a YAML file; errors name the file (ValueError)."""
    path = Path(path)
    try:
        return build(cls, yaml.safe_load(path.read_text()))
    except OSError as error:
        raise ValueError(f"{path}: cannot read: {error.strerror or error}") from None
    except (SchemaError, yaml.YAMLError) as error:
        raise ValueError(f"{path}: {error}") from None


def save_yaml(instance: Any, path: str | Path, header: str) -> None:
    """Write a dataclass as YAML (tuples as lists) under a ``#`` comment header."""
    data = {key: list(value) if isinstance(value, tuple) else value
            for key, value in dataclasses.asdict(instance).items()}
    Path(path).write_text("# " + header.replace("\n", "\n# ") + "\n" + yaml.safe_dump(data, sort_keys=False))
