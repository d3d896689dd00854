"""Writing the tidy tables to files: CSV, parquet or JSON, atomically, with provenance.

A file is written to a temporary name in its directory and renamed into place, so an error
leaves no half-written export. Provenance (batak version, source database, blinding state,
every column's type, unit, meaning and levels) goes into a ``*.meta.json`` sidecar for
CSV, the schema metadata for parquet and the top-level ``meta`` object for JSON. Times are
rounded to the board's 1 us (``schema.rounded``). ``read_table`` reads any of the three
back with the table's column types, so the formats compare equal.

``StudyTables`` builds each table once per run (export_all, the bench, a report). CSV text
is Arrow's CSV writer's (``pyarrow.csv``), a big table's in row pieces formatted on worker
threads. Parquet is the format to choose for the samples table: typed, compressed, and
several times quicker to write and read than its CSV.
``export_all`` writes the samples table on a thread of its own while it does the other
tables and the BIDS tree (``frame_writer``).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
import threading
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pcsv
import pyarrow.parquet as pq

import batak
from batak.analysis import tables as T
from batak.analysis.bids import is_bids_export, mapping_levels, write_bids
from batak.analysis.files import check_target, make_parent, umask
from batak.analysis.load import HUMAN_MAPPING, StudyData, load_samples, load_study
from batak.analysis.samples_table import samples_table
from batak.analysis.schema import (
    COLUMNS,
    DTYPES,
    TABLE_NAMES,
    column_docs,
    conform,
    export_order,
    float32_columns,
    rounded,
)
from batak.analysis.trajectories import default_robot_length
from batak.errors import ExportError
from batak.store.store import Store

FORMATS = ("csv", "parquet", "json")
META_KEY = b"batak"


class StudyTables:
    """The tidy tables of one database read, each built at most once.

    One export run (``export_all``, the bench, a report) shares one instance, so the trials
    table behind trials, stable and adaptation, or the hits behind hits and BIDS, is built
    once. It is a cache of one read: make a new one to see rows written since. Threads may
    share it (``export_all`` builds the samples on one): a table asked for while another
    thread builds it is waited for, not built twice.
    """

    def __init__(self, store: Store, data: StudyData | None = None,
                 robot_length_m: float | None = None) -> None:
        self.store = store
        self.data = data or load_study(store)
        self.robot_length_m = robot_length_m
        self._built: dict[str, Future] = {}
        self._lock = threading.Lock()

    def __getitem__(self, name: str) -> pd.DataFrame:
        if name not in TABLE_NAMES:
            raise ExportError(f"unknown table {name!r}; choose one of {', '.join(TABLE_NAMES)}")
        with self._lock:
            built = self._built.get(name)
            mine = built is None
            if mine:
                built = self._built[name] = Future()
        if mine:
            try:
                built.set_result(self._build(name))
            except BaseException as exc:
                with self._lock:  # not cached: asking again tries again
                    del self._built[name]
                built.set_exception(exc)
                raise
        return built.result()

    def _build(self, name: str) -> pd.DataFrame:
        data = self.data
        if name == "hits":
            return T.hits_table(data)
        if name == "trials":
            return T.trials_table(data)
        if name == "stable":
            return T.stable_table(self["trials"])
        if name == "adaptation":
            return T.adaptation_table(self["trials"])
        length = self.robot_length_m or default_robot_length()
        return samples_table(load_samples(self.store, data), data, length)


def build_table(store: Store, name: str, data: StudyData | None = None,
                robot_length_m: float | None = None) -> pd.DataFrame:
    """The named tidy table from the database (see ``schema.COLUMNS``)."""
    if name not in TABLE_NAMES:
        raise ExportError(f"unknown table {name!r}; choose one of {', '.join(TABLE_NAMES)}")
    return StudyTables(store, data, robot_length_m)[name]


def provenance(data: StudyData, name: str, float32: list[str] | tuple[str, ...] = ()) -> dict:
    """What every export records about where it came from, and every column's type, unit,
    meaning and levels (``schema.column_docs``)."""
    meta = {"software": "batak", "version": batak.__version__, "source_database": data.source,
            "study": data.study_name, "table": name, "blinded": data.blinded,
            "exported_at": datetime.now(UTC).isoformat(timespec="seconds"),
            "columns": column_docs(name, float32, {"mapping": mapping_levels(
                data, HUMAN_MAPPING, "human section: no teleoperation")})}
    if not data.blinded:
        meta["mapping_codes"] = dict(data.key)
    return meta


@contextmanager
def atomic_path(out: Path):
    """Yield a temporary path next to ``out``; rename it onto ``out`` only on success."""
    with atomic_paths(out) as (tmp,):
        yield tmp


@contextmanager
def atomic_paths(*outs: Path):
    """Yield a temporary path next to each of ``outs``; rename them onto ``outs`` only once
    all are written, the first of ``outs`` last (a CSV after the sidecar describing it), so
    a failure while writing leaves none new. An existing target that is not a regular file
    (a folder, a device) is refused before anything is written."""
    for out in outs:
        check_target(out)
    tmps: list[Path] = []
    try:
        for out in outs:
            make_parent(out)
            try:
                fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
            except OSError as exc:
                raise ExportError(f"cannot write in {out.parent}: {exc.strerror or exc}") from exc
            os.close(fd)
            tmps.append(Path(tmp))
        yield tmps
        for tmp in tmps:  # mkstemp makes them 0600; an export is a normal file
            os.chmod(tmp, 0o666 & ~umask())
        for tmp, out in reversed(list(zip(tmps, outs, strict=True))):
            os.replace(tmp, out)
    except BaseException as exc:
        for tmp in tmps:
            tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError):
            raise ExportError(f"cannot write {outs[0]}: {exc.strerror or exc}") from exc
        raise


def sidecar_path(out: Path) -> Path:
    """Where a CSV export's provenance goes: ``hits.csv`` -> ``hits.meta.json``."""
    out = Path(out)
    return out.with_suffix(".meta.json") if out.suffix == ".csv" \
        else out.with_name(out.name + ".meta.json")


