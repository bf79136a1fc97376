"""Figures of merit of the experiments, from true-pose traces (m, rad); the error and its rms and max
are :mod:`rtctl.tracking`'s (docs/tracking.md), here over the experiments' own windows.

- steady-state error: mean |pose − reference| over a window after a step (the paper's Fig. 5–6);
- tracking: rms and max |pose − reference| over a window;
- sine response: amplitude ratio in dB and phase delay in rad at the excitation frequency, from a
  least-squares fit of a·sin + b·cos + c to the reference and to the response over whole cycles.
"""

from __future__ import annotations

import math

import numpy as np

from rtctl import tracking as _tracking
from rtctl.trajectory import AXES, AXIS_UNITS

__all__ = ["axis_keys", "keyed", "window", "steady_state_error", "tracking", "sine_response"]


def axis_keys() -> list[str]:
    """``surge_m, sway_m, heave_m, roll_rad, pitch_rad, yaw_rad``."""
    return [f"{a}_{u}" for a, u in zip(AXES, AXIS_UNITS)]


def keyed(values) -> dict[str, float]:
    """Six values as a dict with :func:`axis_keys` (NaN becomes None for JSON)."""
    return _tracking.keyed(values)


def window(times_s: np.ndarray, t0: float, t1: float) -> np.ndarray:
    """Boolean mask of t0 ≤ t < t1."""
    return (times_s >= t0 - 1e-9) & (times_s < t1 - 1e-9)


def steady_state_error(times_s: np.ndarray, error: np.ndarray, t0: float, t1: float) -> np.ndarray:
    """Mean |error| per axis over [t0, t1)."""
    return np.mean(np.abs(error[window(times_s, t0, t1)]), axis=0)


def tracking(times_s: np.ndarray, error: np.ndarray, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray]:
    """(rms, max) of |error| per axis over [t0, t1) (:func:`rtctl.tracking.rms_max`)."""
    return _tracking.rms_max(error, window(times_s, t0, t1))


def _phasor(times_s: np.ndarray, y: np.ndarray, frequency_hz: float) -> complex:
    w = 2.0 * math.pi * frequency_hz
    basis = np.column_stack([np.sin(w * times_s), np.cos(w * times_s), np.ones_like(times_s)])
    (a, b, _), *_ = np.linalg.lstsq(basis, y, rcond=None)
    return complex(a, b)  # a·sin + b·cos = |z|·sin(wt + arg z)


def sine_response(times_s: np.ndarray, reference: np.ndarray, response: np.ndarray, frequency_hz: float,
                  t0: float, t1: float) -> tuple[float, float]:
    """(amplitude ratio in dB, phase delay in rad; positive = the response lags) over [t0, t1)."""
    m = window(times_s, t0, t1)
    r = _phasor(times_s[m], reference[m], frequency_hz)
    y = _phasor(times_s[m], response[m], frequency_hz)
    if abs(r) == 0.0 or not np.all(np.isfinite(response[m])):
        return math.nan, math.nan
    ratio = y / r
    return 20.0 * math.log10(abs(ratio)), -math.atan2(ratio.imag, ratio.real)
