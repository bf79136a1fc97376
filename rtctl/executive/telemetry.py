"""Telemetry: a preallocated ring buffer of every cycle, recordings, black boxes, and the event log.

The loop thread only writes one ring row per cycle (slice copies into a preallocated float64 array)
and pushes rare events (state changes, faults, warnings) onto a bounded queue that counts what it
drops. A writer thread, never the loop, logs the events as structlog JSON on stdout, appends
recordings to files and writes black boxes.

Files: a recording is ``NAME.bin`` (raw float64 rows) beside ``NAME.json`` (the column layout);
:func:`load_recording` reads it back. A black box is ``blackbox-<n>-<fault>.npz`` with the rows of
the last ``blackbox_s`` seconds, the columns and the fault's cause.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["COLUMNS", "Ring", "EventLog", "TelemetryWriter", "load_recording", "column_slices"]

#: Column groups of a ring row: (name, width). Units: s, m, rad, Pa, mA, µs.
COLUMNS: tuple[tuple[str, int], ...] = (
    ("t_s", 1), ("cycle", 1), ("state", 1), ("fault", 1), ("lateness_us", 1), ("compute_us", 1),
    ("plant_us", 1), ("fresh", 1), ("ref_pose", 6), ("ref_velocity", 6), ("cmd_lengths_m", 6),
    ("meas_lengths_m", 6), ("pressures_pa", 6), ("pose", 6), ("currents_ma", 6),
)


def column_slices(columns: tuple[tuple[str, int], ...] = COLUMNS) -> dict[str, slice]:
    out, k = {}, 0
    for name, width in columns:
        out[name] = slice(k, k + width)
        k += width
    return out


class Ring:
    """Every cycle's record, the last ``capacity`` of them; ``head`` counts rows ever written."""

    def __init__(self, capacity: int, extra_columns: tuple[tuple[str, int], ...] = ()) -> None:
        self.columns = COLUMNS + tuple(extra_columns)
        self.slices = column_slices(self.columns)
        self.width = sum(w for _, w in self.columns)
        self.capacity = int(capacity)
        self.data = np.zeros((self.capacity, self.width))
        self.head = 0

    def next_row(self) -> np.ndarray:
        """The row to fill for this cycle (a view); call :meth:`commit` once it is filled."""
        return self.data[self.head % self.capacity]

    def commit(self) -> None:
        self.head += 1

    def last(self, n: int) -> np.ndarray:
        """A copy of the last ``min(n, available)`` rows, oldest first."""
        n = min(n, self.head, self.capacity)
        end = self.head % self.capacity
        if n <= end:
            return self.data[end - n:end].copy()
        return np.concatenate([self.data[self.capacity - (n - end):], self.data[:end]])

    def since(self, start: int) -> tuple[np.ndarray, int, int]:
        """Rows from absolute index ``start`` to now: (rows, next start, rows lost to overwrite)."""
        head = self.head
        lost = max(0, head - self.capacity - start)
        start += lost
        n = head - start
        return (self.last(n) if n > 0 else self.data[:0].copy()), head, lost


class EventLog:
    """Bounded hand-off of events from the loop to the writer thread; drops are counted, never block."""

    def __init__(self, capacity: int) -> None:
        self.capacity = int(capacity)
        self._q: deque[tuple[str, float, dict[str, Any]]] = deque()
        self.dropped = 0
        self.history: deque[tuple[str, float, dict[str, Any]]] = deque(maxlen=200)

    def push(self, event: str, t_s: float, **fields: Any) -> bool:
        if len(self._q) >= self.capacity:
            self.dropped += 1
            return False
        item = (event, t_s, fields)
        self._q.append(item)
        self.history.append(item)
        return True

    def drain(self) -> list[tuple[str, float, dict[str, Any]]]:
        out = []
        q = self._q
        while q:
            out.append(q.popleft())
        return out


def _structlog_logger(json_output: bool, stream: Any) -> Any:
    import structlog

    processors = [structlog.processors.add_log_level, structlog.processors.TimeStamper(fmt="iso", utc=True)]
    processors.append(structlog.processors.JSONRenderer() if json_output else structlog.dev.ConsoleRenderer(colors=False))
    return structlog.wrap_logger(structlog.PrintLogger(stream), processors=processors).bind(logger="rtctl.executive")


