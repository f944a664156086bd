"""A small declarative schema: dataclass fields that carry their unit, range and meaning.

Every setting of the package (experiment YAML, ``--set`` overrides, ROS parameters) is a field of
a dataclass declared with :func:`setting`. :func:`build` validates a plain mapping against such a
class once, with errors that name the dotted key and the bad value, and :func:`describe` lists the
fields for the README and for ROS parameter descriptors.
"""

from __future__ import annotations

import dataclasses
import math
import re
import types
import typing
from dataclasses import MISSING, dataclass
from typing import Any, Iterator, Mapping, Sequence

REQUIRED = MISSING


class ConfigError(ValueError):
    """A configuration value that cannot be used; the message names the key."""


def setting(default: Any = MISSING, *, doc: str = "", unit: str = "", lo: float | None = None,
            hi: float | None = None, lo_open: bool = False, length: int | None = None,
            choices: Sequence[Any] | None = None, live: bool = False) -> Any:
    """A dataclass field with validation metadata.

    ``lo``/``hi`` bound numbers (and each element of a number list); ``lo_open`` makes the lower
    bound strict; ``length`` fixes a list's size; ``live`` marks settings that are safe to change
    while a controller runs (gains, weights).
    """
    meta = dict(doc=doc, unit=unit, lo=lo, hi=hi, lo_open=lo_open, length=length,
                choices=tuple(choices) if choices is not None else None, live=live)
    if isinstance(default, (list, dict)):
        value = default
        return dataclasses.field(default_factory=lambda: type(value)(value), metadata=meta)
    if default is MISSING:
        return dataclasses.field(metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _fail(key: str, expected: str, value: Any) -> ConfigError:
    return ConfigError(f"{key}: expected {expected}, got {_show(value)}")


_YAML11_FLOAT = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+$")


def _number(key: str, value: Any, kind: type, meta: Mapping[str, Any]) -> float | int:
    # YAML 1.1 reads 1e-6 (no dot) as a string; users mean the number.
    if isinstance(value, str) and _YAML11_FLOAT.match(value.strip()):
        value = float(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _fail(key, "an integer" if kind is int else "a number", value)
    if kind is int and not float(value).is_integer():
        raise _fail(key, "an integer", value)
    v = kind(value)
    if isinstance(v, float) and not math.isfinite(v):
        raise _fail(key, "a finite number", value)
    lo, hi = meta.get("lo"), meta.get("hi")
    unit = f" {meta['unit']}" if meta.get("unit") else ""
    if lo is not None and (v < lo or (meta.get("lo_open") and v == lo)):
        rel = ">" if meta.get("lo_open") else ">="
        raise _fail(key, f"a value {rel} {lo}{unit}", value)
    if hi is not None and v > hi:
        raise _fail(key, f"a value <= {hi}{unit}", value)
    return v


def _convert(key: str, tp: Any, value: Any, meta: Mapping[str, Any]) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        rest = [a for a in args if a is not type(None)]
        return _convert(key, rest[0], value, meta)
    if tp is Any:
        return value
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise _fail(key, "a mapping", value)
        return build(tp, value, key)
    if tp is bool:
        if not isinstance(value, bool):
            raise _fail(key, "true or false", value)
        return value
    if tp in (int, float):
        return _number(key, value, tp, meta)
    if tp is str:
        if not isinstance(value, str):
            raise _fail(key, "a string", value)
        choices = meta.get("choices")
        if choices and value not in choices:
            raise _fail(key, "one of " + ", ".join(map(str, choices)), value)
        return value
    if origin in (list, tuple):
        if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Sequence):
            raise _fail(key, "a list", value)
        n = meta.get("length")
        if n is not None and len(value) != n:
            raise _fail(key, f"a list of {n} values", value)
        inner = args[0] if args else Any
        out = [_convert(f"{key}[{i}]", inner, v, meta) for i, v in enumerate(value)]
        return tuple(out) if origin is tuple else out
    if origin is dict or tp is dict:
        if not isinstance(value, Mapping):
            raise _fail(key, "a mapping", value)
        return dict(value)
    raise TypeError(f"{key}: unsupported schema type {tp!r}")


def build(cls: type, data: Mapping[str, Any] | None, where: str = "") -> Any:
    """Validate ``data`` against dataclass ``cls``; unknown keys and bad values raise ConfigError."""
    data = dict(data or {})
    hints = typing.get_type_hints(cls)
    kwargs = {}
    names = set()
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        names.add(f.name)
        key = f"{where}.{f.name}" if where else f.name
        if f.name in data:
            kwargs[f.name] = _convert(key, hints[f.name], data[f.name], f.metadata)
        elif f.default is MISSING and f.default_factory is MISSING:  # type: ignore[misc]
            raise ConfigError(f"{key}: required setting is missing")
    unknown = sorted(set(data) - names)
    if unknown:
        prefix = f"{where}." if where else ""
        raise ConfigError(f"{prefix}{unknown[0]}: unknown setting (known: {', '.join(sorted(names))})")
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except ValueError as exc:  # __post_init__ checks phrase their own key
        raise ConfigError(str(exc)) from None


def to_dict(obj: Any) -> Any:
    """Plain YAML-ready data from a validated dataclass tree."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj) if f.init}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj


@dataclass(frozen=True)
class FieldInfo:
    key: str
    type_name: str
    default: Any
    doc: str
    unit: str
    lo: float | None
    hi: float | None
    choices: tuple | None
    lo_open: bool
    live: bool


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        rest = [a for a in args if a is not type(None)]
        return _type_name(rest[0]) + " or null"
    if origin in (list, tuple):
        return f"list of {_type_name(args[0]) if args else 'any'}"
    return getattr(tp, "__name__", str(tp))


def describe(cls: type, where: str = "") -> Iterator[FieldInfo]:
    """Flatten a schema into dotted keys, nested dataclasses included."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        key = f"{where}.{f.name}" if where else f.name
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            yield from describe(tp, key)
            continue
        if f.default is not MISSING:
            default = f.default
        elif f.default_factory is not MISSING:  # type: ignore[misc]
            default = f.default_factory()  # type: ignore[misc]
        else:
            default = REQUIRED
        m = f.metadata
        yield FieldInfo(key, _type_name(tp), default, m.get("doc", ""), m.get("unit", ""),
                        m.get("lo"), m.get("hi"), m.get("choices"), bool(m.get("lo_open")),
                        bool(m.get("live")))
