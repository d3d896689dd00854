"""Options and helpers shared by the CLI commands."""

from __future__ import annotations

import typer
from rich.console import Console

DB_HELP = ("Study database: a file path or an SQLAlchemy URL"
           " (default: $BATAK_DB or data/study.sqlite).")


def db_option():
    return typer.Option(None, "--db", help=DB_HELP, show_default=False)


console = Console()
err_console = Console(stderr=True)


def open_db(db: str | None, create: bool = False):
    """Open the study database (converted errors: one line and an exit code)."""
    from batak.store import open_store

    return open_store(db, create=create)
