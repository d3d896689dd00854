"""``batak bench export``: how long the exports and the report take for one database.

The goals (issue 18): the Parquet export of the six-subject demo study in under 2 s, and
batak's CSV writer no slower than pyarrow's own CSV writer on the same samples table in
the same run (both are given, from the same frame, the Arrow conversion included).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import pyarrow as pa
import pyarrow.csv as pcsv

from batak.analysis.export import StudyTables, export_all, write_csv
from batak.analysis.report import write_report
from batak.store.store import open_store

PARQUET_GOAL_S = 2.0


def run_bench(db: str, fmt: str | None = None) -> dict:
    """Seconds for every tidy table + the BIDS tree, per format (``export_<fmt>_s``: each
    from a fresh read of the database, as a lab's one export would be), the report, and
    the samples table's CSV by batak's writer and by pyarrow's.

    ``fmt``: one format only (default: parquet and csv). The report shares the tables of
    the last export (``StudyTables``), so ``report_s`` is the report's own work.
    """
    formats = (fmt,) if fmt else ("parquet", "csv")
    figures: dict = {}
    with open_store(db) as store, tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for name in formats:
            t0 = time.perf_counter()
            tables = StudyTables(store)
            files = export_all(store, tmp / f"export-{name}", name, tables=tables)
            figures[f"export_{name}_s"] = round(time.perf_counter() - t0, 4)
        t0 = time.perf_counter()
        report = write_report(store, tmp / "report", tables=tables)
        figures["report_s"] = round(time.perf_counter() - t0, 4)
        samples = tables["samples"]
        t0 = time.perf_counter()
        write_csv(samples, tmp / "batak.csv")
        t1 = time.perf_counter()
        pcsv.write_csv(pa.Table.from_pandas(samples, preserve_index=False), tmp / "arrow.csv")
        t2 = time.perf_counter()
    figures |= {"samples_csv_s": round(t1 - t0, 4), "samples_csv_pyarrow_s": round(t2 - t1, 4),
                "samples_rows": len(samples)}
    if "export_parquet_s" in figures:
        figures["parquet_goal_met"] = figures["export_parquet_s"] < PARQUET_GOAL_S
    figures["csv_goal_met"] = figures["samples_csv_s"] <= figures["samples_csv_pyarrow_s"]
    return figures | {"files": len(files), "figures": len(report.figures), "db": db}
