"""A template host on a serial line (``service.host.template.transport: serial``): a reader thread
(pyserial) that splits the byte stream into packets with the template adapter
(:meth:`~rtctl.service.hosts.template.TemplateAdapter.split`) and hands each to the receiver's
policy (:meth:`~rtctl.service.hoststream.HostStreamReceiver.handle`, no sender: a wire is not a
network). The daemon's ``receiver`` for that transport: same ``open`` / ``start`` / ``stop``."""

from __future__ import annotations

from typing import Any

from .hostthread import HostThread

__all__ = ["SerialHostReader"]


class SerialHostReader(HostThread):
    THREAD_NAME = "rtctl-host-serial"

    def __init__(self, receiver: Any) -> None:
        super().__init__()
        self.receiver = receiver
        self.cfg = receiver.cfg
        self.counters = receiver.counters
        self._port: Any = None

    def status_counters(self) -> dict[str, Any]:
        return self.receiver.status_counters()

    def open(self) -> tuple[str, int]:
        """Open the line (OSError naming the device)."""
        import serial

        tc = self.cfg.template
        try:
            self._port = serial.Serial(tc.serial_device, tc.baud, timeout=0.02)
        except (serial.SerialException, OSError) as exc:
            raise OSError(f"cannot open the host serial line {tc.serial_device}: {exc}") from exc
        return (tc.serial_device, tc.baud)

    def poll(self) -> int:
        """Read what is there, handle every complete packet; the number handled."""
        data = self._port.read(self._port.in_waiting or 1)
        rx = self.receiver
        n = 0
        if data:
            for msg in rx.adapter.split(data):
                rx.handle(msg, None)
                n += 1
        rx.check_timeout(rx.clock())
        return n

    def serve_forever(self) -> None:
        while not self._stop.is_set():
            try:
                self.poll()
            except OSError:
                if self._stop.wait(0.1):
                    break

    def opened(self) -> tuple[str, int] | None:
        return None if self._port is None else (self.cfg.template.serial_device, self.cfg.template.baud)

    def close(self) -> None:
        if self._port is not None:
            self._port.close()
            self._port = None
