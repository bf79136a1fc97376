"""The configuration reference, generated from the schema: every key with its type, default, unit,
range and meaning, as Klipper's Config_Reference lists them.

``python -m rtctl.config.reference --out docs/config-reference.md`` writes it; a test fails when the
committed file differs from what this writes. Meanings, units and bounds live only in
rtctl/config/schema.py (each field's ``num``/``choice``/``opt`` metadata, each section's docstring);
defaults only in rtctl/defaults/rig.yaml.
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import sys
import types
import typing
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Literal, Union

from . import load
from .loader import range_text
from .schema import RigConfig

__all__ = ["Entry", "entries", "markdown", "main", "COMMAND"]

COMMAND = "python -m rtctl.config.reference --out docs/config-reference.md"


@dataclasses.dataclass(frozen=True)
class Entry:
    """One key of the reference; ``section`` is the dotted path of its section ("" at the top)."""

    section: str
    key: str
    kind: str
    default: str
    unit: str
    range: str
    doc: str


def _kind(hint: Any, meta: dict[str, Any]) -> str:
    origin = typing.get_origin(hint)
    if origin in (Union, types.UnionType):
        inner = [a for a in typing.get_args(hint) if a is not type(None)][0]
        return f"{_kind(inner, meta)} or null"
    if origin is Literal:
        return "one of " + ", ".join(map(str, typing.get_args(hint)))
    if origin is tuple:
        inner = typing.get_args(hint)[0]
        n = meta.get("length")
        count = f"{n} " if n else ""
        if typing.get_origin(inner) is tuple:
            return f"list of {count}lists of numbers"
        return f"list of {count}{'integers' if inner is int else 'numbers'}"
    if meta.get("choices"):
        return "one of " + ", ".join(meta["choices"])
    return {float: "number", int: "integer", bool: "true or false", str: "string"}.get(hint, str(hint))


def _value(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (tuple, list)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return str(v)


def _section_doc(cls: type) -> str:
    doc = inspect.getdoc(cls) or ""
    return " ".join(doc.split("\n\n")[0].split())


def entries(cls: type = RigConfig, value: Any = None, prefix: str = "") -> Iterator[Entry | tuple[str, str]]:
    """Walk the schema in order: a ``(section, doc)`` pair opens each section, then its keys."""
    value = load() if value is None else value
    yield prefix, _section_doc(cls)
    hints = typing.get_type_hints(cls)
    subsections = []
    for f in dataclasses.fields(cls):
        path = f"{prefix}.{f.name}" if prefix else f.name
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint):
            subsections.append((hint, getattr(value, f.name), path))
            continue
        meta = dict(f.metadata)
        has_range = meta.get("lo") is not None or meta.get("hi") is not None
        yield Entry(prefix, path, _kind(hint, meta), _value(getattr(value, f.name)), meta.get("unit", ""),
                    range_text(meta) if has_range else "", meta.get("doc", ""))
    for hint, sub, path in subsections:
        yield from entries(hint, sub, path)


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def markdown() -> str:
    """The whole reference as Markdown."""
    out = [
        "# Configuration reference",
        "",
        f"Generated from `rtctl/config/schema.py` by `{COMMAND}`: do not edit by hand. "
        "A config file gives only what differs from the built-in rig (`rtctl/defaults/rig.yaml`, whose values "
        "are the defaults below); it is merged over it key by key, unknown keys are rejected, and each value is "
        "checked against its range (`[a, b]` closed, `(a, b)` open; for a list, each element). Checks that "
        "involve several keys (the stroke inside the transducer range, `block_s` at most `measure_s`, ...) "
        "name their key when they fail. `rtctl check-config FILE` runs them all.",
    ]
    for item in entries():
        if isinstance(item, tuple):
            section, doc = item
            out += ["", f"## `{section}`" if section else "## Top level", ""]
            if doc:
                out += [doc, ""]
            out += ["| key | type | default | unit | range | meaning |", "| --- | --- | --- | --- | --- | --- |"]
            continue
        e = item
        out.append(f"| `{e.key}` | {_cell(e.kind)} | `{_cell(e.default)}` | {_cell(e.unit)} | {_cell(e.range)} | "
                   f"{_cell(e.doc)} |")
    return "\n".join(out) + "\n"


def undocumented() -> list[str]:
    """Keys whose schema field has no ``doc``."""
    return [e.key for e in entries() if isinstance(e, Entry) and not e.doc.strip()]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m rtctl.config.reference", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", metavar="FILE", help="file to write (default: stdout)")
    args = p.parse_args(argv)
    missing = undocumented()
    if missing:
        print(f"error: no doc= in rtctl/config/schema.py for: {', '.join(missing)}", file=sys.stderr)
        return 2
    text = markdown()
    if args.out:
        Path(args.out).write_text(text, encoding="utf-8")
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
