"""Writing the tidy tables to files: CSV, parquet or JSON, atomically, with provenance.

A file is written to a temporary name in its directory and renamed into place, so an error
leaves no half-written export. Provenance (batak version, source database, blinding state,
column descriptions) goes into a ``*.meta.json`` sidecar for CSV, the schema metadata for
parquet and the top-level ``meta`` object for JSON. ``read_table`` reads any of the three
back with the table's column types, so the formats compare equal.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

import batak
from batak.analysis import tables as T
from batak.analysis.bids import write_bids
from batak.analysis.load import StudyData, load_samples, load_study
from batak.analysis.schema import COLUMNS, DTYPES, TABLE_NAMES, conform, descriptions
from batak.analysis.trajectories import default_robot_length
from batak.errors import BatakError
from batak.store.store import Store

FORMATS = ("csv", "parquet", "json")
META_KEY = b"batak"


class ExportError(BatakError):
    """An export was asked for something unknown or could not be written."""


def build_table(store: Store, name: str, data: StudyData | None = None,
                robot_length_m: float | None = None) -> pd.DataFrame:
    """The named tidy table from the database (see ``schema.COLUMNS``)."""
    if name not in TABLE_NAMES:
        raise ExportError(f"unknown table {name!r}; choose one of {', '.join(TABLE_NAMES)}")
    data = data or load_study(store)
    if name == "hits":
        return T.hits_table(data)
    if name == "samples":
        length = robot_length_m or default_robot_length()
        return T.samples_table(load_samples(store, data), data, length)
    trials = T.trials_table(data)
    return {"trials": lambda: trials, "stable": lambda: T.stable_table(trials),
            "adaptation": lambda: T.adaptation_table(trials)}[name]()


def provenance(data: StudyData, name: str) -> dict:
    """What every export records about where it came from."""
    return {"software": "batak", "version": batak.__version__, "source_database": data.source,
            "study": data.study_name, "table": name, "blinded": data.blinded,
            "exported_at": datetime.now(UTC).isoformat(timespec="seconds"),
            "columns": descriptions(name)}


@contextmanager
def atomic_path(out: Path):
    """Yield a temporary path next to ``out``; rename it onto ``out`` only on success."""
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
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
CSV_CHUNK_ROWS = 100_000


def _needs_quote(text: str) -> bool:
    return text == "" or any(ch in text for ch in _CSV_SPECIAL) or text != text.strip()


def _csv_cells(col: pd.Series) -> list[str] | None:
    """A column's CSV text as ``to_csv(na_rep="")`` writes it, or None if it needs quoting."""
    dtype = col.dtype
    if dtype == "float64":
        vals = col.to_numpy()
        cells = list(map(repr, vals.tolist()))  # numpy's str of a float64 is its repr
        for i in np.flatnonzero(np.isnan(vals)).tolist():
            cells[i] = ""
        return cells
    if isinstance(dtype, pd.BooleanDtype):
        return col.map({True: "True", False: "False"}).astype(object).where(
            col.notna(), "").tolist()
    if isinstance(dtype, pd.Int64Dtype):
        mask = col.isna().to_numpy()
        cells = list(map(str, col.to_numpy(dtype="int64", na_value=0).tolist()))
        for i in np.flatnonzero(mask).tolist():
            cells[i] = ""
        return cells
    if isinstance(dtype, pd.StringDtype):
        mask = col.isna().to_numpy()
        cells = col.astype(object).tolist()
        for i in np.flatnonzero(mask).tolist():
            cells[i] = ""
        uniq = set(cells)
        uniq.discard("")
        return None if any(_needs_quote(u) for u in uniq) else cells
    return None