def _json_value(v):
    if v is None or v is pd.NA or (isinstance(v, float) and math.isnan(v)):
        return None
    return v.item() if hasattr(v, "item") else v


_CSV_SPECIAL = (",", '"', "\n", "\r")
CSV_PIECE_ROWS = 100_000  # rows of text one thread formats at a time
JSON_CHUNK_ROWS = 20_000  # rows turned into dicts at a time


def _needs_quote(text: str) -> bool:
    return text == "" or any(ch in text for ch in _CSV_SPECIAL) or text != text.strip()


def csv_arrow_table(df: pd.DataFrame) -> pa.Table:
    """The frame as the Arrow table ``write_csv`` writes: booleans as ``True``/``False``."""
    table = pa.Table.from_pandas(df, preserve_index=False)
    for i, field in enumerate(table.schema):
        if pa.types.is_boolean(field.type):
            text = pc.if_else(table.column(i), pa.scalar("True"), pa.scalar("False"))
            table = table.set_column(i, field.name, text)
    return table


def _csv_piece(table: pa.Table, quoting: str) -> pa.Buffer:
    """Some rows as CSV text, by Arrow's writer."""
    sink = pa.BufferOutputStream()
    pcsv.write_csv(table, sink, pcsv.WriteOptions(include_header=False,
                                                  quoting_style=quoting))
    return sink.getvalue()


def _write_csv_body(table: pa.Table, fh, quoting: str) -> None:
    """The rows as CSV text by Arrow's writer, in pieces of ``CSV_PIECE_ROWS`` formatted on
    worker threads (Arrow releases the GIL) and written in order, a few pieces ahead at
    most; a one-piece table on this thread."""
    def piece(lo: int) -> pa.Buffer:
        return _csv_piece(table.slice(lo, CSV_PIECE_ROWS), quoting)

    starts = range(0, table.num_rows, CSV_PIECE_ROWS)
    workers = min(os.cpu_count() or 1, 4)
    if workers < 2 or len(starts) < 2:
        for lo in starts:
            fh.write(piece(lo))
        return
    with ThreadPoolExecutor(workers) as pool:
        pending: deque[Future] = deque()
        try:
            for lo in starts:
                pending.append(pool.submit(piece, lo))
                if len(pending) > workers:
                    fh.write(pending.popleft().result())
            while pending:
                fh.write(pending.popleft().result())
        except BaseException:  # no more pieces formatted for a file being given up
            for future in pending:
                future.cancel()
            raise


def write_csv(df: pd.DataFrame, path: Path) -> None:
    """The frame as CSV: header, then one line per row; empty cells for missing values.

    Cell text is Arrow's CSV writer's (shortest round-trip text for floats, float32 columns
    as float32, integers as digits), booleans ``True``/``False``; unquoted, unless a cell
    needs quotes, then the file is written again with Arrow quoting what needs it. Column
    names that would need quoting, or columns Arrow cannot type, go to pandas' writer.
    """
    csv_writer(df)(path)


