"""``batak demo``: a whole simulated study on the embedded SQLite default."""

from __future__ import annotations

import os
import time
from pathlib import Path

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from batak.cli.common import console
from batak.errors import StoreError

DEMO_DB = Path("data") / "demo.sqlite"


def demo(
    db: str = typer.Option(
        None, "--db",
        help=f"Where to put the demo study (default: {DEMO_DB}, replaced on each run)."),
    protocol: str = typer.Option("wang2021", help="Protocol file, or a name under protocols/."),
    subjects: int = typer.Option(6, min=1, max=6,
                                 help="How many of the simulated subjects S01-S06."),
    seed: int = typer.Option(0, help="Seed: the same seed gives the same study."),
    workers: int = typer.Option(None, min=1,
                                help="Subjects simulated at once, one process each "
                                     "(default: one per core). The hits do not depend on it."),
) -> None:
    """Run a simulated study: six subjects, both sections, on virtual time; then a summary."""
    from batak.sim.demo import run_demo
    from batak.store import open_store

    if db is None:
        DEMO_DB.parent.mkdir(parents=True, exist_ok=True)
        for suffix in ("", "-wal", "-shm", "-lock"):
            Path(f"{DEMO_DB}{suffix}").unlink(missing_ok=True)
        db = str(DEMO_DB)
    elif Path(db).exists() and open_store(db).study() is not None:
        raise StoreError(f"{db} already holds a study; give the demo another --db")
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
               TimeElapsedColumn())
    # refreshed by the callback, not by a thread of its own: the demo's workers are forked
    # from this process when it runs a single thread (see sim.demo.worker_context)
    with Progress(*columns, console=console, auto_refresh=False) as bar:
        task = bar.add_task("simulating", total=None)
        shown = [0.0]

        def progress(done: int, total: int, label: str) -> None:
            now = time.monotonic()
            due = now - shown[0] >= 0.1 or done >= total  # ten frames a second at most
            bar.update(task, completed=done, total=total, description=f"simulating {label:12}",
                       refresh=due)
            if due:
                shown[0] = now

        result = run_demo(db, protocol, subjects, seed, progress,
                          workers=workers or os.cpu_count() or 1)
    combos = sorted({(r["section"], r["mapping_code"], r["test"]) for r in result.summary},
                    key=lambda c: (c[0] != "human", c[1], ("Seq", "RxnS", "RxnM").index(c[2])))
    table = Table(title=f"stable mean reaction times, ms (last ten trials) - seed {seed}")
    table.add_column("subject")
    for section, code, test in combos:
        table.add_column(f"{'human' if section == 'human' else code} {test}", justify="right")
    by = {(r["subject"], r["section"], r["mapping_code"], r["test"]): r for r in result.summary}
    for subject in sorted({r["subject"] for r in result.summary}):
        row = [subject]
        for section, code, test in combos:
            r = by.get((subject, section, code, test))
            row.append("-" if r is None or r["stable_mean_ms"] is None
                       else f"{r['stable_mean_ms']:.0f}")
        table.add_row(*row)
    console.print(table)
    console.print(f"Robot-section mappings are shown by their blinded codes. "
                  f"{result.sim_s / 3600:.1f} h of sessions simulated. Database: {result.db}")
