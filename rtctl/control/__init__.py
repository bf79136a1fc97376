"""Controllers (PDGC, classical PID), the inverse servo model and the reference limits.

Pure: no I/O, no clock. ``make_controller(config, kind=None, platform=None, valve_null_ma=None)``
builds the controller named by ``kind`` (default ``control.controller``).
"""

from __future__ import annotations

import numpy as np

from .base import Controller, ControlTerms
from .pdgc import PDGC
from .pid import ClassicalPID

__all__ = ["Controller", "ControlTerms", "PDGC", "ClassicalPID", "CONTROLLERS", "make_controller"]

CONTROLLERS = {"pdgc": PDGC, "pid": ClassicalPID}


def make_controller(config, kind: str | None = None, platform=None,
                    valve_null_ma: np.ndarray | None = None) -> Controller:
    """The controller ``kind`` ("pdgc" or "pid"; None: the config's ``control.controller``)."""
    name = config.control.controller if kind is None else kind
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; known: {', '.join(CONTROLLERS)}")
    return CONTROLLERS[name](config, platform, valve_null_ma)
