"""``batak bench``: measured speed and accuracy figures (never timed tests)."""

from __future__ import annotations

import json

import typer
from rich.table import Table

from batak.cli.common import console, err_console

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
    console.print(table)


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
        from batak.board.firmware_bench import firmware_timing_bench

        figures.update(firmware_timing_bench())
    _show("batak bench board", figures, as_json)


@app.command("teleop")
def teleop(
    as_json: bool = typer.Option(False, "--json", help="Print the figures as JSON."),
    loop_seconds: float = typer.Option(2.0, min=0.5, help="Seconds of each wall-clock loop run."),
    stress: bool = typer.Option(
        False, "--stress",
        help="Instead: the loop process's period error with and without the real-time "
             "measures (SCHED_FIFO, mlockall, CPU affinity, no GC), idle and beside a CPU "
             "and memory load of its own, stopped by itself."),
    robot: str = typer.Option("sim", "--robot",
                              help="With --stress: the loop's robot link, as the session's "
                                   "--teleop robot=: sim, serial:URL, RIG.toml or "
                                   "emulated:RIG.toml (the rig's actuators served by emulators "
                                   "the bench starts and stops); bus_us_per_tick_* is its time "
                                   "per tick."),
    workers: int = typer.Option(None, min=1,
                                help="With --stress: load processes (default: cores + 1)."),
    mem_mb: int = typer.Option(64, "--mem-mb", min=1, max=4096,
                               help="With --stress: MiB each load process maps and writes."),
) -> None:
    """Loop step cost per mapping, batch mapping throughput, robot sim speed, loop jitter."""
    if stress:
        from batak.teleop.bench import run_stress_bench

        try:
            figures = run_stress_bench(loop_seconds, robot=robot, workers=workers,
                                       mem_mb=mem_mb)
        except KeyboardInterrupt:
            err_console.print("interrupted: the load, the loop process and any emulators "
                              "are stopped")
            raise typer.Exit(130) from None
        if not as_json:
            figures = {k: v for k, v in figures.items() if not k.startswith("floor_")
                       and "_median" not in k and "_max" not in k}
        _show("batak bench teleop --stress", figures, as_json)
        return
    from batak.teleop.bench import run_bench

    _show("batak bench teleop", run_bench(loop_seconds=loop_seconds), as_json)


@app.command("store")
def store(
    as_json: bool = typer.Option(False, "--json", help="Print the figures as JSON."),
    hours: float = typer.Option(6.0, min=0.01, help="Simulated session length, hours."),
    db: str = typer.Option(None, "--db",
                           help="Database URL to bench (default: a temporary SQLite file)."),
) -> None:
    """A simulated session logging 1 kHz samples plus hits: throughput, commit latency, size."""
    from batak.store.bench import run_bench

    _show("batak bench store", run_bench(db, hours=hours), as_json)


@app.command("export")
def export(
    db: str = typer.Option(None, "--db",
                           help="Study database (default: the demo study, data/demo.sqlite)."),
    fmt: str = typer.Option(None, "--format",
                            help="Time one format only: csv, parquet or json "
                                 "(default: parquet and csv)."),
    as_json: bool = typer.Option(False, "--json", help="Print the figures as JSON."),
) -> None:
    """Time all exports and the report on a study database; samples CSV against pyarrow's."""
    from batak.analysis.bench import run_bench
    from batak.analysis.export import FORMATS

    if fmt is not None and fmt not in FORMATS:
        raise typer.BadParameter(f"unknown format {fmt!r}; use one of {', '.join(FORMATS)}",
                                 param_hint="--format")
    _show("batak bench export", run_bench(db or "data/demo.sqlite", fmt), as_json)


@app.command("sim")
def sim(
    as_json: bool = typer.Option(False, "--json", help="Print the figures as JSON."),
    workers: int = typer.Option(None, min=1,
                                help="Subjects simulated at once (default: one per core)."),
    subjects: int = typer.Option(6, min=1, max=6, help="How many simulated subjects."),
) -> None:
    """Simulated trial time per wall-clock second for wang2021, and the demo's wall time."""
    from batak.sim.bench import run_bench

    _show("batak bench sim", run_bench(n_subjects=subjects, workers=workers), as_json)


@app.command("power")
def power(
    as_json: bool = typer.Option(False, "--json", help="Print the figures as JSON."),
    studies: int = typer.Option(500, min=10, help="Simulated studies per N."),
    ns: str = typer.Option("4..24:2", "--n", help="Numbers of subjects: FROM..TO[:STEP]."),
    workers: int = typer.Option(None, "--workers", min=1,
                                help="Processes running the studies (default: one per core)."),
    cluster: str = typer.Option(None, "--cluster",
                                help="A Dask scheduler's ADDRESS or 'local', as batak power."),
) -> None:
    """A power curve's speed (wang2021, the shipped population): studies_per_s."""
    from batak.cli.power import _ns
    from batak.sim.power_sweep import run_bench

    _show("batak bench power", run_bench(_ns(ns), studies, workers=workers, cluster=cluster),
          as_json)
