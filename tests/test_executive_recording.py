"""Recordings and black boxes as Parquet: what is written reads back exactly (through rtctl's
loader and through DuckDB, a standard tool), the column names carry units, a writer killed with
SIGKILL loses at most the last row group, parts rotate by size and only the newest are kept (black
boxes never go), and ``rtctl export`` converts recordings (also the old raw numpy files) to CSV
and Parquet."""

from __future__ import annotations

import csv
import io
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rtctl.cli import main
from rtctl.executive.recording import RecordingError, flat_columns
from rtctl.executive.telemetry import COLUMNS, EventLog, Ring, TelemetryWriter, load_recording

ROOT = Path(__file__).resolve().parents[1]


def _fill(ring: Ring, n: int) -> None:
    """``n`` rows whose every value is a known function of the cycle (checkable after any round trip)."""
    k = np.arange(ring.head, ring.head + n)
    block = np.sin(0.001 * k[:, None] * (1 + np.arange(ring.width))) * 1e3
    sl = ring.slices
    block[:, sl["t_s"]] = k[:, None] * 1e-3
    block[:, sl["cycle"]] = k[:, None]
    block[:, sl["state"]] = k[:, None] % 6
    block[:, sl["fault"]] = k[:, None] % 14
    block[:, sl["fresh"]] = k[:, None] % 2
    ring.data[k % ring.capacity] = block
    ring.head += n


def _expected(ring: Ring, start: int, n: int) -> np.ndarray:
    r = Ring(ring.capacity)
    r.head = start
    _fill(r, n)
    return r.rows(start)[0]


def _writer(tmp_path: Path, ring: Ring, **kw) -> TelemetryWriter:
    return TelemetryWriter(ring, EventLog(64), tmp_path / "bb", stream=io.StringIO(), **kw)


def test_recording_reads_back_exactly_through_the_loader_and_duckdb(tmp_path) -> None:
    duckdb = pytest.importorskip("duckdb")
    ring = Ring(3000)
    w = _writer(tmp_path, ring, rows_per_group=1000)
    _fill(ring, 10)                      # before the recording starts: not recorded
    p = w.start_recording(tmp_path / "rec")
    for _ in range(5):
        _fill(ring, 500)
        w.flush()
    assert w.stop_recording() == p and p.suffix == ".parquet" and not p.with_suffix(".arrows").exists()
    d = load_recording(p)
    np.testing.assert_array_equal(d.rows, _expected(ring, 10, 2500))
    assert d["pose"].shape == (2500, 6) and d["t_s"][0] == pytest.approx(0.010)
    # a standard tool: DuckDB reads the file as it is, by the unit-carrying column names
    con = duckdb.connect()
    n, s_cur, s_roll, states = con.execute(
        f"select count(*), sum(current_ma_1), sum(pose_roll_rad), count(distinct state) from '{p}'").fetchone()
    sl = ring.slices
    assert n == 2500 and states == 6
    assert s_cur == pytest.approx(d.rows[:, sl["currents_ma"].start].sum())
    assert s_roll == pytest.approx(d.rows[:, sl["pose"].start + 3].sum())
    # one row group per second of cycles (3 groups: 1000, 1000, 500)
    import pyarrow.parquet as pq

    pf = pq.ParquetFile(p)
    assert [pf.metadata.row_group(i).num_rows for i in range(pf.metadata.num_row_groups)] == [1000, 1000, 500]
    names = pf.schema_arrow.names
    for col in ("t_s", "cycle", "state", "pose_x_m", "pose_roll_rad", "ref_wz_radps", "cmd_length_m_1",
                "meas_length_m_6", "load_pressure_pa_3", "current_ma_1", "lateness_us"):
        assert col in names
    assert pf.schema_arrow.field("load_pressure_pa_3").metadata[b"unit"] == b"Pa"
    assert len(names) == ring.width == len(flat_columns(COLUMNS))


