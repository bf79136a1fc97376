"""Recording and black-box files: Parquet, one row group per second, units in the column names.

A recording is ``NAME.parquet``: one flat column per ring value (``pose_x_m``, ``current_ma_1``, ...;
see :func:`flat_columns`), float64 except ``cycle`` (int64), ``state`` and ``fault`` (int8, the
enums' values) and ``fresh`` (bool); zstd-compressed, floats byte-stream-split, one row group per
``rows_per_group`` rows (one second of cycles). pandas, DuckDB, polars and PlotJuggler read it as it
is. The schema metadata key ``rtctl.recording`` holds JSON: the ring layout (so that
:func:`load_recording` rebuilds the ring's rows), the units, the state and fault names and, for a
black box, the fault that wrote it.

Parquet writes its index (the footer) only when a file is closed: while a recording is written,
each row group also goes to ``NAME.arrows``, an Arrow IPC stream of the same columns (self-delimited
batches, zstd), which is removed when the Parquet file is closed. A process killed mid-recording
leaves a Parquet file without a footer and the journal; :func:`load_recording` reads the journal
then, up to its last complete batch (at most one row group, one second, is lost), and
``rtctl export NAME.arrows --parquet`` writes the complete Parquet file.

A black box is written whole to ``NAME.parquet.partial``, synced, then renamed: it is complete or
absent, never half written.
"""

from __future__ import annotations

import errno
import json
import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["META_KEY", "FORMAT_VERSION", "RecordingError", "Recording", "RecordingFile", "flat_columns",
           "arrow_schema", "to_table", "parquet_writer", "write_blackbox", "load_recording", "open_batches", "table_to_rows"]

META_KEY = b"rtctl.recording"
FORMAT_VERSION = 1
COMPRESSION = "zstd"
COMPRESSION_LEVEL = 3    # levels 1..6 measured within 2 % of each other in size on a 27 s run

_AXES_M_RAD = (("x", "m"), ("y", "m"), ("z", "m"), ("roll", "rad"), ("pitch", "rad"), ("yaw", "rad"))
_AXES_VEL = (("vx", "mps"), ("vy", "mps"), ("vz", "mps"), ("wx", "radps"), ("wy", "radps"), ("wz", "radps"))
_UNIT_TEXT = {"m": "m", "rad": "rad", "mps": "m/s", "radps": "rad/s", "pa": "Pa", "ma": "mA", "us": "µs", "s": "s"}

#: Ring column group -> (flat column names, their units). Groups not listed: ``NAME`` or ``NAME_<k>``.
_FLAT: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "t_s": (("t_s",), ("s",)),
    "cycle": (("cycle",), ("1",)),
    "state": (("state",), ("enum State",)),
    "fault": (("fault",), ("enum Fault",)),
    "lateness_us": (("lateness_us",), ("µs",)),
    "compute_us": (("compute_us",), ("µs",)),
    "plant_us": (("plant_us",), ("µs",)),
    "fresh": (("fresh",), ("bool",)),
    "ref_pose": (tuple(f"ref_{a}_{u}" for a, u in _AXES_M_RAD), tuple(u for _, u in _AXES_M_RAD)),
    "ref_velocity": (tuple(f"ref_{a}_{u}" for a, u in _AXES_VEL), tuple(_UNIT_TEXT[u] for _, u in _AXES_VEL)),
    "cmd_lengths_m": (tuple(f"cmd_length_m_{i}" for i in range(1, 7)), ("m",) * 6),
    "meas_lengths_m": (tuple(f"meas_length_m_{i}" for i in range(1, 7)), ("m",) * 6),
    "pressures_pa": (tuple(f"load_pressure_pa_{i}" for i in range(1, 7)), ("Pa",) * 6),
    "pose": (tuple(f"pose_{a}_{u}" for a, u in _AXES_M_RAD), tuple(u for _, u in _AXES_M_RAD)),
    "currents_ma": (tuple(f"current_ma_{i}" for i in range(1, 7)), ("mA",) * 6),
    "target_pose": (tuple(f"target_{a}_{u}" for a, u in _AXES_M_RAD), tuple(u for _, u in _AXES_M_RAD)),
}
_TYPES = {"cycle": "int64", "state": "int8", "fault": "int8", "fresh": "bool_"}