def csv_writer(df: pd.DataFrame) -> Callable[[Path], None]:
    """``write_csv`` in two steps: the frame to Arrow now, the returned call writes it."""
    cols = [str(c) for c in df.columns]

    def by_pandas(path: Path) -> None:
        df.to_csv(path, index=False, na_rep="", lineterminator="\n")

    if not cols or any(_needs_quote(c) for c in cols):
        return by_pandas
    try:
        table = csv_arrow_table(df)
    except pa.ArrowException:  # columns Arrow cannot type (e.g. mixed objects)
        return by_pandas
    header = (",".join(cols) + "\n").encode("utf-8")

    def by_arrow(path: Path) -> None:
        try:
            with open(path, "wb") as fh:
                fh.write(header)
                _write_csv_body(table, fh, "none")
        except pa.ArrowInvalid:  # a cell holds a comma, quote or line break: quote those
            with open(path, "wb") as fh:
                fh.write(header)
                _write_csv_body(table, fh, "needed")

    return by_arrow


def write_frame(df: pd.DataFrame, out: Path, fmt: str, meta: dict) -> list[Path]:
    """Write one conformed table atomically; returns the files written."""
    return frame_writer(df, out, fmt, meta)()


def frame_writer(df: pd.DataFrame, out: Path, fmt: str,
                 meta: dict) -> Callable[[], list[Path]]:
    """``write_frame`` in two steps. This call does what holds the GIL throughout (the frame
    to Arrow); for CSV and parquet the returned one writes, in code that mostly releases
    it (Arrow's writers), so another thread can do that part without
    waiting on this one (``export_all``). JSON is Python's ``json`` throughout: its
    second step holds the GIL too."""
    if fmt not in FORMATS:
        raise ExportError(f"unknown format {fmt!r}; choose one of {', '.join(FORMATS)}")
    if fmt == "csv":
        body = csv_writer(df)

        def csv() -> list[Path]:
            side = sidecar_path(out)
            with atomic_paths(out, side) as (tmp, tmp_side):
                body(tmp)
                tmp_side.write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
            return [out, side]

        return csv
    if fmt == "parquet":
        table = pa.Table.from_pandas(df, preserve_index=False)
        table = table.replace_schema_metadata(
            {**(table.schema.metadata or {}), META_KEY: json.dumps(meta).encode("utf-8")})
        # dictionary pages for text (few distinct values); floats rarely repeat enough
        text = [f.name for f in table.schema
                if pa.types.is_string(f.type) or pa.types.is_large_string(f.type)]

        def parquet() -> list[Path]:
            with atomic_path(out) as tmp:
                pq.write_table(table, tmp, use_dictionary=text)
            return [out]

        return parquet

    def json_rows() -> list[Path]:
        # {"meta": ..., "rows": [...]} written a piece of rows at a time: the same text as
        # one json.dumps of the whole, without a dict per row of a 2-million-row table
        with atomic_path(out) as tmp, open(tmp, "w", encoding="utf-8") as f:
            f.write('{"meta": ' + json.dumps(meta, allow_nan=False) + ', "rows": [')
            sep = ""
            for start in range(0, len(df), JSON_CHUNK_ROWS):
                piece = df.iloc[start:start + JSON_CHUNK_ROWS].astype(object)
                for row in piece.to_dict(orient="records"):
                    f.write(sep + json.dumps({k: _json_value(v) for k, v in row.items()},
                                             allow_nan=False))
                    sep = ", "
            f.write("]}\n")
        return [out]

    return json_rows


def export_meta(path: Path, fmt: str) -> dict | None:
    """The provenance of an earlier batak export at ``path`` (the CSV's sidecar, the
    parquet schema's metadata, the JSON's ``meta``), or None if it is not one."""
    try:
        if fmt == "csv":
            meta = json.loads(sidecar_path(path).read_text(encoding="utf-8"))
        elif fmt == "parquet":
            meta = json.loads(pq.read_schema(path).metadata[META_KEY])
        else:
            with open(path, encoding="utf-8") as f:
                head = f.read(1 << 20)  # the meta comes first; rows follow
            if not head.startswith('{"meta": '):
                return None
            meta, _ = json.JSONDecoder().raw_decode(head, len('{"meta": '))
    except (OSError, ValueError, KeyError, TypeError, pa.ArrowException):
        return None
    return meta if isinstance(meta, dict) and meta.get("software") == "batak" else None


def is_export_of(name: str, fmt: str) -> Callable[[Path], bool]:
    """Whether a file is an earlier batak export of table ``name`` in ``fmt`` (only such a
    file is replaced without ``--force``)."""
    def ours(path: Path) -> bool:
        meta = export_meta(path, fmt)
        return meta is not None and meta.get("table") == name

    return ours


def export_table(store: Store, name: str, fmt: str = "csv", out: str | Path | None = None,
                 data: StudyData | None = None, robot_length_m: float | None = None,
                 tables: StudyTables | None = None, force: bool = False) -> Path:
    """Export one tidy table (hits, trials, stable, adaptation, samples); returns the file.

    An existing file is replaced only if it is an earlier batak export of the same table
    and format (its sidecar or metadata says so), any regular file with ``force``.
    ``float32`` value columns (samples stored as v1-f4) are listed in the provenance as
    ``float32_columns`` so ``read_table`` reads every format back at that width.
    """
    return _export_job(store, name, fmt, out, data, robot_length_m, tables, force)()


