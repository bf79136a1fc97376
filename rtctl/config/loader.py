"""Generic, schema-driven reader of YAML into frozen dataclasses.

Every option is read once, with its type and bounds, in the manner of Klipper's config reader:
an error names the key path (``valve.rated_current_ma``) and the allowed range; unknown keys are
rejected. Bounds, unit and meaning (``doc``) live in each dataclass field's metadata (see :func:`num`,
:func:`choice`, :func:`opt`); docs/config-reference.md is generated from them.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from typing import Any, Literal, Union, get_args, get_origin

__all__ = ["ConfigError", "num", "choice", "opt", "build", "merge", "range_text"]


class ConfigError(ValueError):
    """A configuration value is missing, unknown, of the wrong type or out of range.

    ``key`` is the dotted key path (``""`` for the whole document).
    """

    def __init__(self, key: str, message: str) -> None:
        self.key = key
        super().__init__(f"{key}: {message}" if key else message)


def num(
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    length: int | None = None,
    unit: str = "",
    doc: str = "",
) -> Any:
    """A dataclass field holding a number (or a fixed-length tuple of numbers) within bounds;
    ``doc``: what it means, for the config reference."""
    return dataclasses.field(
        metadata={"lo": lo, "hi": hi, "lo_open": lo_open, "hi_open": hi_open, "length": length, "unit": unit,
                  "doc": doc}
    )


def choice(*options: str, doc: str = "") -> Any:
    """A dataclass field holding one of the given strings."""
    return dataclasses.field(metadata={"choices": options, "doc": doc})


def opt(doc: str) -> Any:
    """A dataclass field with no bounds (a flag, a free string or path): only its meaning."""
    return dataclasses.field(metadata={"doc": doc})


def range_text(meta: dict[str, Any]) -> str:
    """The allowed range of a :func:`num` field without its unit, e.g. ``(0, 200]``."""
    return _range_text({**meta, "unit": ""})


def _range_text(meta: dict[str, Any]) -> str:
    lo, hi = meta.get("lo"), meta.get("hi")
    unit = f" {meta['unit']}" if meta.get("unit") else ""
    left = "(" if meta.get("lo_open") else "["
    right = ")" if meta.get("hi_open") else "]"
    lo_s = "-inf" if lo is None else f"{lo:g}"
    hi_s = "inf" if hi is None else f"{hi:g}"
    return f"{left}{lo_s}, {hi_s}{right}{unit}"


def _check_number(key: str, value: Any, kind: type, meta: dict[str, Any]) -> float | int:
    if isinstance(value, str):
        # PyYAML follows YAML 1.1, which reads 21.0e6 (no sign in the exponent) as a string.
        try:
            value = float(value)
        except ValueError:
            pass
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(key, f"expected a number, got {type(value).__name__} {value!r}")
    if isinstance(value, int) and abs(value) >= 1 << 64:  # YAML: 400 digits; no float holds it, no bound is that far
        raise ConfigError(key, f"an integer of {value.bit_length()} bits is out of range; allowed range "
                               f"{_range_text(meta)}")
    if kind is int:
        if isinstance(value, float) and not value.is_integer():
            raise ConfigError(key, f"expected an integer, got {value!r}")
        value = int(value)
    else:
        value = float(value)
    if not math.isfinite(value):
        raise ConfigError(key, f"must be finite, got {value!r}; allowed range {_range_text(meta)}")
    lo, hi = meta.get("lo"), meta.get("hi")
    bad = (
        (lo is not None and (value < lo or (meta.get("lo_open") and value == lo)))
        or (hi is not None and (value > hi or (meta.get("hi_open") and value == hi)))
    )
    if bad:
        raise ConfigError(key, f"{value!r} is out of range; allowed range {_range_text(meta)}")
    return value


def _convert(key: str, value: Any, hint: Any, meta: dict[str, Any]) -> Any:
    origin = get_origin(hint)
    if origin in (Union, types.UnionType):
        args = [a for a in get_args(hint) if a is not type(None)]
        if value is None:
            if type(None) in get_args(hint):
                return None
            raise ConfigError(key, "must not be null")
        return _convert(key, value, args[0], meta)
    if value is None:
        raise ConfigError(key, "must not be null")
    if dataclasses.is_dataclass(hint):
        return build(hint, value, key)
    if origin is Literal:
        if value not in get_args(hint):
            raise ConfigError(key, f"{value!r} is not one of {', '.join(map(repr, get_args(hint)))}")
        return value
    if origin is tuple:
        args = get_args(hint)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(key, f"expected a list, got {type(value).__name__} {value!r}")
        length = meta.get("length")
        if length is not None and len(value) != length:
            raise ConfigError(key, f"expected {length} values, got {len(value)}")
        inner = args[0]
        inner_meta = {**meta, "length": None} if get_origin(inner) is tuple else meta
        return tuple(_convert(f"{key}[{i}]", v, inner, inner_meta) for i, v in enumerate(value))
    if hint in (float, int):
        return _check_number(key, value, hint, meta)
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(key, f"expected true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(key, f"expected a string, got {type(value).__name__} {value!r}")
        choices = meta.get("choices")
        if choices and value not in choices:
            raise ConfigError(key, f"{value!r} is not one of {', '.join(choices)}")
        return value
    raise TypeError(f"{key}: unsupported schema type {hint!r}")  # a bug in the schema, not in input


def _key_text(key: Any) -> str:
    """A key as an error names it: itself if a plain word, else quoted (``''``, ``1``, ``None``)."""
    return key if isinstance(key, str) and key.isidentifier() else repr(key)


def build(cls: type, data: Any, prefix: str = "") -> Any:
    """Build dataclass ``cls`` from mapping ``data``; every field required, unknown keys rejected."""
    where = prefix or "the top level"
    if not isinstance(data, dict):
        raise ConfigError(prefix, f"expected a mapping of options at {where}, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields), key=_key_text)
    if unknown:
        path = f"{prefix}.{_key_text(unknown[0])}" if prefix else _key_text(unknown[0])
        raise ConfigError(path, f"unknown key (known keys at {where}: {', '.join(fields)})")
    values = {}
    for name, f in fields.items():
        path = f"{prefix}.{name}" if prefix else name
        if name not in data:
            raise ConfigError(path, "missing key")
        values[name] = _convert(path, data[name], hints[name], dict(f.metadata))
    obj = cls(**values)
    check = getattr(obj, "validate", None)
    if check is not None:
        check(prefix)
    return obj


def merge(base: Any, override: Any, prefix: str = "") -> Any:
    """Merge ``override`` over ``base`` key by key; mappings merge, anything else replaces.

    Keys that ``base`` lacks are kept, so that :func:`build` rejects them with their full path.
    """
    if isinstance(base, dict) and isinstance(override, dict):
        out = dict(base)
        for k, v in override.items():
            out[k] = merge(base[k], v, f"{prefix}.{k}" if prefix else str(k)) if k in base else v
        return out
    return override
