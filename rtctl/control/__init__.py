"""Controllers (PDGC, classical PID), the inverse servo model and the reference limits.

Pure: no I/O, no clock. ``make_controller(config, kind=None, platform=None, valve_null_ma=None, leakage_m3_per_s_pa=None)``
builds the controller named by ``kind`` (default ``control.controller``); pass the calibration's
``valve_null_ma`` and, if it has them, ``leakage_m3_per_s_pa``.
"""

from __future__ import annotations

import numpy as np

from .base import Controller, ControlTerms
from .pdgc import PDGC
from .pid import ClassicalPID

__all__ = ["Controller", "ControlTerms", "PDGC", "ClassicalPID", "CONTROLLERS", "make_controller"]

CONTROLLERS = {"pdgc": PDGC, "pid": ClassicalPID}


def make_controller(config, kind: str | None = None, platform=None, valve_null_ma: np.ndarray | None = None,
                    leakage_m3_per_s_pa: np.ndarray | None = None) -> Controller:
    """The controller ``kind`` ("pdgc" or "pid"; None: the config's ``control.controller``).

    ``valve_null_ma`` and ``leakage_m3_per_s_pa`` (per leg) come from the calibration file; the
    classical PID has no model and ignores the leakage.
    """
    name = config.control.controller if kind is None else kind
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; known: {', '.join(CONTROLLERS)}")
    if name == "pdgc":
        return PDGC(config, platform, valve_null_ma, leakage_m3_per_s_pa)
    return CONTROLLERS[name](config, platform, valve_null_ma)
