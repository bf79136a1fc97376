"""The calibration file: servovalve nulls (and length-transducer zeros) of one rig, in YAML.

``rtctl calibrate`` writes it (:func:`save_calibration`); ``rtctl run`` reads it
(:func:`load_calibration`) and, through :func:`calibration_for_run`, refuses to engage a
non-simulated backend without a valid one unless ``--allow-uncalibrated`` is given.

Format (schema version 1; every key required unless marked optional, unknown keys rejected)::

    schema_version: 1
    kind: rtctl-valve-null-calibration
    rig_id: paper-rig                      # must equal the config's rig_id
    created_utc: '2026-12-13T07:30:00Z'    # ISO 8601 with a time zone
    valve_null_ma: [6 floats]              # current of zero valve flow, per valve, mA
    valve_null_uncertainty_ma: [6 floats]  # expanded uncertainty (k = 2, ~95 %), mA, >= 0
    leakage_m3_per_s_pa: [6 floats] | null # identified C_te (+ K_c) per leg (optional: null)
    length_offsets_m: [6 floats] | null    # measured minus true leg length, m (null: not measured)
    length_offsets_uncertainty_m: [6 floats] | null
    method: str                            # free text: how the values were found
    backend: str                           # which backend they were measured on

Errors are :class:`CalibrationError` (a :class:`rtctl.config.ConfigError`, so the CLI exits 2
with one line) naming the file and the field (``valve_null_ma[3]``).
"""

from __future__ import annotations

import datetime as _dt
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from rtctl.config import ConfigError, RigConfig

__all__ = [
    "SCHEMA_VERSION", "KIND", "Calibration", "CalibrationError", "load_calibration",
    "save_calibration", "parse_calibration", "calibration_for_run",
]

SCHEMA_VERSION = 1
KIND = "rtctl-valve-null-calibration"
# A file "from the future" by more than this is refused (clock skew between machines is allowed).
FUTURE_SLACK_S = 300.0

_REQUIRED = ("schema_version", "kind", "rig_id", "created_utc", "valve_null_ma",
             "valve_null_uncertainty_ma", "method", "backend")
_OPTIONAL = ("leakage_m3_per_s_pa", "length_offsets_m", "length_offsets_uncertainty_m")


class CalibrationError(ConfigError):
    """A calibration file is missing, malformed, for another rig, or too old.

    ``key`` is the field inside the file (``valve_null_ma[3]``), ``""`` for the whole file.
    """

    def __init__(self, path: str | Path | None, key: str, message: str) -> None:
        self.path = None if path is None else str(path)
        where = f"calibration file {self.path}" if self.path else "calibration"
        ConfigError.__init__(self, key, message)
        self.args = (f"{where}: {key}: {message}" if key else f"{where}: {message}",)

    def __str__(self) -> str:
        return self.args[0]


