"""Typed, frozen configuration from TOML files.

A configuration file is parsed once, at start-up, into frozen dataclasses. The
schema *is* the dataclass: its fields and their type hints say which keys exist
and what they hold, and ``field(metadata=...)`` adds bounds. Everything a user
can get wrong is rejected with a :class:`ConfigError` whose message names the
file, the dotted key and the reason:

    config/ariana-i.toml: vehicle.thrusters[2].force_min_N: must be < 0 (got 3.0)

Supported field types: ``float`` (TOML integers are accepted), ``int``, ``bool``,
``str``, ``pathlib.Path``, :class:`enum.Enum` subclasses (given by value),
``tuple[float, ...]`` / ``tuple[int, ...]`` (optionally with a fixed length in
metadata ``len``), nested dataclasses, ``tuple[SomeDataclass, ...]`` (arrays of
tables) and ``X | None`` for optional sections. Unknown keys are errors, so is
a missing key without a default.

Bounds in ``metadata`` (applied to a number, or to every element of a tuple):
``gt``, ``ge``, ``lt``, ``le``; ``len`` fixes a tuple's length, ``min_len`` its
minimum. Cross-field rules go in the dataclass's ``__post_init__`` and raise
:class:`ConfigValueError` naming the offending key relative to the dataclass.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import tomllib
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")

__all__ = [
    "ConfigError",
    "ConfigValueError",
    "bounded",
    "load_toml",
    "parse_config",
]


class ConfigError(ValueError):
    """A configuration file is unreadable, malformed or physically impossible."""

    def __init__(self, source: str, key: str, why: str) -> None:
        self.source = source
        self.key = key
        self.why = why
        where = f"{source}: {key}" if key else source
        super().__init__(f"{where}: {why}")

    def __reduce__(self) -> tuple[type[ConfigError], tuple[str, str, str]]:
        # picklable with its own arguments (a process pool sends it back to its parent)
        return (type(self), (self.source, self.key, self.why))


class ConfigValueError(ValueError):
    """Raised by a dataclass's ``__post_init__``: ``key`` is relative to that dataclass."""

    def __init__(self, key: str, why: str) -> None:
        self.key = key
        self.why = why
        super().__init__(f"{key}: {why}")


