"""The seam between the control loop and the service threads.

The loop thread touches only three things, none of which blocks or takes a lock a slow thread holds:

* :meth:`LoopLink.poll_commands` once per cycle: the commands the control socket, the host
  stream and the signal handlers submitted (an empty tuple, no allocation, when there are none).
  The loop answers each with :meth:`Command.accept` or :meth:`Command.refuse` (the reason, e.g.
  ``"ENGAGE is accepted only from IDLE with the platform settled (state ENGAGED)"``).
* :meth:`LoopLink.publish_status` every few cycles: an immutable :class:`StatusSnapshot`,
  published by a single reference assignment; service threads only read it.
* :meth:`LoopLink.beat` every cycle: the heartbeat the systemd watchdog pinger checks.

Usage in the executive (sketch)::

    for cmd in link.poll_commands():
        reason = self.refusal(cmd.name)         # None when the current state allows it
        if reason is None: self.apply(cmd); cmd.accept()
        else: cmd.refuse(reason)
    link.beat()
    if cycle % 50 == 0: link.publish_status(self.snapshot())
"""

from __future__ import annotations

import os
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from typing import Any

__all__ = ["COMMANDS", "Command", "LoopLink", "StatusSnapshot", "QueueFull"]

#: Commands the loop is asked to carry out. ``fault`` is the second-signal abort (latched fault and
#: controlled settle); ``record`` takes ``args = {"action": "start"|"stop", "path": str|None}``.
COMMANDS = ("engage", "park", "reset", "estop", "record", "fault", "pressurise", "depressurise")


class QueueFull(RuntimeError):
    """More commands are waiting for the loop than the link holds."""


class Command:
    """One request to the loop. The loop sets the result once; service threads read it."""

    __slots__ = ("name", "args", "source", "submitted_s", "_result", "_wake")

    def __init__(self, name: str, args: Mapping[str, Any] | None, source: str,
                 wake: Callable[[], None] | None) -> None:
        self.name = name
        self.args = dict(args or {})
        self.source = source
        self.submitted_s = time.monotonic()
        self._result: tuple[bool, str] | None = None
        self._wake = wake

    def accept(self, detail: str = "") -> None:
        """The loop carried it out (or started to: ENGAGE starts ENGAGING)."""
        self._set(True, detail)

    def refuse(self, reason: str) -> None:
        """The current state does not allow it; ``reason`` says why, for the operator."""
        self._set(False, reason)

    def _set(self, ok: bool, text: str) -> None:
        if self._result is None:
            self._result = (ok, text)
            if self._wake is not None:
                self._wake()

    @property
    def result(self) -> tuple[bool, str] | None:
        """``(accepted, detail or reason)``, or None while the loop has not answered."""
        return self._result

    def __repr__(self) -> str:
        return f"Command({self.name!r}, {self.args!r}, source={self.source!r}, result={self._result!r})"


@dataclass(frozen=True)
class StatusSnapshot:
    """What the loop publishes for the service threads. Units: pose in m and rad, times in µs.

    ``timing`` holds ``{"lateness_us": {"p50":..,"p99":..,"p99.9":..,"max":..},
    "compute_us": {...}, "overruns": n, ...}``; ``health`` holds counters (sensor rejects, FK
    failures, dropped telemetry, ...). ``settled`` is true when the platform rests at its settled
    position (ENGAGE is allowed only then).
    """

    state: str
    settled: bool = False
    faults: tuple[str, ...] = ()
    fault_cause: str = ""
    pose: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    cycle: int = 0
    uptime_s: float = 0.0
    timing: Mapping[str, Any] = field(default_factory=dict)
    health: Mapping[str, Any] = field(default_factory=dict)
    calibration: str = ""
    warnings: tuple[str, ...] = ()
    recording: str | None = None
    setpoint_source: str = ""
    backend: str = ""                # driver.backend: which rig the loop drives (sim, can, serial)
    link: Mapping[str, Any] = field(default_factory=dict)   # the bridge's start-up link probe figures
    motion: Mapping[str, Any] = field(default_factory=dict)  # the motion generator's counters (envelope_limited, ...)
    # the hydraulic power unit as the executive sees it (rtctl/executive/power.py PowerUnit.status()):
    # the same keys on every backend with power-unit I/O (the simulated rig, a bridge of protocol v2)
    power_unit: Mapping[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready values; mappings (which may compute on read) are copied here, off the loop."""
        return {f.name: _plain(getattr(self, f.name)) for f in fields(self)}


def _plain(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if hasattr(value, "item") and callable(value.item):  # numpy scalars
        return value.item()
    return value


class LoopLink:
    """Bounded command queue (service threads → loop), status snapshot and heartbeat (loop → service).

    ``deque.append``/``popleft`` are atomic in CPython, so the loop side needs no lock; the submit
    side takes a lock only among service threads to keep the bound exact.
    """

    _EMPTY: tuple[Command, ...] = ()

    def __init__(self, max_pending: int = 16) -> None:
        if max_pending < 1:
            raise ValueError("max_pending must be >= 1")
        self.max_pending = max_pending
        self._queue: deque[Command] = deque()
        self._submit_lock = threading.Lock()
        self._snapshot: StatusSnapshot | None = None
        self._beats = 0
        self._rfd, self._wfd = os.pipe2(os.O_NONBLOCK | os.O_CLOEXEC)
        self.rejected_full = 0

    # ---- service side ---------------------------------------------------------------------------
    def submit(self, name: str, args: Mapping[str, Any] | None = None, source: str = "socket") -> Command:
        """Queue a command for the loop; raises :class:`QueueFull` or ValueError (unknown name)."""
        if name not in COMMANDS:
            raise ValueError(f"unknown command {name!r} (known: {', '.join(COMMANDS)})")
        with self._submit_lock:
            if len(self._queue) >= self.max_pending:
                self.rejected_full += 1
                raise QueueFull(f"{len(self._queue)} commands are already waiting for the control loop")
            cmd = Command(name, args, source, self._wake)
            self._queue.append(cmd)
        return cmd

    @property
    def wake_fd(self) -> int:
        """Readable when the loop answered a command (for a selector); drain with :meth:`drain_wake`."""
        return self._rfd

    def drain_wake(self) -> None:
        try:
            while os.read(self._rfd, 512):
                pass
        except BlockingIOError:
            pass

    def snapshot(self) -> StatusSnapshot | None:
        return self._snapshot

    @property
    def heartbeat(self) -> int:
        return self._beats

    def pending(self) -> int:
        return len(self._queue)

    def close(self) -> None:
        for fd in (self._rfd, self._wfd):
            try:
                os.close(fd)
            except OSError:
                pass

    # ---- loop side ------------------------------------------------------------------------------
    def poll_commands(self) -> tuple[Command, ...] | list[Command]:
        """The commands submitted since the last call, oldest first; empty tuple when none."""
        q = self._queue
        if not q:
            return self._EMPTY
        out = []
        while q:
            out.append(q.popleft())
        return out

    def publish_status(self, snapshot: StatusSnapshot) -> None:
        self._snapshot = snapshot

    def beat(self) -> None:
        self._beats += 1

    def _wake(self) -> None:
        try:
            os.write(self._wfd, b"!")
        except (BlockingIOError, OSError):
            pass  # the pipe is full: the reader is already due to wake
