"""``batak export`` and ``batak report``: tidy tables, BIDS files and the paper's figures."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path

import typer

from batak.cli.common import console, db_option, open_db


class Table(StrEnum):
    hits = "hits"
    trials = "trials"
    stable = "stable"
    adaptation = "adaptation"
    samples = "samples"
    bids = "bids"


class Format(StrEnum):
    csv = "csv"
    parquet = "parquet"
    json = "json"


def export(
    table: Table = typer.Argument(
        ..., help="Table: hits, trials, stable, adaptation, samples, or bids."),
    fmt: Format = typer.Option(Format.csv, "--format",
                               help="File format (bids is always TSV + JSON)."),
    out: Path = typer.Option(None,
                             help="Output file (bids: a folder); default data/<table>.<format>."),
    force: bool = typer.Option(False, "--force",
                               help="Replace an existing file that is not an earlier export "
                                    "of this table (never a folder, a device or the database)."),
    db: str = db_option(),
) -> None:
    """Export a tidy table (or the BIDS tree); mapping names only after an unblinding.

    An existing file is replaced only if it is an earlier batak export of the same table
    (its sidecar or metadata says so), unless --force; missing folders are created."""
    from batak.analysis.export import export_bids, export_table
    from batak.analysis.files import missing_folder
    from batak.errors import ExportError

    store = open_db(db)
    target = out or (Path("data") / ("bids" if table is Table.bids
                                     else f"{table.value}.{fmt.value}"))
    created = missing_folder(target)
    if table is Table.bids:
        if force:
            raise ExportError("--force replaces files only; a BIDS export replaces an "
                              "earlier one or an empty folder")
        path = export_bids(store, target)
    else:
        path = export_table(store, table.value, fmt.value, target, force=force)
    if created is not None:
        console.print(f"Created folder {created}")
    console.print(f"Wrote {path}")


def report(
    out: Path = typer.Option(Path("data") / "report", help="Output folder."),
    db: str = db_option(),
    power_studies: int = typer.Option(
        None, "--power-studies", min=0, max=100_000, show_default=False,
        help="Simulated studies per N of the page's power curves, planning the next study "
             "from this one's fitted population (default: the page's, about half a minute "
             "on two cores); 0 leaves them out."),
) -> None:
    """Figures like the paper's (PNG and SVG), statistics tables and a Markdown page."""
    from batak.analysis.report import write_report

    kw = {} if power_studies is None else {"power_studies": power_studies}
    rep = write_report(open_db(db), out, **kw)
    console.print(f"Wrote {len(rep.figures)} figures and {rep.page}")
