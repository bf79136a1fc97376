"""Configuration: the only reader of YAML in rtctl.

``load(path=None)`` returns the built-in default rig (the paper's Table 1 plus the defaults of the
notes) with the file at ``path`` merged over it key by key. Errors raise :class:`ConfigError`
naming the key path and the allowed range. ``discover(path)`` says which file a client command
(``rtctl status`` and the other control-socket commands) uses when it is given no ``--config``.
"""

from __future__ import annotations

import copy
import functools
import os
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from .loader import ConfigError, build, merge
from .schema import (
    ControlConfig,
    FkConfig,
    GeometryConfig,
    HydraulicsConfig,
    LegsConfig,
    PdgcConfig,
    PidConfig,
    PlatformConfig,
    RigConfig,
    SensorsConfig,
    SimConfig,
    ValveConfig,
)

__all__ = [
    "ConfigError", "RigConfig", "load", "load_dict", "default_dict", "discover", "ENV_VAR", "SYSTEM_PATH", "ControlConfig", "FkConfig",
    "GeometryConfig", "HydraulicsConfig", "LegsConfig", "PdgcConfig", "PidConfig", "PlatformConfig",
    "SensorsConfig", "SimConfig", "ValveConfig",
]


ENV_VAR = "RTCTL_CONFIG"
SYSTEM_PATH = Path("/etc/rtctl/rig.yaml")   # where deploy/INSTALL.md installs the rig's config


def discover(explicit: str | Path | None = None) -> tuple[Path | None, str]:
    """(path, where it came from) of the config file to use: ``explicit`` (a ``--config``), else
    ``$RTCTL_CONFIG`` when set and not empty, else :data:`SYSTEM_PATH` when it exists, else
    ``(None, "built-in default")``. A named file that does not exist is not skipped: :func:`load`
    then refuses it."""
    if explicit:
        return Path(explicit), "--config"
    env = os.environ.get(ENV_VAR, "")
    if env:
        return Path(env), f"${ENV_VAR}"
    if SYSTEM_PATH.is_file():
        return SYSTEM_PATH, str(SYSTEM_PATH)
    return None, "built-in default"


# libyaml's parser where PyYAML was built with it (~10x faster; the same marks and constructors)
_SafeLoaderBase = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class _Loader(_SafeLoaderBase):  # type: ignore[valid-type,misc]
    """PyYAML's safe loader, refusing a key given twice and reporting a bad scalar as a YAML error.

    PyYAML keeps the last of duplicate keys (the first value would be ignored silently) and lets a
    scalar its constructors cannot convert (``!!int x``, 5000 digits, month 13) raise ValueError.
    """

    def construct_object(self, node: yaml.Node, deep: bool = False) -> Any:
        try:
            return super().construct_object(node, deep)
        except (ValueError, OverflowError, TypeError) as exc:
            raise yaml.constructor.ConstructorError(
                None, None, f"cannot read the value {str(node.value)[:40]!r}: {str(exc)[:80]}", node.start_mark) from exc

    def construct_mapping(self, node: yaml.Node, deep: bool = False) -> Any:
        if isinstance(node, yaml.MappingNode):
            seen: dict[Any, yaml.Node] = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=deep)
                try:
                    first = seen.setdefault(key, key_node)
                except TypeError:
                    continue  # an unhashable key: the base class refuses it
                if first is not key_node:
                    raise yaml.constructor.ConstructorError(
                        "while reading a mapping", node.start_mark,
                        f"key {key!r} given twice (first at line {first.start_mark.line + 1})", key_node.start_mark)
        return super().construct_mapping(node, deep)


def _read_yaml(text: str, source: str) -> Any:
    try:
        return yaml.load(text, Loader=_Loader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        raise ConfigError("", f"{source}: not valid YAML{where}: {getattr(exc, 'problem', exc)}") from exc


@functools.lru_cache(maxsize=1)
def _default_parsed() -> dict[str, Any]:
    text = resources.files("rtctl").joinpath("defaults/rig.yaml").read_text(encoding="utf-8")
    return _read_yaml(text, "built-in rig.yaml")


def default_dict() -> dict[str, Any]:
    """The built-in default configuration as a plain mapping (a fresh copy; parsed once)."""
    return copy.deepcopy(_default_parsed())


def load_dict(override: dict[str, Any] | None = None) -> RigConfig:
    """Build a config from the default with ``override`` (a mapping like a YAML file) merged over."""
    data = default_dict()
    if override:
        if not isinstance(override, dict):
            raise ConfigError("", "a config file must be a mapping of sections")
        data = merge(data, override)
    return build(RigConfig, data)


def load(path: str | Path | None = None) -> RigConfig:
    """Load the rig config: the built-in default, with the YAML file at ``path`` merged over it."""
    if path is None:
        return load_dict(None)
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError("", f"cannot read config file {p}: {exc.strerror or exc}") from exc
    override = _read_yaml(text, str(p))
    if override is None:
        override = {}
    if not isinstance(override, dict):
        raise ConfigError("", f"{p}: a config file must be a mapping of sections, got {type(override).__name__}")
    return load_dict(override)