def _export_job(store: Store, name: str, fmt: str, out: str | Path | None,
                data: StudyData | None, robot_length_m: float | None,
                tables: StudyTables | None, force: bool = False) -> Callable[[], Path]:
    """``export_table`` in two steps: the table and its conversion now, the write later
    (see ``frame_writer``)."""
    if fmt not in FORMATS:
        raise ExportError(f"unknown format {fmt!r}; choose one of {', '.join(FORMATS)}")
    if name not in TABLE_NAMES:
        raise ExportError(f"unknown table {name!r}; choose one of {', '.join(TABLE_NAMES)}")
    path = Path(out) if out is not None else Path(f"{name}.{fmt}")
    # before the table is built: a bad --out fails at once
    check_target(path, store, ours=None if force else is_export_of(name, fmt))
    if fmt == "csv":
        check_target(sidecar_path(path), store, what="export sidecar",  # judged as the CSV
                     ours=None if force else lambda _side: is_export_of(name, fmt)(path))
    tables = tables or StudyTables(store, data, robot_length_m)
    df = rounded(export_order(tables[name], name), name)
    f32 = float32_columns(df, name)
    meta = provenance(tables.data, name, f32) | {"n_rows": len(df)}
    if f32:
        meta["float32_columns"] = f32
    write = frame_writer(df, path, fmt, meta)

    def job() -> Path:
        write()
        return path

    return job


def read_table(path: str | Path, name: str | None = None) -> tuple[pd.DataFrame, dict]:
    """Read an export back (any format) with its schema types; returns (frame, meta)."""
    path = Path(path)
    if path.suffix == ".parquet":
        table = pq.read_table(path)
        meta = json.loads(table.schema.metadata[META_KEY])
        df = table.to_pandas()
    elif path.suffix == ".json":
        doc = json.loads(path.read_text(encoding="utf-8"))
        meta, df = doc["meta"], pd.DataFrame(doc["rows"])
    else:
        meta = json.loads(sidecar_path(path).read_text(encoding="utf-8"))
        f32 = set(meta.get("float32_columns", ()))
        kinds = {c: k for c, k, _ in COLUMNS[name or meta["table"]]}
        df = pd.read_csv(path, keep_default_na=False, na_values=[""],
                         dtype={c: "float32" if c in f32
                                else DTYPES[k] if k != "bool" else "string"
                                for c, k in kinds.items()})
        for c, k in kinds.items():
            if k == "bool" and c in df:
                df[c] = df[c].map({"True": True, "False": False, "true": True,
                                   "false": False}, na_action="ignore")
    return conform(df, name or meta["table"], meta.get("float32_columns", ())), meta


def export_all(store: Store, out_dir: str | Path, fmt: str = "csv",
               robot_length_m: float | None = None,
               names: tuple[str, ...] = TABLE_NAMES,
               tables: StudyTables | None = None) -> list[Path]:
    """Every tidy table into ``out_dir`` plus the BIDS tree in ``out_dir/bids`` (one DB read,
    each table built once).

    The samples table, by far the largest, is built and converted for its writer first,
    then written on a thread of its own while this one does the rest: Arrow's writers run
    outside the GIL, the other tables and the BIDS tree mostly inside it. (Whatever holds
    the GIL, like building the samples or converting them, is done here before: on the
    other thread it would queue for the GIL behind this one's Python.)
    """
    out_dir = Path(out_dir)
    tables = tables or StudyTables(store, robot_length_m=robot_length_m)

    def job(name: str) -> Callable[[], Path]:
        return _export_job(store, name, fmt, out_dir / f"{name}.{fmt}", None, None, tables)

    aside = "samples" if "samples" in names and (os.cpu_count() or 1) > 1 else None
    with ThreadPoolExecutor(1) as pool:
        pending = pool.submit(job(aside)) if aside else None
        paths = {n: job(n)() for n in names if n != aside}
        bids = write_bids(tables.data, out_dir / "bids", hits=tables["hits"], store=store)
        if pending is not None:
            paths[aside] = pending.result()
    return [paths[n] for n in names] + [bids]


def export_bids(store: Store, out_dir: str | Path, data: StudyData | None = None) -> Path:
    """The BIDS-style tree (see ``bids``), replacing ``out_dir`` (an earlier one) atomically."""
    # checked before the study is read, so a bad --out fails at once (write_bids checks too)
    check_target(Path(out_dir), store, folder=True, ours=is_bids_export, what="BIDS export")
    return write_bids(data or load_study(store), Path(out_dir), store=store)
