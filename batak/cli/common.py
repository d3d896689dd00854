"""Options and helpers shared by the CLI commands."""

from __future__ import annotations

import typer
from rich.console import Console

DB_HELP = ("Study database: a file path or an SQLAlchemy URL"
           " (default: $BATAK_DB or data/study.sqlite).")

PROTOCOL_HELP = "A protocol file, or a built-in protocol's name (batak protocol list)."


def db_option():
    return typer.Option(None, "--db", help=DB_HELP, show_default=False)


# Plain text, never Rich markup or emoji codes: what is printed holds paths, protocol
# names and codes from files, and "[lab]" or ":x:" in one must print as written.
console = Console(markup=False, emoji=False)
err_console = Console(stderr=True, markup=False, emoji=False)


def open_db(db: str | None, create: bool = False):
    """Open the study database (converted errors: one line and an exit code)."""
    from batak.store import open_store

    return open_store(db, create=create)
