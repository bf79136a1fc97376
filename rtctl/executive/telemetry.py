"""Telemetry: a preallocated ring buffer of every cycle, recordings, black boxes, and the event log.

The loop thread only writes one ring row per cycle (slice copies into a preallocated float64 array)
and pushes rare events (state changes, faults, warnings) onto a bounded queue that counts what it
drops. A writer thread, never the loop, logs the events as structlog JSON on stdout, appends
recordings to files and writes black boxes.

Files (:mod:`rtctl.executive.recording`): a recording is ``NAME.parquet``, one row group per
second; past ``max_file_mb`` it goes on in ``NAME-1.parquet``, ``NAME-2.parquet``, ... and only the
newest ``max_files`` parts are kept. A black box is ``blackbox-<time>-<n>-<fault>.parquet`` with the
rows of the last ``blackbox_s`` seconds and the fault's cause; rotation never deletes one.
:func:`load_recording` reads both back.
"""

from __future__ import annotations

import errno
import sys
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

from .recording import Recording, RecordingFile, load_recording, write_blackbox

__all__ = ["COLUMNS", "Ring", "EventLog", "TelemetryWriter", "load_recording", "load_blackbox", "Recording",
           "column_slices"]

#: Column groups of a ring row: (name, width). Units: s, m, rad, Pa, mA, µs.
COLUMNS: tuple[tuple[str, int], ...] = (
    ("t_s", 1), ("cycle", 1), ("state", 1), ("fault", 1), ("lateness_us", 1), ("compute_us", 1),
    ("plant_us", 1), ("fresh", 1), ("ref_pose", 6), ("ref_velocity", 6), ("cmd_lengths_m", 6),
    ("meas_lengths_m", 6), ("pressures_pa", 6), ("pose", 6), ("currents_ma", 6),
    # the newest fresh frame's sample time on the driver's clock (the rig's own time): measured
    # speeds are differentiated on it, not on t_s (the loop's deadlines)
    ("sample_t_s", 1),
    # the setpoint source's pose target of the cycle, before the motion generator (the reference
    # of the tracking error against the source, rtctl.tracking); NaN before the source first runs
    # and from a park or a fault on, held while a running source has none
    ("target_pose", 6),
)


def column_slices(columns: tuple[tuple[str, int], ...] = COLUMNS) -> dict[str, slice]:
    out, k = {}, 0
    for name, width in columns:
        out[name] = slice(k, k + width)
        k += width
    return out


class Ring:
    """Every cycle's record in two preallocated banks; ``head`` counts rows ever written.

    Row ``k`` (absolute) lives at ``k % capacity`` of the live bank. On a fault the loop calls
    :meth:`freeze`: the live bank is handed, as it is, to the telemetry writer (no copy on the
    loop) and the other bank becomes live. The frozen bank is written to the black box and then
    :meth:`release`-d; until then it cannot be made live again, so a second fault cannot
    overwrite the first record (its :meth:`freeze` returns None and the caller retries).
    Readers (:meth:`rows`, :meth:`last`, :meth:`since`) stitch the two banks and copy.
    """

    def __init__(self, capacity: int, extra_columns: tuple[tuple[str, int], ...] = ()) -> None:
        self.columns = COLUMNS + tuple(extra_columns)
        self.slices = column_slices(self.columns)
        self.width = sum(w for _, w in self.columns)
        self.capacity = int(capacity)
        self.banks = (np.zeros((self.capacity, self.width)), np.zeros((self.capacity, self.width)))
        self.live = 0
        self.data = self.banks[0]
        self.head = 0
        self.base = 0                     # absolute index of the live bank's first row
        self.other = (0, 0)               # absolute [start, end) the other bank still holds
        self.busy = [False, False]        # a bank handed to the writer and not yet released

    def next_row(self) -> np.ndarray:
        """The row to fill for this cycle (a view); call :meth:`commit` once it is filled."""
        return self.data[self.head % self.capacity]

    def commit(self) -> None:
        self.head += 1

    # ---- loop side -------------------------------------------------------------------------
    def can_freeze(self) -> bool:
        return not self.busy[1 - self.live]

    def freeze(self) -> tuple[int, int, int] | None:
        """Hand the live bank over: (bank, first row, end row) absolute; None while the other is busy."""
        nxt = 1 - self.live
        if self.busy[nxt]:
            return None
        bank, head = self.live, self.head
        start = max(self.base, head - self.capacity)
        self.busy[bank] = True
        self.other = (start, head)
        self.live, self.data, self.base = nxt, self.banks[nxt], head
        return bank, start, head

    # ---- writer side -----------------------------------------------------------------------
    def release(self, bank: int) -> None:
        self.busy[bank] = False

    def _span(self, bank_start: int, bank_end: int, start: int, end: int, data: np.ndarray) -> list[np.ndarray]:
        lo, hi = max(start, bank_start), min(end, bank_end)
        if lo >= hi:
            return []
        a, n = lo % self.capacity, hi - lo
        if a + n <= self.capacity:
            return [data[a:a + n]]
        return [data[a:], data[:a + n - self.capacity]]

    def frozen_rows(self, frozen: tuple[int, int, int], end: int, n: int) -> np.ndarray:
        """A copy of the last ``n`` rows before absolute ``end`` held by a frozen bank (see :meth:`freeze`)."""
        bank, start, stop = frozen
        parts = self._span(start, stop, max(start, end - n), min(end, stop), self.banks[bank])
        return np.concatenate(parts) if parts else self.data[:0].copy()

    def rows(self, start: int, end: int | None = None) -> tuple[np.ndarray, int]:
        """A copy of absolute rows [start, end) still held (end default: head), and how many are gone."""
        head = self.head
        end = head if end is None else min(end, head)
        start = max(start, 0)
        if end <= start:
            return self.data[:0].copy(), 0
        live_start = max(self.base, head - self.capacity)
        o_start, o_end = self.other
        if live_start > self.base:  # the live bank wrapped: the other bank's rows are not contiguous
            o_start = o_end = 0
        parts = self._span(o_start, o_end, start, end, self.banks[1 - self.live]) + \
            self._span(live_start, head, start, end, self.data)
        out = np.concatenate(parts) if parts else self.data[:0].copy()
        if len(parts) == 1:
            out = out.copy()
        return out, (end - start) - out.shape[0]

    def last(self, n: int) -> np.ndarray:
        """A copy of the last ``min(n, held)`` rows, oldest first."""
        rows, _ = self.rows(self.head - n)
        return rows

    def since(self, start: int) -> tuple[np.ndarray, int, int]:
        """Rows from absolute index ``start`` to now: (rows, next start, rows lost to overwrite)."""
        head = self.head
        rows, lost = self.rows(start, head)
        return rows, head, lost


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


