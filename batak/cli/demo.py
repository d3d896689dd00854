"""``batak demo``: a whole simulated study on the embedded SQLite default."""

from __future__ import annotations

import os
import shlex
import sqlite3
import time
from pathlib import Path

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from batak.cli.common import PROTOCOL_HELP, console
from batak.errors import DemoInterrupted, StoreError

DEMO_DB = Path("data") / "demo.sqlite"
SIDE_FILES = ("-wal", "-shm", "-lock")
MAX_DRAWN = 500
SUBJECT_FILES = 6
COMPILE_NOTICE = ("First run of this install: the simulator's kernels are compiled first "
                  "(10-15 s on two cores, once; they are cached for the next runs).")


def _remove(path: Path) -> None:
    for suffix in ("", *SIDE_FILES):
        Path(f"{path}{suffix}").unlink(missing_ok=True)


def _install(built: Path, target: Path) -> None:
    """Move a finished demo database into place: folded into one self-contained file
    first (its WAL checkpointed), so that the rename carries all of it."""
    con = sqlite3.connect(built)
    try:
        con.execute("PRAGMA journal_mode = DELETE")
    finally:
        con.close()
    for suffix in ("-wal", "-shm"):  # the old database's, which must not meet the new one
        Path(f"{target}{suffix}").unlink(missing_ok=True)
    os.replace(built, target)
    _remove(built)


def demo(
    db: str = typer.Option(
        None, "--db",
        help=f"Where to put the demo study (default: {DEMO_DB}, replaced on each run)."),
    protocol: str = typer.Option("wang2021", help=PROTOCOL_HELP),
    subjects: int = typer.Option(6, min=1, max=MAX_DRAWN,
                                 help="How many subjects: of S01-S06, or (with --population) "
                                      "drawn from the population."),
    population: Path = typer.Option(None, "--population",
                                    help="Draw the subjects from this population file "
                                         "(e.g. subjects/population.toml or one fitted by "
                                         "batak sim fit) with --seed, not S01-S06."),
    seed: int = typer.Option(0, help="Seed: the same seed gives the same study."),
    workers: int = typer.Option(None, min=1,
                                help="Subjects simulated at once, one process each "
                                     "(default: one per core). The hits do not depend on it."),
) -> None:
    """Run a simulated study (S01-S06, or N subjects drawn from a population), both sections,
    on virtual time; then a summary."""
    from batak.engine.protocol import load_protocol
    from batak.engine.study import check_seed
    from batak.store import open_store
    from batak.store.db import resolve_url, sqlite_file

    # Everything that can be refused is checked before any file is touched.
    check_seed(seed)
    load_protocol(protocol)
    if population is None and subjects > SUBJECT_FILES:
        raise typer.BadParameter(f"at most {SUBJECT_FILES} without --population (the subject "
                                 f"files S01-S06), got {subjects}", param_hint="--subjects")
    if population is not None:
        from batak.sim.population import load_population

        load_population(population)
    target = db if db is not None else str(DEMO_DB)
    path = sqlite_file(resolve_url(target))
    if path is not None and path.is_dir():
        raise StoreError(f"not a batak database: {path} is a directory")
    if db is not None and path is not None and path.exists():
        with open_store(db) as old:
            if old.study() is not None:
                raise StoreError(f"{db} already holds a study; give the demo another --db")
    # A file is built next to its target and renamed into place once complete, so that a
    # failure or a Ctrl-C leaves the old database as it was; a server URL is written to.
    built = None
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        built = path.with_name(f".{path.name}.{os.getpid()}.building")
        _remove(built)
    try:
        result = _run(str(built) if built else target, protocol, subjects, seed, workers,
                      population)
        if built is not None:
            _install(built, path)
    except BaseException as err:
        if built is not None:
            _remove(built)
        if isinstance(err, KeyboardInterrupt):
            raise DemoInterrupted(f"demo interrupted: {target} left as it was"
                                  if built else "demo interrupted") from None
        raise
    _show(result, seed, target, population)


def _run(db: str, protocol: str, subjects: int, seed: int, workers: int | None,
         population: Path | None = None):
    from batak.jit import cache_is_cold
    from batak.sim.demo import run_demo

    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
               TimeElapsedColumn())
    start = "simulating"
    if cache_is_cold():  # nothing would move on screen while they compile
        console.print(COMPILE_NOTICE)
        start = "compiling kernels (once)"
    # refreshed by the callback, not by a thread of its own: the demo's workers are forked
    # from this process when it runs a single thread (see sim.demo.worker_context)
    with Progress(*columns, console=console, auto_refresh=False) as bar:
        task = bar.add_task(start, total=None)
        shown = [0.0]

        def progress(done: int, total: int, label: str) -> None:
            now = time.monotonic()
            due = now - shown[0] >= 0.1 or done >= total  # ten frames a second at most
            bar.update(task, completed=done, total=total, description=f"simulating {label:12}",
                       refresh=due)
            if due:
                shown[0] = now

        result = run_demo(db, protocol, subjects, seed, progress,
                          workers=workers or os.cpu_count() or 1, population=population)
        # the total was an estimate (a stable stopping rule ends when it ends): the last
        # frame shows what ran, complete
        done = bar.tasks[0].completed
        bar.update(task, total=done, completed=done, description="simulated", refresh=True)
        return result


def _show(result, seed: int, target: str, population: Path | None = None) -> None:
    """The stable means, one row per part x test and one column per subject (six subjects
    fit 80 columns however many mappings a protocol has); then what to run next."""
    parts = sorted({(r["section"], r["mapping_code"]) for r in result.summary},
                   key=lambda p: (p[0] != "human", p[1]))
    tests = [t for t in ("Seq", "RxnS", "RxnM") if any(r["test"] == t for r in result.summary)]
    subjects = sorted({r["subject"] for r in result.summary})
    by = {(r["subject"], r["section"], r["mapping_code"], r["test"]): r for r in result.summary}
    table = Table()
    table.add_column("part")
    table.add_column("test")
    for subject in subjects:
        table.add_column(subject, justify="right")
    for section, code in parts:
        for test in tests:
            row = []
            for subject in subjects:
                r = by.get((subject, section, code, test))
                row.append("-" if r is None or r["stable_mean_ms"] is None
                           else f"{r['stable_mean_ms']:.0f}")
            table.add_row("human" if section == "human" else f"robot {code}", test, *row)
    console.print(f"stable mean reaction times, ms (last ten trials), seed {seed}:")
    console.print(table)
    whose = "subject files'" if population is None else f"population file's ({population})"
    console.print(f"Mapping effects are the {whose} assumptions, not findings.",
                  soft_wrap=True)
    console.print(f"{result.sim_s / 3600:.1f} h of sessions simulated. Robot mappings are shown "
                  "by their blinded codes.", soft_wrap=True)
    console.print(f"Database: {target}. Next, on it:", soft_wrap=True)
    db = shlex.quote(target)
    for command in (f"batak status --db {db}", f"batak report --db {db}",
                    f"batak export hits --db {db}"):
        console.print(f"  {command}", soft_wrap=True)