_KILLED_WRITER = r"""
import io, sys, time
sys.path.insert(0, sys.argv[2])
from tests.test_executive_recording import _fill, _writer
from pathlib import Path
from rtctl.executive.telemetry import Ring
ring = Ring(5000)
w = _writer(Path(sys.argv[1]), ring, rows_per_group=100)
w.start_recording(Path(sys.argv[1]) / "rec")
_fill(ring, 550)
w.flush()                       # five row groups written, 50 rows buffered
print("written", flush=True)
time.sleep(60)
"""


def test_recording_cut_by_sigkill_loses_at_most_the_last_row_group(tmp_path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    proc = subprocess.Popen([sys.executable, "-c", _KILLED_WRITER, str(tmp_path), str(ROOT)],
                            stdout=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        assert proc.stdout.readline().strip() == "written"
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        proc.kill()
    p = tmp_path / "rec.parquet"
    with pytest.raises((pa.ArrowInvalid, OSError)):
        pq.ParquetFile(p)        # the premise: Parquet alone has no footer yet
    d = load_recording(p)        # read from the journal beside it
    assert d.recovered
    ring = Ring(5000)
    np.testing.assert_array_equal(d.rows, _expected(ring, 0, 500))  # 5 groups; the 50 buffered rows lost
    # the journal also becomes a complete Parquet file (`rtctl export`), without touching the cut file
    assert main(["export", str(tmp_path / "rec.arrows"), "--parquet"]) == 0
    fixed = tmp_path / "rec.recovered.parquet"
    assert pq.ParquetFile(fixed).metadata.num_rows == 500
    np.testing.assert_array_equal(load_recording(fixed).rows, d.rows)


def test_journal_cut_mid_batch_keeps_the_batches_before_it(tmp_path) -> None:
    ring = Ring(3000)
    w = _writer(tmp_path, ring, rows_per_group=100)
    w.start_recording(tmp_path / "rec")
    _fill(ring, 300)
    w.flush()
    journal = tmp_path / "rec.arrows"
    data = journal.read_bytes()
    w.stop_recording()
    cut = tmp_path / "cut.arrows"
    cut.write_bytes(data[: len(data) - 200])  # the last batch cut short
    d = load_recording(cut)
    np.testing.assert_array_equal(d.rows, _expected(ring, 0, 200))


def test_parts_rotate_by_size_keep_the_newest_and_never_delete_black_boxes(tmp_path) -> None:
    ring = Ring(3000)
    w = _writer(tmp_path, ring, rows_per_group=100, max_file_bytes=60_000, max_files=3)
    w.start_recording(tmp_path / "rec")
    _fill(ring, 100)
    w.flush()
    frozen = ring.freeze()
    w.blackbox(frozen, ring.head, 100, {"fault": "REQUESTED", "cause": "test", "cycle": ring.head})
    w.flush()
    for _ in range(40):
        _fill(ring, 100)
        w.flush()
    last = w.stop_recording()
    parts = sorted(tmp_path.glob("rec*.parquet"), key=lambda p: load_recording(p).rows[0, 1])
    assert len(parts) == 3 and w.parts_deleted > 0 and parts[-1] == last
    assert [p.name for p in parts[:-1]] == [f"rec-{w._rec_part - 2}.parquet", f"rec-{w._rec_part - 1}.parquet"]
    assert not (tmp_path / "rec.parquet").exists()  # the oldest part went
    rows = np.concatenate([load_recording(p).rows for p in parts])
    assert np.all(np.diff(rows[:, 1]) == 1) and rows[-1, 1] == ring.head - 1  # the newest parts, no gap
    for p in parts[:-1]:
        size = p.stat().st_size
        assert 60_000 <= size < 60_000 + 40_000, size  # closed once past the cap: at most a group over
    boxes = list((tmp_path / "bb").glob("*.parquet"))
    assert len(boxes) == 1 and load_recording(boxes[0]).kind == "blackbox"


def test_sighup_rotation_continues_in_the_next_part(tmp_path) -> None:
    ring = Ring(3000)
    w = _writer(tmp_path, ring, rows_per_group=100)
    first = w.start_recording(tmp_path / "rec")
    _fill(ring, 250)
    second = w.rotate()
    _fill(ring, 130)
    w.stop_recording()
    a, b = load_recording(first).rows, load_recording(second).rows
    assert second.name == "rec-1.parquet"
    np.testing.assert_array_equal(np.concatenate([a, b]), _expected(ring, 0, 380))


def test_black_box_is_written_whole_with_its_fault(tmp_path) -> None:
    duckdb = pytest.importorskip("duckdb")
    ring = Ring(3000)
    w = _writer(tmp_path, ring)
    _fill(ring, 1200)
    frozen = ring.freeze()
    w.blackbox(frozen, ring.head, 1000, {"fault": "OVERRUN", "cause": "3 overruns", "cycle": ring.head})
    w.flush()
    (p,) = w.blackboxes
    assert p.name.endswith("-overrun.parquet") and not list(p.parent.glob("*.partial"))
    d = load_recording(p)
    assert d.meta == {"fault": "OVERRUN", "cause": "3 overruns", "cycle": 1200}
    np.testing.assert_array_equal(d.rows, _expected(ring, 200, 1000))
    assert duckdb.connect().execute(f"select min(cycle), max(cycle) from '{p}'").fetchone() == (200, 1199)
    assert "blackbox_written" in w.log._logger._file.getvalue()


def test_old_raw_files_are_read_by_export_only(tmp_path, capsys) -> None:
    ring = Ring(2000)
    _fill(ring, 1500)
    rows = ring.rows(0)[0]
    # the old formats, as the previous writer wrote them
    (tmp_path / "old.json").write_text(json.dumps({"columns": ring.columns, "dtype": "<f8"}))
    (tmp_path / "old.bin").write_bytes(np.ascontiguousarray(rows, dtype="<f8").tobytes() + b"\0" * 13)  # cut row
    np.savez(tmp_path / "bb.npz", rows=rows[-300:], columns=json.dumps(ring.columns),
             meta=json.dumps({"fault": "ESTOP", "cause": "button"}))
    with pytest.raises(RecordingError, match="rtctl export"):
        load_recording(tmp_path / "old.bin")
    assert main(["export", str(tmp_path / "old.bin"), "--parquet"]) == 0
    np.testing.assert_array_equal(load_recording(tmp_path / "old.parquet").rows, rows)
    assert main(["export", str(tmp_path / "bb.npz"), "--parquet"]) == 0
    box = load_recording(tmp_path / "bb.parquet")
    assert box.kind == "blackbox" and box.meta["fault"] == "ESTOP"
    np.testing.assert_array_equal(box.rows, rows[-300:])
    assert main(["export", str(tmp_path / "old.parquet"), "--csv"]) == 0
    with open(tmp_path / "old.csv", newline="") as f:
        table = list(csv.reader(f))
    assert table[0][:3] == ["t_s", "cycle", "state"] and "current_ma_6" in table[0] and len(table) == 1501
    j = table[0].index("pose_roll_rad")
    assert [float(r[j]) for r in table[1:]] == pytest.approx(rows[:, ring.slices["pose"].start + 3], rel=1e-15)
    capsys.readouterr()


def test_export_bad_input_exits_2_naming_the_file(tmp_path, capsys) -> None:
    assert main(["export", str(tmp_path / "none.parquet"), "--csv"]) == 2
    assert "none.parquet: no such file" in capsys.readouterr().err
    junk = tmp_path / "junk.parquet"
    junk.write_bytes(b"not parquet at all")
    assert main(["export", str(junk), "--csv"]) == 2
    err = capsys.readouterr().err
    assert "junk.parquet: not a complete Parquet file" in err and "Traceback" not in err
    ring = Ring(100)
    w = _writer(tmp_path, ring)
    p = w.start_recording(tmp_path / "r")
    _fill(ring, 10)
    w.stop_recording()
    (tmp_path / "r.csv").write_text("taken")
    assert main(["export", str(p), "--csv"]) == 2
    assert "r.csv exists" in capsys.readouterr().err
    assert (tmp_path / "r.csv").read_text() == "taken"


def _export_on_a_terminal(path: Path) -> str:
    """Run ``rtctl export PATH --csv`` with stderr on a pty; what it wrote there."""
    import fcntl
    import pty
    import struct
    import termios

    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))  # a new pty is 0 columns wide
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "rtctl", "export", str(path), "--csv"], stderr=slave,
                            stdout=subprocess.DEVNULL, env=env, cwd=path.parent)
    os.close(slave)
    out = b""
    while True:
        try:
            chunk = os.read(master, 4096)
        except OSError:  # EIO once the child closed the pty
            break
        if not chunk:
            break
        out += chunk
    assert proc.wait(120) == 0
    os.close(master)
    return out.decode(errors="replace")


