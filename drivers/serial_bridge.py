"""The serial bridge driver: the bridge protocol over pyserial (COBS frames, CRC-16)."""

from __future__ import annotations

import os
import select
import time
from collections.abc import Callable

import serial

from rtctl.driver import DriverInitError, DriverOperationError

from . import serial_protocol as sp
from .bridge import BridgeDriver
from .messages import Command, ConfigMessage, Feedback, StatusReport

__all__ = ["SerialBridgeDriver"]


class SerialBridgeDriver(BridgeDriver):
    """Bridge protocol on a serial line (``driver.serial``: port, baudrate)."""

    transport = "serial"
    seq_modulo = 65536

    def __init__(self, config, *, clock: Callable[[], float] = time.monotonic) -> None:
        super().__init__(config, clock=clock)
        self.serial_config = config.driver.serial
        self.port: serial.Serial | None = None
        self._fd = -1
        self._deframer = sp.Deframer()
        self._err_seen = 0
        self._pending: list = []

    def _link_open(self) -> None:
        sc = self.serial_config
        try:
            self.port = serial.Serial(sc.port, sc.baudrate, timeout=0, write_timeout=0.002)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise DriverInitError(f"cannot open serial port {sc.port!r} at {sc.baudrate} baud: {exc}") from exc
        self._fd = self.port.fileno()
        self.port.reset_input_buffer()

    def _link_close(self) -> None:
        if self.port is not None:
            try:
                self.port.close()
            finally:
                self.port, self._fd = None, -1

    def _link_send(self, msg: Command | ConfigMessage) -> None:
        try:
            os.write(self._fd, sp.encode_message(msg))
        except OSError as exc:
            raise DriverOperationError(f"serial write to {self.serial_config.port} failed: {exc}") from exc

    def _link_poll(self, timeout_s: float) -> Feedback | None:
        t_end = self.clock() + timeout_s
        while True:
            while self._pending:
                m = self._pending.pop(0)
                if isinstance(m, Feedback):
                    return m
                if isinstance(m, StatusReport):
                    self.bridge_status = m
                    self._on_status(m)
            left = t_end - self.clock()
            try:
                ready = select.select([self._fd], [], [], max(left, 0.0))[0]
                data = os.read(self._fd, 4096) if ready else b""
            except OSError as exc:
                self._on_frame_error("bus", f"serial read from {self.serial_config.port} failed: {exc}")
                return None
            if data:
                d = self._deframer
                self._pending = d.feed(data)
                n_err = sum(d.errors.values())
                if n_err != self._err_seen:
                    for _ in range(n_err - self._err_seen):
                        self._on_frame_error("crc", d.last_error)
                    self._err_seen = n_err
            elif self.clock() >= t_end:
                return None
