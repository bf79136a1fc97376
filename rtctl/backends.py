"""The one registry of driver backends, and the one place a driver is built.

``BACKENDS`` maps each ``driver.backend`` name to the module and class that implement the driver
contract (:mod:`rtctl.driver`), as python-can's ``can.interfaces.BACKENDS`` does: plain strings,
so reading the names (the config schema does, for the allowed values of ``driver.backend``)
imports nothing; the module is imported only when a driver of that backend is built.

Adding a backend: write a :class:`rtctl.driver.Driver` subclass whose constructor takes the rig
config first and reads its own settings from it (at least ``driver.read_budget_ms`` and
``driver.error_limit``), add one line here, and the contract suite (tests/test_driver_contract.py)
runs over it. docs/modes.md says more.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["BACKENDS", "SIMULATED", "backend_class", "create_driver", "create_rig_driver"]

#: ``driver.backend`` name -> (module, class). The order is the order of the docs and of ``--help``.
BACKENDS: dict[str, tuple[str, str]] = {
    "sim": ("sim_backend.driver", "SimDriver"),             # the simulated plant, in-process
    "can": ("drivers.can_bridge", "CanBridgeDriver"),       # the CAN bridge (python-can)
    "serial": ("drivers.serial_bridge", "SerialBridgeDriver"),  # the serial bridge (pyserial)
}

#: The backend whose rig lives in this process (a seed, and a choice of real or virtual time).
SIMULATED = "sim"


def backend_class(name: str) -> type:
    """The driver class registered as ``name`` (imported now). Raises ConfigError for an unknown name."""
    try:
        module, cls = BACKENDS[name]
    except KeyError:
        from rtctl.config import ConfigError

        raise ConfigError("driver.backend", f"{name!r} is not a backend; expected one of {', '.join(BACKENDS)}") \
            from None
    return getattr(importlib.import_module(module), cls)


def create_driver(config: Any, **overrides: Any) -> Any:
    """The driver ``config.driver.backend`` names, built from ``config`` and not yet opened.

    Every backend reads its settings (the read budget ``driver.read_budget_ms``, the error bucket
    ``driver.error_limit``, its transport section) from ``config``; ``overrides`` are the backend's
    own keyword arguments for what a config does not hold (``plant``, ``seed``, ``realtime`` of the
    simulated rig; ``bus`` or ``clock`` of a bridge).
    """
    return backend_class(config.driver.backend)(config, **overrides)


def create_rig_driver(config: Any, *, seed: int = 0, realtime: bool = True, **overrides: Any) -> Any:
    """:func:`create_driver` for a command's rig: ``seed`` and ``realtime`` reach the simulated
    rig (its plant's seed; stepped on the clock, or one period per read); a hardware bridge has
    neither (its rig runs on its own clock) and gets only ``overrides``."""
    if config.driver.backend == SIMULATED:
        overrides = {"seed": seed, "realtime": realtime, **overrides}
    return create_driver(config, **overrides)