def write_csv(df: pd.DataFrame, path: Path) -> None:
    """``df.to_csv(path, index=False, na_rep="", lineterminator="\\n")``, byte for byte, faster.

    Columns are turned into text in one pass each (floats by their repr, as pandas does);
    any frame with a cell that would need quoting goes to pandas' own writer.
    """
    cols = list(df.columns)
    if len(cols) < 2 or any(_needs_quote(str(c)) for c in cols):
        df.to_csv(path, index=False, na_rep="", lineterminator="\n")
        return
    with open(path, "w", encoding="utf-8", newline="") as fh:
        fh.write(",".join(map(str, cols)) + "\n")
        for lo in range(0, len(df), CSV_CHUNK_ROWS):
            chunk = df.iloc[lo:lo + CSV_CHUNK_ROWS]
            cells = [_csv_cells(chunk[c]) for c in cols]
            if any(c is None for c in cells):
                fh.close()
                df.to_csv(path, index=False, na_rep="", lineterminator="\n")
                return
            fh.write("\n".join(map(",".join, zip(*cells, strict=True))))
            fh.write("\n")


def write_frame(df: pd.DataFrame, out: Path, fmt: str, meta: dict) -> list[Path]:
    """Write one conformed table atomically; returns the files written."""
    if fmt not in FORMATS:
        raise ExportError(f"unknown format {fmt!r}; choose one of {', '.join(FORMATS)}")
    if fmt == "csv":
        side = sidecar_path(out)
        with atomic_path(out) as tmp, atomic_path(side) as tmp_side:
            write_csv(df, tmp)
            tmp_side.write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
        return [out, side]
    if fmt == "parquet":
        table = pa.Table.from_pandas(df, preserve_index=False)
        table = table.replace_schema_metadata(
            {**(table.schema.metadata or {}), META_KEY: json.dumps(meta).encode("utf-8")})
        with atomic_path(out) as tmp:
            pq.write_table(table, tmp)
        return [out]
    rows = [{k: _json_value(v) for k, v in row.items()}
            for row in df.astype(object).to_dict(orient="records")]
    with atomic_path(out) as tmp:
        tmp.write_text(json.dumps({"meta": meta, "rows": rows}, allow_nan=False) + "\n",
                       encoding="utf-8")
    return [out]


def export_table(store: Store, name: str, fmt: str = "csv", out: str | Path | None = None,
                 data: StudyData | None = None, robot_length_m: float | None = None) -> Path:
    """Export one tidy table (hits, trials, stable, adaptation, samples); returns the file."""
    if fmt not in FORMATS:
        raise ExportError(f"unknown format {fmt!r}; choose one of {', '.join(FORMATS)}")
    data = data or load_study(store)
    df = build_table(store, name, data, robot_length_m)
    path = Path(out) if out is not None else Path(f"{name}.{fmt}")
    write_frame(df, path, fmt, provenance(data, name) | {"n_rows": len(df)})
    return path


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
        kinds = {c: k for c, k, _ in COLUMNS[name or meta["table"]]}
        df = pd.read_csv(path, keep_default_na=False, na_values=[""],
                         dtype={c: DTYPES[k] if k != "bool" else "string"
                                for c, k in kinds.items()})
        for c, k in kinds.items():
            if k == "bool":
                df[c] = df[c].map({"True": True, "False": False}, na_action="ignore")
    return conform(df, name or meta["table"]), meta


def export_all(store: Store, out_dir: str | Path, fmt: str = "csv",
               robot_length_m: float | None = None,
               names: tuple[str, ...] = TABLE_NAMES) -> list[Path]:
    """Every tidy table into ``out_dir`` plus the BIDS tree in ``out_dir/bids`` (one DB read)."""
    out_dir = Path(out_dir)
    data = load_study(store)
    paths = [export_table(store, n, fmt, out_dir / f"{n}.{fmt}", data, robot_length_m)
             for n in names]
    paths.append(export_bids(store, out_dir / "bids", data))
    return paths


def export_bids(store: Store, out_dir: str | Path, data: StudyData | None = None) -> Path:
    """The BIDS-style tree (see ``bids``), replacing ``out_dir`` atomically."""
    return write_bids(data or load_study(store), Path(out_dir))