@dataclass(frozen=True)
class Calibration:
    """One rig's calibration. Arrays are float64 of length 6, in leg order."""

    rig_id: str
    created_utc: _dt.datetime
    valve_null_ma: np.ndarray
    valve_null_uncertainty_ma: np.ndarray
    method: str
    backend: str
    leakage_m3_per_s_pa: np.ndarray | None = None
    length_offsets_m: np.ndarray | None = None
    length_offsets_uncertainty_m: np.ndarray | None = None

    def age_s(self, now: _dt.datetime | None = None) -> float:
        """Seconds since the calibration was made (negative if it claims to be from the future)."""
        now = now or _dt.datetime.now(_dt.timezone.utc)
        return (now - self.created_utc).total_seconds()

    def correct_lengths(self, measured_lengths_m: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Measured leg lengths with the transducer zero offsets removed (a copy unless ``out``)."""
        if out is None:
            out = np.array(measured_lengths_m, dtype=float)
        else:
            out[:] = measured_lengths_m
        if self.length_offsets_m is not None:
            out -= self.length_offsets_m
        return out

    def to_dict(self) -> dict[str, Any]:
        """The YAML document of this calibration (plain Python types)."""
        def lst(a: np.ndarray | None) -> list[float] | None:
            return None if a is None else [float(v) for v in a]

        return {
            "schema_version": SCHEMA_VERSION,
            "kind": KIND,
            "rig_id": self.rig_id,
            "created_utc": self.created_utc.astimezone(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ"),
            "valve_null_ma": lst(self.valve_null_ma),
            "valve_null_uncertainty_ma": lst(self.valve_null_uncertainty_ma),
            "leakage_m3_per_s_pa": lst(self.leakage_m3_per_s_pa),
            "length_offsets_m": lst(self.length_offsets_m),
            "length_offsets_uncertainty_m": lst(self.length_offsets_uncertainty_m),
            "method": self.method,
            "backend": self.backend,
        }


def save_calibration(cal: Calibration, path: str | Path) -> Path:
    """Write ``cal`` as YAML to ``path`` atomically (temporary file, then rename); returns the path."""
    p = Path(path)
    text = ("# rtctl valve null calibration (rtctl calibrate). Currents in mA, lengths in m;\n"
            "# uncertainties are expanded (k = 2).\n"
            + yaml.safe_dump(cal.to_dict(), sort_keys=False, default_flow_style=None, width=120))
    tmp = p.with_name(p.name + ".tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(p)
    except OSError as exc:
        raise CalibrationError(p, "", f"cannot write: {exc.strerror or exc}") from exc
    return p


def _vector(path: Path | None, data: dict[str, Any], key: str, *, lo: float, hi: float, unit: str,
            optional: bool = False) -> np.ndarray | None:
    value = data.get(key)
    if value is None:
        if optional:
            return None
        raise CalibrationError(path, key, "must not be null")
    if not isinstance(value, (list, tuple)):
        raise CalibrationError(path, key, f"expected a list of 6 numbers, got {type(value).__name__} {value!r}")
    if len(value) != 6:
        raise CalibrationError(path, key, f"expected 6 values (one per leg), got {len(value)}")
    out = np.empty(6)
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise CalibrationError(path, f"{key}[{i}]", f"expected a number, got {type(v).__name__} {v!r}")
        if not math.isfinite(v):
            raise CalibrationError(path, f"{key}[{i}]", f"must be finite, got {v!r}")
        if not lo <= v <= hi:
            raise CalibrationError(path, f"{key}[{i}]", f"{v!r} is out of range; allowed range [{lo:g}, {hi:g}] {unit}")
        out[i] = float(v)
    return out


def _timestamp(path: Path | None, value: Any) -> _dt.datetime:
    if isinstance(value, _dt.datetime):  # YAML may already have parsed an unquoted timestamp
        stamp = value
    elif isinstance(value, str):
        try:
            stamp = _dt.datetime.fromisoformat(value.replace("Z", "+00:00"))
        except ValueError:
            raise CalibrationError(path, "created_utc", f"not an ISO 8601 time: {value!r}") from None
    else:
        raise CalibrationError(path, "created_utc", f"expected an ISO 8601 time string, got {type(value).__name__}")
    if stamp.tzinfo is None:
        raise CalibrationError(path, "created_utc", f"{value!r} has no time zone (write it in UTC, ending in Z)")
    return stamp.astimezone(_dt.timezone.utc)


def parse_calibration(data: Any, config: RigConfig, *, path: str | Path | None = None,
                      max_age_s: float | None = None, now: _dt.datetime | None = None) -> Calibration:
    """Check a calibration document (already read from YAML) against ``config``.

    ``max_age_s`` defaults to ``config.calibration.max_age_s``; ``now`` to the current UTC time.
    Raises :class:`CalibrationError` naming the field on any problem.
    """
    p = None if path is None else Path(path)
    if not isinstance(data, dict):
        raise CalibrationError(p, "", f"expected a mapping of fields, got {type(data).__name__}")
    unknown = sorted(set(map(str, data)) - set(_REQUIRED) - set(_OPTIONAL))
    if unknown:
        raise CalibrationError(p, unknown[0], f"unknown field (known: {', '.join(_REQUIRED + _OPTIONAL)})")
    for key in _REQUIRED:
        if key not in data:
            raise CalibrationError(p, key, "missing field")
    version = data["schema_version"]
    if isinstance(version, bool) or version != SCHEMA_VERSION:
        raise CalibrationError(p, "schema_version", f"{version!r} is not supported (this rtctl reads version {SCHEMA_VERSION})")
    if data["kind"] != KIND:
        raise CalibrationError(p, "kind", f"{data['kind']!r} is not {KIND!r}: not a valve null calibration")
    for key in ("rig_id", "method", "backend"):
        if not isinstance(data[key], str):
            raise CalibrationError(p, key, f"expected a string, got {type(data[key]).__name__} {data[key]!r}")
    if data["rig_id"] != config.rig_id:
        raise CalibrationError(p, "rig_id", f"the file is for rig {data['rig_id']!r}, but the config is rig {config.rig_id!r}")
    created = _timestamp(p, data["created_utc"])

    rated = config.valve.rated_current_ma
    nulls = _vector(p, data, "valve_null_ma", lo=-rated, hi=rated, unit="mA")
    unc = _vector(p, data, "valve_null_uncertainty_ma", lo=0.0, hi=rated, unit="mA")
    leak = _vector(p, data, "leakage_m3_per_s_pa", lo=0.0, hi=1e-9, unit="m³/(s·Pa)", optional=True)
    stroke = config.geometry.stroke_max_m - config.geometry.stroke_min_m
    offs = _vector(p, data, "length_offsets_m", lo=-stroke, hi=stroke, unit="m", optional=True)
    offs_unc = _vector(p, data, "length_offsets_uncertainty_m", lo=0.0, hi=stroke, unit="m", optional=True)
    if (offs is None) != (offs_unc is None):
        raise CalibrationError(p, "length_offsets_uncertainty_m", "give it exactly when length_offsets_m is given")

    cal = Calibration(rig_id=data["rig_id"], created_utc=created, valve_null_ma=nulls,
                      valve_null_uncertainty_ma=unc, method=data["method"], backend=data["backend"],
                      leakage_m3_per_s_pa=leak, length_offsets_m=offs, length_offsets_uncertainty_m=offs_unc)
    limit = config.calibration.max_age_s if max_age_s is None else max_age_s
    age = cal.age_s(now)
    if age < -FUTURE_SLACK_S:
        raise CalibrationError(p, "created_utc", f"{data['created_utc']} is {-age:.0f} s in the future; check the clock")
    if age > limit:
        raise CalibrationError(p, "created_utc",
                               f"the calibration is {_human_age(age)} old, older than the allowed "
                               f"{_human_age(limit)} (calibration.max_age_s = {limit:g} s); run rtctl calibrate")
    return cal


def load_calibration(path: str | Path, config: RigConfig, *, max_age_s: float | None = None,
                     now: _dt.datetime | None = None) -> Calibration:
    """Read and check the calibration file at ``path`` for the rig of ``config``.

    Raises :class:`CalibrationError` when the file cannot be read, is not valid YAML, is malformed
    (naming the field), is for another rig id, or is older than ``max_age_s`` (default
    ``config.calibration.max_age_s``).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise CalibrationError(p, "", f"cannot read: {exc.strerror or exc}") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        raise CalibrationError(p, "", f"not valid YAML{where}: {getattr(exc, 'problem', exc)}") from exc
    return parse_calibration(data, config, path=p, max_age_s=max_age_s, now=now)


def calibration_for_run(config: RigConfig, *, simulated: bool, allow_uncalibrated: bool = False,
                        path: str | Path | None = None, now: _dt.datetime | None = None) -> Calibration | None:
    """The calibration ``rtctl run`` must use, or None to run without one.

    ``path`` (e.g. from ``--calibration``) overrides ``config.control.calibration_file``. A file that
    is named is always checked, and any problem with it is an error. Without a file, a simulated
    backend runs uncalibrated; any other backend is refused unless ``allow_uncalibrated``.
    """
    chosen = path if path is not None else config.control.calibration_file
    if chosen is not None:
        return load_calibration(chosen, config, now=now)
    if simulated or allow_uncalibrated:
        return None
    raise CalibrationError(None, "", "no valve null calibration for this rig (control.calibration_file is "
                           "null): refusing to engage a non-simulated backend; run `rtctl calibrate` first, "
                           "or pass --allow-uncalibrated")


def _human_age(seconds: float) -> str:
    if seconds >= 2 * 86400:
        return f"{seconds / 86400:.1f} days"
    if seconds >= 2 * 3600:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds:.0f} s"
