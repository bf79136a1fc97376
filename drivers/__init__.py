"""Hardware drivers: the CAN and serial bridges to the rig's D/A and A/D boards, speaking the
bridge protocol of docs/bridge-protocol.md behind the driver contract (rtctl/driver.py)."""

from __future__ import annotations

from rtctl.config import ConfigError

__all__ = ["create_driver"]


def create_driver(config, **kwargs):
    """The hardware driver ``config.driver.backend`` names (``can`` or ``serial``), not yet opened.

    The ``sim`` backend lives in sim_backend (drivers do not depend on it): the executive builds it.
    """
    backend = config.driver.backend
    if backend == "can":
        from .can_bridge import CanBridgeDriver
        return CanBridgeDriver(config, **kwargs)
    if backend == "serial":
        from .serial_bridge import SerialBridgeDriver
        return SerialBridgeDriver(config, **kwargs)
    raise ConfigError("driver.backend", f"{backend!r} is not a hardware bridge (can or serial)")