def bounded(
    default: Any = dataclasses.MISSING,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    length: int | None = None,
    min_len: int | None = None,
) -> Any:
    """A dataclass field with bounds checked by the loader."""
    meta: dict[str, Any] = {}
    for name, value in (("gt", gt), ("ge", ge), ("lt", lt), ("le", le)):
        if value is not None:
            meta[name] = value
    if length is not None:
        meta["len"] = length
    if min_len is not None:
        meta["min_len"] = min_len
    if default is dataclasses.MISSING:
        return dataclasses.field(metadata=meta)
    if isinstance(default, list | dict):
        raise TypeError("mutable default")
    return dataclasses.field(default=default, metadata=meta)


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file; any failure becomes a :class:`ConfigError` naming the file."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ConfigError(str(p), "", f"cannot read: {exc.strerror or exc}") from None
    try:
        return tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ConfigError(str(p), "", f"not UTF-8 text ({exc.reason})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(p), "", f"not valid TOML: {exc}") from None


def parse_config(cls: type[T], table: Mapping[str, Any], source: str, prefix: str = "") -> T:
    """Build the frozen dataclass ``cls`` from a TOML table, or raise ConfigError."""
    return _Parser(source).parse_dataclass(cls, table, prefix)


def _join(prefix: str, key: str) -> str:
    return f"{prefix}.{key}" if prefix else key


def _type_name(value: Any) -> str:
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "float"
    if isinstance(value, str):
        return "string"
    if isinstance(value, list):
        return "array"
    if isinstance(value, dict):
        return "table"
    return type(value).__name__


_SCHEMAS: dict[type, tuple[dict[str, Any], dict[str, dataclasses.Field[Any]]]] = {}


def _schema(cls: type) -> tuple[dict[str, Any], dict[str, dataclasses.Field[Any]]]:
    """A schema class's resolved type hints and its fields, once per class (resolving the
    hints is most of a parse's cost; a campaign worker parses a scenario per episode)."""
    got = _SCHEMAS.get(cls)
    if got is None:
        fields = {f.name: f for f in dataclasses.fields(cls)}
        got = _SCHEMAS[cls] = (typing.get_type_hints(cls), fields)
    return got


class _Parser:
    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, why: str) -> ConfigError:
        return ConfigError(self.source, key, why)

    def parse_dataclass(self, cls: type[T], table: Any, prefix: str) -> T:
        if not isinstance(table, Mapping):
            raise self.fail(prefix, f"expected a table, got {_type_name(table)}")
        hints, fields = _schema(cls)
        unknown = sorted(set(table) - set(fields))
        if unknown:
            known = ", ".join(sorted(fields))
            raise self.fail(
                _join(prefix, unknown[0]), f"unknown key (this table takes: {known})"
            )
        kwargs: dict[str, Any] = {}
        for name, f in fields.items():
            key = _join(prefix, name)
            if name not in table:
                if (
                    f.default is dataclasses.MISSING
                    and f.default_factory is dataclasses.MISSING
                ):
                    raise self.fail(key, "missing key")
                continue
            kwargs[name] = self.parse_value(hints[name], table[name], key, f.metadata)
        try:
            return cls(**kwargs)
        except ConfigValueError as exc:
            raise self.fail(_join(prefix, exc.key), exc.why) from None
        except (ValueError, TypeError) as exc:  # a schema class's own validation
            raise self.fail(prefix, str(exc)) from None

    def parse_value(self, tp: Any, value: Any, key: str, meta: Mapping[str, Any]) -> Any:
        origin = typing.get_origin(tp)
        if origin in (types.UnionType, typing.Union):
            args = [a for a in typing.get_args(tp) if a is not type(None)]
            if len(args) != 1:
                raise TypeError(f"unsupported union {tp}")
            return self.parse_value(args[0], value, key, meta)
        if origin is tuple:
            return self.parse_tuple(tp, value, key, meta)
        if dataclasses.is_dataclass(tp):
            return self.parse_dataclass(tp, value, key)  # type: ignore[arg-type]
        if isinstance(tp, type) and issubclass(tp, enum.Enum):
            allowed = [m.value for m in tp]
            if isinstance(value, str):
                for m in tp:
                    if m.value == value:
                        return m
            raise self.fail(key, f"must be one of {allowed} (got {value!r})")
        if tp is bool:
            if not isinstance(value, bool):
                raise self.fail(key, f"expected a boolean, got {_type_name(value)}")
            return value
        if tp is int:
            if isinstance(value, bool) or not isinstance(value, int):
                raise self.fail(key, f"expected an integer, got {_type_name(value)}")
            self.check_bounds(value, key, meta)
            return value
        if tp is float:
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise self.fail(key, f"expected a number, got {_type_name(value)}")
            v = float(value)
            if not math.isfinite(v):
                raise self.fail(key, f"must be finite (got {value})")
            self.check_bounds(v, key, meta)
            return v
        if tp is str:
            if not isinstance(value, str):
                raise self.fail(key, f"expected a string, got {_type_name(value)}")
            return value
        if tp is Path:
            if not isinstance(value, str):
                raise self.fail(key, f"expected a path string, got {_type_name(value)}")
            return Path(value)
        raise TypeError(f"unsupported config type {tp!r} for {key}")

    def parse_tuple(self, tp: Any, value: Any, key: str, meta: Mapping[str, Any]) -> Any:
        if not isinstance(value, list):
            raise self.fail(key, f"expected an array, got {_type_name(value)}")
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            elem = args[0]
            n = meta.get("len")
            if n is not None and len(value) != n:
                raise self.fail(key, f"expected {n} elements, got {len(value)}")
            if len(value) < meta.get("min_len", 0):
                raise self.fail(key, f"expected at least {meta['min_len']} elements")
            elem_meta = {k: v for k, v in meta.items() if k not in ("len", "min_len")}
            return tuple(
                self.parse_value(elem, v, f"{key}[{i}]", elem_meta) for i, v in enumerate(value)
            )
        if len(value) != len(args):
            raise self.fail(key, f"expected {len(args)} elements, got {len(value)}")
        return tuple(
            self.parse_value(a, v, f"{key}[{i}]", meta)
            for i, (a, v) in enumerate(zip(args, value, strict=True))
        )

    def check_bounds(self, v: float, key: str, meta: Mapping[str, Any]) -> None:
        if "gt" in meta and not v > meta["gt"]:
            raise self.fail(key, f"must be > {meta['gt']} (got {v})")
        if "ge" in meta and not v >= meta["ge"]:
            raise self.fail(key, f"must be >= {meta['ge']} (got {v})")
        if "lt" in meta and not v < meta["lt"]:
            raise self.fail(key, f"must be < {meta['lt']} (got {v})")
        if "le" in meta and not v <= meta["le"]:
            raise self.fail(key, f"must be <= {meta['le']} (got {v})")
