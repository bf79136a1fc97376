"""The serial bridge driver: the bridge protocol over pyserial (COBS frames, CRC-16)."""

from __future__ import annotations

import os
import select
import time
from collections.abc import Callable
from pathlib import Path

import serial

from rtctl.driver import DriverInitError, DriverOperationError

from . import serial_protocol as sp
from .bridge import BridgeDriver
from .messages import Command, ConfigMessage, Feedback, StatusReport

__all__ = ["SerialBridgeDriver", "usb_latency_timer_ms"]


def usb_latency_timer_ms(port: str, sysfs: str | Path = "/sys") -> int | None:
    """The latency timer (ms) of the USB-serial adapter behind ``port``, or None for a port that has
    none (a UART, a pty). The adapter holds received bytes up to this long before it sends a
    partial USB packet (FTDI's default: 16 ms)."""
    name = Path(os.path.realpath(port)).name
    try:
        return int((Path(sysfs) / "bus/usb-serial/devices" / name / "latency_timer").read_text().strip())
    except (OSError, ValueError):
        return None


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
        self.low_latency_timer_ms: int | None = None   # the USB adapter's, after open; None: no adapter

    def _link_open(self) -> None:
        sc = self.serial_config
        try:
            self.port = serial.Serial(sc.port, sc.baudrate, timeout=0, write_timeout=0.002)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise DriverInitError(f"cannot open serial port {sc.port!r} at {sc.baudrate} baud: {exc}") from exc
        self._fd = self.port.fileno()
        self._set_low_latency()
        self.port.reset_input_buffer()

    def _set_low_latency(self) -> None:
        """Ask for ASYNC_LOW_LATENCY (ftdi_sio then sets its latency timer to 1 ms); a port that has
        no such flag (a pty) is left as it is. Refuses an adapter whose latency timer is still longer
        than a command's answer may take (it is sent after one cycle's compute and read in the next
        cycle's read budget, so one period plus driver.read_budget_ms): with FTDI's default 16 ms
        every feedback would be late."""
        sc = self.serial_config
        try:
            self.port.set_low_latency_mode(True)
            refused = ""
        except (ValueError, OSError) as exc:     # pyserial raises ValueError for a failed ioctl
            refused = f" (low-latency mode refused: {exc})"
        self.low_latency_timer_ms = usb_latency_timer_ms(sc.port)
        period_ms = self.config.executive.period_s * 1e3
        budget_ms = self.read_budget_s * 1e3
        if self.low_latency_timer_ms is not None and self.low_latency_timer_ms > period_ms + budget_ms:
            self._link_close()
            raise DriverInitError(
                f"serial port {sc.port!r}: the USB adapter's latency timer is {self.low_latency_timer_ms} ms, "
                f"longer than executive.period_s + driver.read_budget_ms ({period_ms:g} + {budget_ms:g} ms)"
                f"{refused}; set it to 1 ms (deploy/99-rtctl.rules does so for FTDI adapters)")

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
