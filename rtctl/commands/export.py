"""``rtctl export FILE (--csv | --parquet) [-o OUT]``: a recording or black box as CSV or Parquet.

FILE is a recording or black box (``.parquet``), a crash journal (``.arrows``: the rows of a
recording whose writer was killed, written out as a complete Parquet file with ``--parquet``) or a
raw numpy file of an older rtctl (``NAME.bin`` beside ``NAME.json``, or a ``.npz`` black box),
which is read here and nowhere else. The rows are streamed (a long recording is never held whole),
with a progress bar on a terminal for a long one (:data:`PROGRESS_MIN_ROWS`). OUT (default: FILE with the new
suffix; ``NAME.recovered.parquet`` for a journal) must not exist.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from rtctl.cli import UsageError

_CHUNK_ROWS = 1000  # one second at 1 kHz: the row group of what --parquet writes from a raw file
#: A progress bar (on a terminal) from this many rows (100 s at 1 kHz; a journal, whose length is
#: unknown, always has one).
PROGRESS_MIN_ROWS = 100_000


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="write a recording or black box (also an old .bin/.npz) as CSV or Parquet",
                       description=__doc__.split("\n\n")[0] if __doc__ else None)
    p.add_argument("file", metavar="FILE", help="recording (.parquet), crash journal (.arrows) or old .bin/.npz")
    fmt = p.add_mutually_exclusive_group(required=True)
    fmt.add_argument("--csv", action="store_const", const="csv", dest="format", help="write CSV (a header row)")
    fmt.add_argument("--parquet", action="store_const", const="parquet", dest="format", help="write Parquet")
    p.add_argument("-o", "--output", metavar="OUT", help="output file (default: FILE with the new suffix)")
    p.set_defaults(func=run)


def _legacy(path: Path) -> tuple[list[tuple[str, int]], dict[str, Any], str, int, Iterator[np.ndarray]]:
    """(columns, meta, kind, rows, chunks of ring rows) of an old raw numpy recording or black box."""
    if path.suffix == ".npz":
        try:
            with np.load(path) as z:
                rows, columns, meta = z["rows"], json.loads(str(z["columns"])), json.loads(str(z["meta"]))
        except (OSError, ValueError, KeyError) as exc:
            raise UsageError(f"{path}: not an rtctl black box (.npz with rows, columns, meta): {exc}") from exc
        cols = [(str(g), int(w)) for g, w in columns]
        return cols, meta, "blackbox", rows.shape[0], (rows[k:k + _CHUNK_ROWS] for k in range(0, rows.shape[0], _CHUNK_ROWS))
    bin_path, layout = path.with_suffix(".bin"), path.with_suffix(".json")
    try:
        doc = json.loads(layout.read_text())
        cols = [(str(g), int(w)) for g, w in doc["columns"]]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise UsageError(f"{layout}: the column layout of {bin_path.name} is missing or unreadable: {exc}") from exc
    if doc.get("dtype", "<f8") != "<f8":
        raise UsageError(f"{layout}: dtype {doc.get('dtype')!r}, expected '<f8'")
    width = sum(w for _, w in cols)
    size = bin_path.stat().st_size if bin_path.exists() else -1
    if size < 0:
        raise UsageError(f"{bin_path}: no such file")
    n = size // (8 * width)
    if n == 0:
        return cols, {}, "recording", 0, iter(())
    data = np.memmap(bin_path, dtype="<f8", mode="r", shape=(n, width))  # a cut last row is dropped
    return cols, {}, "recording", n, (np.asarray(data[k:k + _CHUNK_ROWS]) for k in range(0, n, _CHUNK_ROWS))


def _source(path: Path) -> tuple[Any, int | None, Iterator[Any]]:
    """(Arrow schema, rows or None, Arrow tables/batches) of any input FILE."""
    from rtctl.executive import recording as rec

    if path.suffix in (".bin", ".json", ".npz"):
        cols, meta, kind, n, chunks = _legacy(path)
        schema = rec.arrow_schema(cols, kind, meta)
        return schema, n, (rec.to_table(c, schema) for c in chunks)
    try:
        doc, n, batches, _ = rec.open_batches(path)
    except rec.RecordingError as exc:
        raise UsageError(str(exc)) from exc
    cols = [(str(g), int(w)) for g, w in doc["columns"]]
    return rec.arrow_schema(cols, doc.get("kind", "recording"), doc.get("meta")), n, batches


class _NoBar:
    """What ``export`` uses of tqdm, doing nothing (tqdm is not installed)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        pass

    def __enter__(self) -> "_NoBar":
        return self

    def __exit__(self, *exc: Any) -> None:
        pass

    def update(self, n: int) -> None:
        pass


def _output(path: Path, fmt: str, given: str | None) -> Path:
    if given:
        out = Path(given)
    elif path.suffix == ".arrows" and fmt == "parquet":
        out = path.with_suffix(".recovered.parquet")
    else:
        out = path.with_suffix("." + fmt)
    if out.exists():
        raise UsageError(f"{out} exists; name another with -o OUT")
    return out


def run(args: argparse.Namespace) -> int:
    import pyarrow as pa
    import pyarrow.csv as pacsv
    try:
        from tqdm import tqdm  # the [offline] extra; a rig install exports without a bar
    except ImportError:
        tqdm = _NoBar

    from rtctl.executive import recording as rec

    path = Path(args.file)
    if not path.exists() and not (path.suffix == ".bin" and path.with_suffix(".json").exists()):
        raise UsageError(f"{path}: no such file")
    schema, n, tables = _source(path)
    out = _output(path, args.format, args.output)
    tmp = out.with_name(out.name + ".partial")
    done = 0
    quiet = None if n is None or n >= PROGRESS_MIN_ROWS else True  # None: tqdm shows it on a terminal only
    with tqdm(total=n, unit="row", unit_scale=True, desc=out.name, file=sys.stderr, disable=quiet) as bar:
        try:
            with open(tmp, "xb") as f:
                if args.format == "csv":
                    writer: Any = pacsv.CSVWriter(f, schema)
                else:
                    writer = rec.parquet_writer(f, schema)
                for t in tables:
                    if isinstance(t, pa.RecordBatch):
                        t = pa.Table.from_batches([t])
                    t = t.replace_schema_metadata(schema.metadata)
                    if args.format == "csv":
                        writer.write(t)
                    else:
                        writer.write_table(t, row_group_size=max(1, t.num_rows))
                    done += t.num_rows
                    bar.update(t.num_rows)
                writer.close()
            tmp.replace(out)
        finally:
            tmp.unlink(missing_ok=True)
    print(f"export: {done} rows to {out}", file=sys.stderr)
    return 0