class TelemetryWriter:
    """The slow thread: logs events, appends the recording, writes black boxes (all off the loop).

    ``blackbox(frozen, end, n, meta)`` is called from the loop at a fault with a bank the loop has
    just frozen (:meth:`Ring.freeze`; no copy on the loop): this thread writes its last ``n`` rows
    before absolute row ``end`` at once (ahead of any event logging), drains the recording from it,
    then releases the bank; ``blackboxes`` lists the paths written.

    Recordings: one Parquet row group per ``rows_per_group`` rows (a second of cycles); a part that
    passes ``max_file_bytes`` is closed and the next begins (:meth:`rotate`, also on SIGHUP); of one
    recording's parts only the newest ``max_files`` are kept. ``cpu_s`` is this thread's CPU time.
    """

    def __init__(self, ring: Ring, events: EventLog, blackbox_dir: str | Path, *, json_output: bool = True,
                 stream: Any = None, poll_s: float = 0.05, rows_per_group: int = 1000,
                 max_file_bytes: int = 256_000_000, max_files: int = 20) -> None:
        from rtctl import logs

        self.ring = ring
        self.events = events
        self.blackbox_dir = Path(blackbox_dir)
        self.poll_s = poll_s
        self.rows_per_group = int(rows_per_group)
        self.max_file_bytes = int(max_file_bytes)
        self.max_files = int(max_files)
        self.log = logs.stream_logger(stream if stream is not None else sys.stdout, json_output=json_output,
                                      name="rtctl.executive")
        self.blackboxes: list[Path] = []
        self.errors: list[str] = []
        self.recording: Path | None = None
        self.recording_parts: deque[Path] = deque()   # the running recording's parts still on disk, oldest first
        self.parts_deleted = 0
        self.records_lost = 0
        self.cpu_s = 0.0
        self._rec: RecordingFile | None = None
        self._rec_base: Path | None = None
        self._rec_part = 0
        self._rec_cursor = 0
        self._pending_bb: deque[tuple[tuple[int, int, int], int, int, dict[str, Any]]] = deque()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._bb_count = 0
        self._lock = threading.Lock()  # between service threads and this thread only; never the loop

    # ---- loop side (cheap) ------------------------------------------------------------------
    def blackbox(self, frozen: tuple[int, int, int], end: int, n: int, meta: dict[str, Any]) -> None:
        self._pending_bb.append((frozen, end, n, meta))
        self._wake.set()

    # ---- control (service threads) ----------------------------------------------------------
    def start(self) -> None:
        # pyarrow loads here, before the loop runs: loaded at the first recording or black box, its
        # import held the interpreter lock for the loop's whole wake-up (measured: `record start` on
        # an IDLE daemon woke the loop 173 ms late; over a bridge of protocol v2, whose watchdog
        # guards the pressurised IDLE rig, 265 ms opened the dump valve)
        import pyarrow.ipc  # noqa: F401
        import pyarrow.parquet  # noqa: F401

        self._thread = threading.Thread(target=self._run, name="rtctl-telemetry", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=10.0)
        self.flush()
        self.stop_recording()

    def start_recording(self, path: str | Path, *, overwrite: bool = True) -> Path:
        """Record every cycle from now into ``path`` (suffix ``.parquet``), files created with mode 0640.

        ``overwrite=False`` (a name a client chose): :class:`FileExistsError` if the file or its
        journal, or a symlink under either name, is already there; nothing is created then. The
        next parts (rotation) never overwrite.
        """
        p = Path(path).with_suffix(".parquet")
        p.parent.mkdir(parents=True, exist_ok=True)
        with self._lock:
            rec = RecordingFile(p, self.ring.columns, self.rows_per_group, overwrite=overwrite)
            self._close_recording()
            self.recording_parts.clear()
            self._rec_base, self._rec_part = p, 0
            self._rec_cursor = self.ring.head
            self._open_part(p, rec)
        return p

    def stop_recording(self) -> Path | None:
        """Stop recording; the last part's path (None when not recording)."""
        with self._lock:
            self._drain_recording()
            return self._close_recording()

    def rotate(self) -> Path | None:
        """Close the current part and go on in the next (``NAME-<k>.parquet``); None when not recording."""
        with self._lock:
            if self._rec is None:
                return None
            self._drain_recording()
            self._next_part()
            return self.recording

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
            t0 = time.thread_time()
            try:
                self.flush()
            except Exception as exc:  # noqa: BLE001 - the writer must outlive a full disk
                self.errors.append(f"telemetry writer: {exc}")
                self.log.error("telemetry_writer_failed", error=f"{type(exc).__name__}: {exc}",
                               recording=str(self.recording) if self.recording else None)
            self.cpu_s += time.thread_time() - t0

    def _write_blackboxes(self) -> None:
        while self._pending_bb:
            frozen, end, n, meta = self._pending_bb.popleft()
            self._bb_count += 1
            try:
                rows = self.ring.frozen_rows(frozen, end, n)
                self.blackbox_dir.mkdir(parents=True, exist_ok=True)
                name = f"blackbox-{int(time.time())}-{self._bb_count:03d}-{meta.get('fault', 'fault').lower()}.parquet"
                path = self.blackbox_dir / name
                self._save(path, rows, meta)
                self.blackboxes.append(path)
                self.log.warning("blackbox_written", path=str(path), rows=int(rows.shape[0]), **meta)
            except OSError as exc:
                self.errors.append(f"black box not written to {self.blackbox_dir}: {exc}")
                self.log.error("blackbox_failed", error=str(exc), **meta)
            finally:
                try:
                    self._drain_recording()  # the recording's rows in the frozen bank, before it is reused
                except OSError as exc:
                    self.errors.append(f"recording: {exc}")
                finally:
                    self.ring.release(frozen[0])

    def _save(self, path: Path, rows: np.ndarray, meta: dict[str, Any]) -> None:
        write_blackbox(path, rows, self.ring.columns, meta, self.rows_per_group)

    def _log_events(self) -> None:
        for event, t_s, fields in self.events.drain():
            level = fields.pop("level", "info")
            getattr(self.log, level)(event, t_s=round(t_s, 6), **fields)

    def _drain_recording(self) -> None:
        if self._rec is None:
            return
        rows, self._rec_cursor, lost = self.ring.since(self._rec_cursor)
        self.records_lost += lost
        if rows.size:
            self._rec.append(rows)
            if self._rec.size_bytes >= self.max_file_bytes:
                self._next_part()

    def _open_part(self, path: Path, rec: RecordingFile | None = None) -> None:
        self._rec = rec or RecordingFile(path, self.ring.columns, self.rows_per_group, overwrite=False)
        self.recording = path
        self.recording_parts.append(path)
        while len(self.recording_parts) > self.max_files:
            old = self.recording_parts.popleft()
            try:
                old.unlink()
                self.parts_deleted += 1
            except FileNotFoundError:
                pass

    def _next_part(self) -> None:
        self._close_recording_file()
        base = self._rec_base
        assert base is not None
        for _ in range(1000):  # a name already taken (someone else's file) is skipped, never overwritten
            self._rec_part += 1
            try:
                self._open_part(base.with_name(f"{base.stem}-{self._rec_part}{base.suffix}"))
                break
            except FileExistsError:
                continue
        else:
            raise FileExistsError(errno.EEXIST, "every part name tried is taken", str(base))
        self.log.info("recording_rotated", path=str(self.recording), part=self._rec_part)

    def _close_recording_file(self) -> Path | None:
        p = self.recording
        rec, self._rec, self.recording = self._rec, None, None
        if rec is not None:
            rec.close()
        return p

    def _close_recording(self) -> Path | None:
        p = self._close_recording_file()
        self._rec_base = None
        return p


def load_blackbox(path: str | Path) -> tuple[Recording, dict[str, Any]]:
    """A black box as (its columns like :func:`load_recording`, its meta: fault, cause, t_s, state,
    cycle of the cycle that detected the fault): the one loader, read for the campaign's checker."""
    rec = load_recording(path)
    return rec, dict(rec.meta)
