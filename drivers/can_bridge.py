"""The CAN bridge driver: the bridge protocol over python-can, on any interface the config names
(socketcan on the rig, udp_multicast for the emulator)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import can

from rtctl.driver import DriverInitError, DriverOperationError

from . import can_protocol as cp
from .bridge import BridgeDriver
from .messages import Command, ConfigMessage, Feedback
from .wire import ProtocolError

__all__ = ["CanBridgeDriver", "open_bus"]


def open_bus(cc: Any, *, receive_own_messages: bool = False) -> can.BusABC:
    """A python-can bus from the ``driver.can`` config section. Raises can.CanError/OSError."""
    kwargs: dict[str, Any] = {"interface": cc.interface, "channel": cc.channel}
    if cc.interface == "udp_multicast":
        kwargs.update(port=cc.udp_port, fd=True)
    else:
        kwargs.update(bitrate=cc.bitrate, fd=cc.fd, receive_own_messages=receive_own_messages)
        if cc.fd:
            kwargs["data_bitrate"] = cc.data_bitrate
    return can.Bus(**kwargs)


class CanBridgeDriver(BridgeDriver):
    """Bridge protocol on CAN (classic, or FD with ``driver.can.fd``). ``bus``: an already open
    python-can bus to use instead of opening one from the config (tests)."""

    transport = "CAN"
    seq_modulo = 256

    def __init__(self, config, *, bus: can.BusABC | None = None, clock: Callable[[], float] = time.monotonic) -> None:
        super().__init__(config, clock=clock)
        self.can_config = config.driver.can
        self.fd = bool(config.driver.can.fd)
        self.bus = bus
        self._own_bus = bus is None
        self._asm = cp.FeedbackAssembler()
        self._incomplete_seen = 0
        self._dups_seen = 0
        self._msgs: list[can.Message] = []

    def _link_open(self) -> None:
        if self.bus is None:
            cc = self.can_config
            try:
                self.bus = open_bus(cc)
            except (can.CanError, OSError, ValueError, ImportError) as exc:
                raise DriverInitError(f"cannot open CAN interface {cc.interface!r} channel {cc.channel!r}: {exc}") from exc

    def _link_close(self) -> None:
        if self.bus is not None and self._own_bus:
            try:
                self.bus.shutdown()
            finally:
                self.bus = None

    def _link_send(self, msg: Command | ConfigMessage) -> None:
        frames = cp.encode_command(msg, self.fd) if isinstance(msg, Command) else [cp.encode_config(msg)]
        try:
            for can_id, data in frames:
                self.bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False,
                                          is_fd=len(data) > 8, bitrate_switch=len(data) > 8), timeout=0.0005)
        except can.CanError as exc:
            raise DriverOperationError(f"CAN send failed: {exc}") from exc

    def _link_poll(self, timeout_s: float) -> Feedback | None:
        t_end = self.clock() + timeout_s
        asm = self._asm
        bus = self.bus
        while True:
            try:
                msg = bus.recv(max(t_end - self.clock(), 0.0))
            except can.CanError as exc:
                self._on_frame_error("bus", f"CAN receive failed: {exc}")
                return None
            if msg is None:
                return None
            can_id = msg.arbitration_id
            if msg.is_error_frame:
                self._on_frame_error("bus", "CAN error frame")
            elif can_id in cp.HOST_IDS and not msg.is_extended_id:
                pass                          # our own frames, looped back by the bus
            elif msg.is_extended_id or msg.is_remote_frame:
                self._on_frame_error("id", f"foreign CAN frame 0x{can_id:X}")
            else:
                try:
                    done = asm.feed(can_id, msg.data)
                except ProtocolError as exc:
                    self._on_protocol_error(exc)
                    done = False
                if asm.duplicates != self._dups_seen:          # a repeated closing frame: harmless
                    self.duplicates += asm.duplicates - self._dups_seen
                    self._dups_seen = asm.duplicates
                if asm.incomplete != self._incomplete_seen:
                    self._incomplete_seen = asm.incomplete
                    self._on_frame_error("incomplete", "CAN feedback set broken off (a frame was lost)")
                if asm.status_new:
                    asm.status_new = False
                    self.bridge_status = asm.status
                    self._on_status(asm.status)
                if done:
                    return asm.fb
            if self.clock() >= t_end:
                return None