def test_export_shows_a_progress_bar_on_a_terminal_for_long_recordings(tmp_path) -> None:
    from rtctl.commands.export import PROGRESS_MIN_ROWS

    ring = Ring(2000)
    w = _writer(tmp_path, ring, rows_per_group=1000)
    long = w.start_recording(tmp_path / "long")
    for _ in range(PROGRESS_MIN_ROWS // 1000):
        _fill(ring, 1000)
        w.flush()
    w.stop_recording()
    short = w.start_recording(tmp_path / "short")
    _fill(ring, 1000)
    w.stop_recording()
    text = _export_on_a_terminal(long)
    assert f"export: {PROGRESS_MIN_ROWS} rows" in text
    assert "long.csv: 100%" in text and "row" in text, text[-500:]
    text = _export_on_a_terminal(short)
    assert "export: 1000 rows" in text and "%" not in text, text


_LOCKED_ARROW = r"""
import ctypes, json, sys
libc = ctypes.CDLL("libc.so.6", use_errno=True)
if libc.mlockall(3) != 0:            # MCL_CURRENT | MCL_FUTURE, as executive.lock_memory does
    print(json.dumps({"locked": False})); sys.exit(0)
def rss_kb():
    return next(int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmRSS"))
import numpy as np
if sys.argv[1] == "rtctl":           # the daemon's way: the recording module, then its writer
    from rtctl.executive import recording
    import pyarrow as pa
    schema = pa.schema([pa.field("t_s", pa.float64()), pa.field("cycle", pa.int64())])
    write = lambda path, table: recording.parquet_writer(path, schema).write_table(table)
else:                                # pyarrow as it comes
    import pyarrow as pa, pyarrow.parquet as pq
    write = lambda path, table: pq.write_table(table, path, compression="zstd")
before = rss_kb()
write(sys.argv[2], pa.table({"t_s": np.arange(1000.0), "cycle": np.arange(1000)}))
print(json.dumps({"locked": True, "grew_kb": rss_kb() - before, "pool": pa.default_memory_pool().backend_name}))
"""


def test_the_recordings_arrow_pool_does_not_lock_a_gigabyte(tmp_path) -> None:
    """Under mlockall (executive.lock_memory, on by default) pyarrow's default pool, mimalloc,
    maps a 1 GiB arena at its first buffer and the lock faults it in whole: the daemon held 1.7 GB
    resident. The recording module has Arrow load with the system allocator; a Parquet write
    through its writer then costs nothing like it. pyarrow as it comes is run too, so that the
    bound can fail."""
    def run(which: str) -> dict:
        r = subprocess.run([sys.executable, "-c", _LOCKED_ARROW, which, str(tmp_path / f"{which}.parquet")],
                           capture_output=True, text=True, timeout=120, env={k: v for k, v in os.environ.items()
                                                                             if k != "ARROW_DEFAULT_MEMORY_POOL"})
        assert r.returncode == 0, r.stderr
        return json.loads(r.stdout)

    ours = run("rtctl")
    if not ours["locked"]:
        pytest.skip("mlockall is not permitted here (RLIMIT_MEMLOCK)")
    assert ours["pool"] == "system" and ours["grew_kb"] < 64 * 1024, ours
    theirs = run("pyarrow")
    assert theirs["grew_kb"] > 512 * 1024, theirs     # what the fix is for
