"""The experimenter CLI: a thin layer over the library.

Each command parses its options, calls the library once or twice, and turns a
``BatakError`` into one line on stderr and the error's exit code.
"""

from __future__ import annotations

import sys

import typer

from batak import __version__
from batak.cli import bench, board, db, demo, export, power, protocol, session, sim, study, teleop
from batak.errors import BatakError

app = typer.Typer(
    name="batak",
    help="Experiment manager for reaction-test studies of robot teleoperation.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
app.command("init")(study.init)
app.add_typer(study.subject_app, name="subject")
app.command("allocate")(study.allocate)
app.command("calibrate")(session.calibrate)
app.command("run")(session.run)
app.command("resume")(session.resume)
app.command("questionnaire")(study.questionnaire)
app.command("status")(study.status)
app.command("unblind")(study.unblind)
app.command("demo")(demo.demo)
app.command("export")(export.export)
app.command("report")(export.report)
app.command("power")(power.power)
app.add_typer(board.app, name="board")
app.add_typer(teleop.app, name="teleop")
app.add_typer(bench.app, name="bench")
app.add_typer(protocol.app, name="protocol")
app.add_typer(db.app, name="db")
app.add_typer(sim.app, name="sim")


def _version(value: bool) -> None:
    if value:
        typer.echo(f"batak {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                 help="Print the version and exit."),
) -> None:
    """Experiment manager for reaction-test studies of robot teleoperation."""


def main() -> None:
    """Console entry point: library errors become one line and an exit code."""
    try:
        app()  # standalone mode: usage errors print themselves and exit 2
    except BatakError as exc:
        try:
            typer.echo(f"error: {exc}", err=True)
        except OSError:  # no terminal left to say it on (a hang-up): the exit code says it
            pass
        sys.exit(exc.exit_code)