# pyarrow's own default pool, mimalloc, maps a 1 GiB arena at its first buffer, which
# ``mlockall(MCL_FUTURE)`` (``executive.lock_memory``) then locks and faults in whole: the daemon held
# 1.7 GB resident. Arrow's C++ code (the Parquet writer among it) takes its default pool from this
# variable when pyarrow loads, so it is set here, before any function of this module imports pyarrow
# (``pa.set_memory_pool`` would reach only the Python-level calls). Measured: a Parquet write under
# mlockall grows the process by 1026 MiB with mimalloc and by 2 MiB with the system allocator.
os.environ.setdefault("ARROW_DEFAULT_MEMORY_POOL", "system")


class RecordingError(Exception):
    """A file that is not a readable rtctl recording (the message names the file and what is wrong)."""


def flat_columns(columns: Sequence[tuple[str, int]]) -> list[tuple[str, str, str, int]]:
    """(flat name, unit, arrow type name, ring column index) of each ring column, in ring order."""
    out, k = [], 0
    for group, width in columns:
        names, units = _FLAT.get(group, ((group,) if width == 1 else tuple(f"{group}_{i}" for i in range(1, width + 1)),
                                         ("",) * width))
        if len(names) != width:
            raise ValueError(f"ring column {group!r} has width {width}, its flat names {len(names)}")
        for i, (name, unit) in enumerate(zip(names, units)):
            out.append((name, unit, _TYPES.get(name, "float64"), k + i))
        k += width
    return out


def _meta_doc(columns: Sequence[tuple[str, int]], kind: str, meta: dict[str, Any] | None) -> dict[str, Any]:
    from .states import Fault, State

    flat = flat_columns(columns)
    return {"format": FORMAT_VERSION, "kind": kind, "columns": [[g, int(w)] for g, w in columns],
            "units": {name: unit for name, unit, _, _ in flat},
            "states": {s.name: int(s) for s in State}, "faults": {f.name: int(f) for f in Fault},
            "meta": meta or {}}


def arrow_schema(columns: Sequence[tuple[str, int]], kind: str = "recording", meta: dict[str, Any] | None = None):
    """The Arrow schema of a file of these ring columns; each field's metadata holds its unit."""
    import pyarrow as pa

    fields = [pa.field(name, getattr(pa, typ)(), nullable=False, metadata={"unit": unit})
              for name, unit, typ, _ in flat_columns(columns)]
    return pa.schema(fields, metadata={META_KEY: json.dumps(_meta_doc(columns, kind, meta))})


def to_table(rows: np.ndarray, schema: Any) -> Any:
    """Ring rows (n, width) float64 as an Arrow table of ``schema`` (one contiguous copy, then views)."""
    import pyarrow as pa

    cols = np.ascontiguousarray(rows.T)
    arrays = []
    for j, field in enumerate(schema):
        c = cols[j]
        if field.type == pa.bool_():
            c = c != 0.0
        elif field.type != pa.float64():
            c = c.astype(field.type.to_pandas_dtype())
        arrays.append(pa.array(c, type=field.type))
    return pa.Table.from_arrays(arrays, schema=schema)


def parquet_writer(where: Any, schema: Any):
    import pyarrow as pa
    import pyarrow.parquet as pq

    floats = [f.name for f in schema if f.type == pa.float64()]
    return pq.ParquetWriter(where, schema, compression=COMPRESSION, compression_level=COMPRESSION_LEVEL,
                            use_dictionary=False, use_byte_stream_split=floats,
                            write_statistics=["t_s", "cycle"],  # lets DuckDB skip row groups by time
                            column_encoding={"cycle": "DELTA_BINARY_PACKED"})


def _ipc_options():
    import pyarrow.ipc as ipc

    return ipc.IpcWriteOptions(compression=COMPRESSION, use_threads=False)  # one core: the loop has the other


