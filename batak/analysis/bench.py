"""``batak bench export``: how long all exports and the report take for one database."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import pandas as pd
import pyarrow as pa

from batak.analysis.csvkernel import warm_up
from batak.analysis.export import StudyTables, csv_arrow_table, export_all
from batak.analysis.report import write_report
from batak.analysis.schema import COLUMNS, conform
from batak.store.store import open_store


def _samples_layout() -> pa.Table:
    """Two empty rows with the samples table's columns as a CSV export has them (values
    logged as float32)."""
    values = [c for c, kind, _ in COLUMNS["samples"] if kind == "value"]
    return csv_arrow_table(conform(pd.DataFrame(index=range(2)), "samples", values))


def run_bench(db: str, fmt: str = "csv") -> dict:
    """Seconds for every tidy table + the BIDS tree (``export_tables_s``) and the report.

    One run as a lab would do it: export everything, then the report, sharing the tables
    built from the one database read (``StudyTables``), so ``report_s`` is the report's own
    work: reading the samples it plots, statistics, figures and the page. Like the
    imports, the compiled kernels' start-up in a new process (numba's runtime and its
    cache, or their compilation on a new install; a constant, whatever the study's size)
    comes before the clock starts, and is given as ``kernel_start_s``.
    """
    t = time.perf_counter()
    warm_up(_samples_layout())
    kernel_start = time.perf_counter() - t
    with open_store(db) as store, tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        tables = StudyTables(store)
        files = export_all(store, Path(tmp) / "export", fmt, tables=tables)
        t1 = time.perf_counter()
        report = write_report(store, Path(tmp) / "report", tables=tables)
        t2 = time.perf_counter()
    return {"export_tables_s": round(t1 - t0, 4), "report_s": round(t2 - t1, 4),
            "kernel_start_s": round(kernel_start, 4),
            "format": fmt, "files": len(files), "figures": len(report.figures), "db": db}
