"""``batak db``: the study database itself: push, pull, check, upgrade."""

from __future__ import annotations

import typer

from batak.cli.common import console, db_option, err_console
from batak.errors import StoreError

app = typer.Typer(help="The study database: sync rigs with a central server, check, upgrade.",
                  no_args_is_help=True)

URL_HELP = "the central study database, e.g. postgresql+psycopg://user@host/study"


def _show(report) -> None:
    console.print(f"{report.source} -> {report.target}")
    for line in report.lines():
        console.print(line, highlight=False)


@app.command("push")
def push(
    to: str = typer.Option(..., "--to", help=f"Where to merge this rig's study: {URL_HELP}."),
    db: str = db_option(),
) -> None:
    """Merge this rig's study into the central database (idempotent; safe to repeat)."""
    from batak.store import sync

    _show(sync.push(_local(db), to))


@app.command("pull")
def pull(
    source: str = typer.Option(..., "--from", help=f"Where to get the study from: {URL_HELP}."),
    db: str = db_option(),
) -> None:
    """Copy the study definition, blinding key, subjects and allocation onto this rig."""
    from batak.store import sync

    _show(sync.pull(source, _local(db)))


@app.command("check")
def check(db: str = db_option()) -> None:
    """Verify schema, integrity, orphans, allocation and the blinding key's seal."""
    from batak.store.check import check_database

    result = check_database(db)
    for fact in result.facts:
        console.print(fact, highlight=False)
    for problem in result.problems:
        err_console.print(f"problem: {problem}", highlight=False)
    if not result.ok:
        err_console.print(f"{len(result.problems)} problem(s) in {result.where}", highlight=False)
        raise typer.Exit(1)
    console.print(f"ok: {result.where}", highlight=False)


@app.command("upgrade")
def upgrade(
    db: str = db_option(),
    revision: str = typer.Option("head", help="Schema revision to migrate to."),
) -> None:
    """Migrate an existing study database to this batak's schema."""
    from batak.store import upgrade as run_upgrade

    console.print(f"schema at {run_upgrade(db, revision)}", highlight=False)


def _local(db: str | None) -> str:
    from batak.store.db import describe, resolve_url

    url = resolve_url(db)
    if not url.drivername.startswith(("sqlite", "postgresql")):
        raise StoreError(f"unsupported database {describe(url)}: use SQLite or PostgreSQL")
    return url.render_as_string(hide_password=False)
