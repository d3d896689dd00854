"""``batak bench``: measured speed and accuracy figures (never timed tests)."""

from __future__ import annotations

import json

import typer
from rich.console import Console
from rich.table import Table

app = typer.Typer(help="Benchmarks: measured figures for each part of batak.",
                  no_args_is_help=True)


def _show(title: str, figures: dict, as_json: bool) -> None:
    if as_json:
        typer.echo(json.dumps(figures, indent=2))
        return
    table = Table(title=title)
    table.add_column("figure")
    table.add_column("value", justify="right")
    for key, value in figures.items():
        table.add_row(key, f"{value:,.3f}" if isinstance(value, float) else str(value))
    Console().print(table)


@app.command("board")
def board(
    as_json: bool = typer.Option(False, "--json", help="Print the figures as JSON."),
    trials: int = typer.Option(300, min=10, help="Reaction trials through the impaired link."),
    firmware: bool = typer.Option(False, "--firmware",
                                  help="Also time the AVR firmware in the simavr emulator."),
) -> None:
    """Codec throughput, and reaction-time error: board clock vs host-clock baseline."""
    from batak.board.bench import run_bench

    figures = run_bench(trials=trials)
    if firmware:
        from batak.board.emulated import firmware_timing_bench

        figures.update(firmware_timing_bench())
    _show("batak bench board", figures, as_json)