def _open_new(path: Path, overwrite: bool = False) -> Any:
    """A file for writing, mode 0640, as a pyarrow native file (its writes do not take the GIL, which
    the loop thread would otherwise have to hand over). ``overwrite=False``: an existing file, or a
    symlink under the name, is :class:`FileExistsError`; nothing is written through it."""
    import pyarrow as pa

    flags = os.O_WRONLY | os.O_CREAT | os.O_CLOEXEC | (os.O_TRUNC if overwrite else os.O_EXCL | os.O_NOFOLLOW)
    fd = os.open(path, flags, 0o640)
    try:
        f = pa.OSFile(str(path), "wb")
        if not overwrite and os.lstat(path).st_ino != os.fstat(fd).st_ino:  # the name swapped since os.open
            f.close()
            raise FileExistsError(errno.EEXIST, "replaced while being opened", str(path))
    finally:
        os.close(fd)
    return f


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class RecordingFile:
    """One recording file being written: rows are buffered into row groups of ``rows_per_group``
    rows; each full group goes to the journal (``.arrows``) and the Parquet file. :meth:`close`
    writes the last, partial group and the footer and removes the journal."""

    def __init__(self, path: str | Path, columns: Sequence[tuple[str, int]], rows_per_group: int,
                 meta: dict[str, Any] | None = None, *, overwrite: bool = False) -> None:
        import pyarrow.ipc as ipc

        self.path = Path(path)
        self.journal = self.path.with_suffix(".arrows")
        self.width = sum(w for _, w in columns)
        self.rows_per_group = max(1, int(rows_per_group))
        self.schema = arrow_schema(columns, "recording", meta)
        self._buf = np.empty((self.rows_per_group, self.width))
        self._n = 0
        self.rows_written = 0
        self._file = _open_new(self.path, overwrite)
        try:
            self._jfile = _open_new(self.journal, overwrite)
        except OSError:
            self._file.close()
            self.path.unlink()
            raise
        self._pq = parquet_writer(self._file, self.schema)
        self._ipc = ipc.new_stream(self._jfile, self.schema, options=_ipc_options())

    @property
    def size_bytes(self) -> int:
        """Bytes of the Parquet file so far (its footer, a few kB, comes at close)."""
        return self._file.tell()

    def append(self, rows: np.ndarray) -> None:
        """Buffer ring rows (n, width); write every group that fills."""
        k = 0
        n = rows.shape[0]
        while k < n:
            take = min(n - k, self.rows_per_group - self._n)
            self._buf[self._n:self._n + take] = rows[k:k + take]
            self._n += take
            k += take
            if self._n == self.rows_per_group:
                self._write_group()

    def _write_group(self) -> None:
        if self._n == 0:
            return
        table = to_table(self._buf[:self._n], self.schema)
        for batch in table.to_batches():
            self._ipc.write_batch(batch)
        self._jfile.flush()
        self._pq.write_table(table, row_group_size=self._n)
        self._file.flush()
        self.rows_written += self._n
        self._n = 0

    def close(self) -> Path:
        try:
            self._write_group()
            self._pq.close()
            self._file.flush()
        finally:
            self._file.close()
            try:
                self._ipc.close()
            finally:
                self._jfile.close()
        _fsync(self.path)
        self.journal.unlink()  # the Parquet file is complete: the journal is not needed
        return self.path