class TelemetryWriter:
    """The slow thread: logs events, appends the recording, writes black boxes (all off the loop).

    ``blackbox(rows, meta)`` is called from the loop at a fault with a *copy* of the last rows; the
    file is written by this thread at once (ahead of any event logging), and ``blackboxes`` lists the
    paths written.
    """

    def __init__(self, ring: Ring, events: EventLog, blackbox_dir: str | Path, *, json_output: bool = True,
                 stream: Any = None, poll_s: float = 0.05) -> None:
        self.ring = ring
        self.events = events
        self.blackbox_dir = Path(blackbox_dir)
        self.poll_s = poll_s
        self.log = _structlog_logger(json_output, stream if stream is not None else sys.stdout)
        self.blackboxes: list[Path] = []
        self.errors: list[str] = []
        self.recording: Path | None = None
        self.records_lost = 0
        self._rec_file: Any = None
        self._rec_cursor = 0
        self._pending_bb: deque[tuple[np.ndarray, dict[str, Any]]] = deque()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._bb_count = 0
        self._lock = threading.Lock()  # between service threads and this thread only; never the loop

    # ---- loop side (cheap) ------------------------------------------------------------------
    def blackbox(self, rows: np.ndarray, meta: dict[str, Any]) -> None:
        self._pending_bb.append((rows, meta))
        self._wake.set()

    # ---- control (service threads) ----------------------------------------------------------
    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="rtctl-telemetry", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=10.0)
        self.flush()
        self.stop_recording()

    def start_recording(self, path: str | Path) -> Path:
        """Record every cycle from now into ``path`` (.bin + .json)."""
        p = Path(path).with_suffix(".bin")
        p.parent.mkdir(parents=True, exist_ok=True)
        with self._lock:
            self._close_recording()
            Path(p.with_suffix(".json")).write_text(json.dumps({"columns": self.ring.columns, "dtype": "<f8"}))
            self._rec_file = open(p, "wb")
            self._rec_cursor = self.ring.head
            self.recording = p
        return p

    def stop_recording(self) -> Path | None:
        with self._lock:
            self._drain_recording()
            return self._close_recording()

    def flush(self) -> None:
        """Do now what the thread would do next (used at shutdown and in tests)."""
        with self._lock:
            self._write_blackboxes()
            self._log_events()
            self._drain_recording()

    # ---- thread -----------------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.is_set():
            self._wake.wait(self.poll_s)
            self._wake.clear()
            try:
                self.flush()
            except Exception as exc:  # noqa: BLE001 - the writer must outlive a full disk
                self.errors.append(f"telemetry writer: {exc}")

    def _write_blackboxes(self) -> None:
        while self._pending_bb:
            rows, meta = self._pending_bb.popleft()
            self._bb_count += 1
            try:
                self.blackbox_dir.mkdir(parents=True, exist_ok=True)
                path = self.blackbox_dir / f"blackbox-{int(time.time())}-{self._bb_count:03d}-{meta.get('fault', 'fault').lower()}.npz"
                np.savez(path, rows=rows, columns=json.dumps(self.ring.columns), meta=json.dumps(meta))
                self.blackboxes.append(path)
                self.log.warning("blackbox_written", path=str(path), rows=int(rows.shape[0]), **meta)
            except OSError as exc:
                self.errors.append(f"black box not written to {self.blackbox_dir}: {exc}")
                self.log.error("blackbox_failed", error=str(exc), **meta)

    def _log_events(self) -> None:
        for event, t_s, fields in self.events.drain():
            level = fields.pop("level", "info")
            getattr(self.log, level)(event, t_s=round(t_s, 6), **fields)

    def _drain_recording(self) -> None:
        if self._rec_file is None:
            return
        rows, self._rec_cursor, lost = self.ring.since(self._rec_cursor)
        self.records_lost += lost
        if rows.size:
            self._rec_file.write(np.ascontiguousarray(rows, dtype="<f8").tobytes())

    def _close_recording(self) -> Path | None:
        p = self.recording
        if self._rec_file is not None:
            self._rec_file.close()
        self._rec_file = None
        self.recording = None
        return p


def load_recording(path: str | Path) -> dict[str, np.ndarray]:
    """A recording as ``{column: array}`` (width-1 columns flattened)."""
    p = Path(path).with_suffix(".bin")
    meta = json.loads(p.with_suffix(".json").read_text())
    columns = [tuple(c) for c in meta["columns"]]
    width = sum(w for _, w in columns)
    data = np.fromfile(p, dtype="<f8").reshape(-1, width)
    out, k = {}, 0
    for name, w in columns:
        out[name] = data[:, k] if w == 1 else data[:, k:k + w]
        k += w
    return out
