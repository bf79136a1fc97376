"""systemd's notify protocol, written against the protocol (no libsystemd).

A notification is one datagram of newline-separated ``KEY=value`` lines sent to the socket named by
``$NOTIFY_SOCKET``: a filesystem path, or an abstract socket when the name starts with ``@``.
``READY=1`` once the control loop runs, ``STATUS=...`` free text, ``WATCHDOG=1`` at half of
``$WATCHDOG_USEC`` and only while the loop is healthy, ``STOPPING=1`` on the way out.

Everything here runs off the loop thread. The loop's only part is to bump a heartbeat counter
(:class:`rtctl.service.loop_link.LoopLink.beat`); :class:`WatchdogPinger` pings only when the
counter moved since its previous check, so a stalled loop lets systemd's watchdog fire.
"""

from __future__ import annotations

import os
import socket
import threading
from collections.abc import Callable, Mapping

__all__ = ["Notifier", "WatchdogPinger", "watchdog_interval_s"]


def _address(name: str) -> str | bytes:
    if name.startswith("@"):
        return b"\0" + name[1:].encode()  # abstract namespace
    return name


class Notifier:
    """Sends notifications to ``$NOTIFY_SOCKET``; does nothing when it is unset (not under systemd).

    Send errors are counted in :attr:`errors`, never raised: systemd being gone must not stop the rig.
    """

    def __init__(self, environ: Mapping[str, str] | None = None) -> None:
        env = os.environ if environ is None else environ
        name = env.get("NOTIFY_SOCKET", "")
        self.enabled = bool(name) and (name.startswith("@") or name.startswith("/"))
        self._addr = _address(name) if self.enabled else ""
        self._sock: socket.socket | None = None
        self._lock = threading.Lock()  # the pinger and the service thread both send
        self.errors = 0
        self.sent = 0

    def notify(self, **fields: str | int) -> bool:
        """Send ``KEY=value`` lines, e.g. ``notify(READY=1, STATUS="IDLE")``; True if sent."""
        if not self.enabled:
            return False
        lines = []
        for key, value in fields.items():
            text = str(value).replace("\n", " ")
            lines.append(f"{key}={text}")
        data = "\n".join(lines).encode()
        with self._lock:
            try:
                if self._sock is None:
                    self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                    self._sock.setblocking(False)
                self._sock.sendto(data, self._addr)
            except OSError:
                self.errors += 1
                return False
            self.sent += 1
            return True

    def ready(self, status: str = "") -> bool:
        return self.notify(READY=1, STATUS=status) if status else self.notify(READY=1)

    def status(self, text: str) -> bool:
        return self.notify(STATUS=text)

    def stopping(self, status: str = "") -> bool:
        return self.notify(STOPPING=1, STATUS=status) if status else self.notify(STOPPING=1)

    def close(self) -> None:
        with self._lock:
            if self._sock is not None:
                self._sock.close()
                self._sock = None


def watchdog_interval_s(environ: Mapping[str, str] | None = None) -> float | None:
    """Half of ``$WATCHDOG_USEC`` in s, or None when systemd asks for no watchdog (or not for us).

    ``$WATCHDOG_PID``, when set, must be our pid (systemd sets it so that children ignore it).
    """
    env = os.environ if environ is None else environ
    usec = env.get("WATCHDOG_USEC", "")
    pid = env.get("WATCHDOG_PID", "")
    if not usec:
        return None
    if pid and pid.strip() != str(os.getpid()):
        return None
    try:
        value = int(usec)
    except ValueError:
        return None
    if value <= 0:
        return None
    return value / 2e6


class WatchdogPinger:
    """A thread that sends ``WATCHDOG=1`` every ``interval_s`` while the loop is alive.

    ``heartbeat()`` returns the loop's cycle counter; a ping is sent only if it changed since the
    previous tick and ``healthy()`` (optional) is true. ``status()`` (optional) gives a STATUS= text
    sent with each tick when it changed. :attr:`pings` and :attr:`skipped` count what happened.
    """

    def __init__(
        self,
        notifier: Notifier,
        interval_s: float,
        heartbeat: Callable[[], int],
        healthy: Callable[[], bool] | None = None,
        status: Callable[[], str] | None = None,
    ) -> None:
        if not interval_s > 0:
            raise ValueError(f"watchdog interval must be > 0 s, got {interval_s!r}")
        self.notifier = notifier
        self.interval_s = float(interval_s)
        self._heartbeat = heartbeat
        self._healthy = healthy
        self._status = status
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_status = ""
        self._last_beat = heartbeat()
        self.pings = 0
        self.skipped = 0

    def tick(self) -> bool:
        """One check: ping if the loop moved since the last tick and is healthy; True if pinged."""
        beat = self._heartbeat()
        alive = beat != self._last_beat
        self._last_beat = beat
        fields: dict[str, str | int] = {}
        if self._status is not None:
            text = self._status()
            if text != self._last_status:
                fields["STATUS"] = text
                self._last_status = text
        ok = alive and (self._healthy is None or self._healthy())
        if ok:
            fields["WATCHDOG"] = 1
        if fields:
            self.notifier.notify(**fields)
        if ok:
            self.pings += 1
        else:
            self.skipped += 1
        return ok

    def _run(self) -> None:
        while not self._stop.wait(self.interval_s):
            self.tick()

    def start(self) -> None:
        self._last_beat = self._heartbeat()
        self._thread = threading.Thread(target=self._run, name="rtctl-watchdog", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