def write_blackbox(path: str | Path, rows: np.ndarray, columns: Sequence[tuple[str, int]], meta: dict[str, Any],
                   rows_per_group: int) -> Path:
    """Write a complete black-box Parquet file atomically (temp file, fsync, rename, fsync of the folder)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".partial")
    schema = arrow_schema(columns, "blackbox", meta)
    with _open_new(tmp) as f:
        w = parquet_writer(f, schema)
        for k in range(0, max(rows.shape[0], 1), max(1, rows_per_group)):
            w.write_table(to_table(rows[k:k + rows_per_group], schema), row_group_size=max(1, rows_per_group))
        w.close()
    _fsync(tmp)
    os.replace(tmp, path)
    _fsync(path.parent)
    return path


# ---------------------------------------------------------------- reading
class Recording(dict):
    """A recording or black box as ``{ring column group: array}`` (width-1 groups flattened, e.g.
    ``d["t_s"]``; 6-wide ones ``(n, 6)``, e.g. ``d["pose"]``), with ``rows`` (n, width) in the ring's
    layout, ``columns`` (the ring layout), ``meta`` (a black box's fault, cause, t_s, state, cycle),
    ``kind`` ("recording" or "blackbox"), ``path`` and ``recovered`` (read from a crash journal)."""

    rows: np.ndarray
    columns: list[tuple[str, int]]
    meta: dict[str, Any]
    kind: str
    path: Path
    recovered: bool


def _doc(schema: Any, path: Path) -> dict[str, Any]:
    raw = (schema.metadata or {}).get(META_KEY)
    if raw is None:
        raise RecordingError(f"{path}: not an rtctl recording (no {META_KEY.decode()} schema metadata)")
    doc = json.loads(raw)
    if doc.get("format") != FORMAT_VERSION:
        raise RecordingError(f"{path}: recording format {doc.get('format')!r}, this rtctl reads {FORMAT_VERSION}")
    return doc


def table_to_rows(table: Any, columns: Sequence[tuple[str, int]]) -> np.ndarray:
    """An Arrow table or batch of a recording's flat columns as ring rows (n, width) float64."""
    flat = flat_columns(columns)
    rows = np.empty((table.num_rows, len(flat)))
    for name, _, _, k in flat:
        rows[:, k] = table.column(name).to_numpy(zero_copy_only=False)
    return rows


def _journal_batches(path: Path, recovered: list[bool]) -> Iterator[Any]:
    import pyarrow as pa
    import pyarrow.ipc as ipc

    with pa.OSFile(str(path)) as f:
        try:
            reader = ipc.open_stream(f)
        except (pa.ArrowInvalid, OSError) as exc:
            raise RecordingError(f"{path}: not an Arrow IPC stream ({exc})") from exc
        yield reader.schema
        while True:
            try:
                batch = reader.read_next_batch()
            except StopIteration:
                return
            except (pa.ArrowInvalid, OSError):  # cut mid-batch by a crash: the batches before it stand
                recovered[0] = True
                return
            yield batch


def open_batches(path: str | Path) -> tuple[dict[str, Any], int | None, Iterator[Any], bool]:
    """(metadata document, row count or None if unknown, iterator of Arrow batches, from a journal)
    of a recording, black box or journal: for readers that stream (``rtctl export``).

    A ``.parquet`` file without its footer (the writer was killed) is read from its ``.arrows``
    journal beside it."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    p = Path(path)
    if p.suffix == "":
        p = p.with_suffix(".parquet")
    if p.suffix in (".bin", ".npz", ".json"):
        raise RecordingError(f"{p}: a raw numpy recording of an older rtctl; convert it with "
                             f"`rtctl export {p} --parquet`")
    if not p.exists():
        raise RecordingError(f"{p}: no such recording")
    if p.suffix != ".arrows":
        try:
            pf = pq.ParquetFile(p)
        except (pa.ArrowInvalid, OSError) as exc:
            journal = p.with_suffix(".arrows")
            if not journal.exists():
                raise RecordingError(f"{p}: not a complete Parquet file ({exc}) and no journal {journal.name}") from exc
            p = journal
        else:
            doc = _doc(pf.schema_arrow, p)
            return doc, pf.metadata.num_rows, pf.iter_batches(batch_size=65536), False
    flag = [False]
    it = _journal_batches(p, flag)
    schema = next(it)
    doc = _doc(schema, p)

    def batches() -> Iterator[Any]:
        yield from it

    return doc, None, batches(), True


def load_recording(path: str | Path) -> Recording:
    """A recording, black box or crash journal read whole (see :class:`Recording`)."""
    p = Path(path)
    doc, _, batches, journal = open_batches(p)
    columns = [(str(g), int(w)) for g, w in doc["columns"]]
    width = sum(w for _, w in columns)
    parts = [table_to_rows(b, columns) for b in batches]
    rows = np.concatenate(parts) if parts else np.zeros((0, width))
    rec = Recording()
    k = 0
    for name, w in columns:
        rec[name] = rows[:, k] if w == 1 else rows[:, k:k + w]
        k += w
    rec.rows, rec.columns, rec.meta, rec.kind = rows, columns, doc.get("meta", {}), doc.get("kind", "recording")
    rec.path, rec.recovered = p, journal
    return rec
