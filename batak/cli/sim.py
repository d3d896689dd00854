"""``batak sim ...``: simulated subjects; ``batak sim fit`` fits a population to a study."""

from __future__ import annotations

import math
import tomllib
from dataclasses import replace
from pathlib import Path

import typer
from rich.table import Table

from batak.cli.common import console

app = typer.Typer(help="Simulated subjects: fit a population to a study.",
                  no_args_is_help=True)


@app.command("fit")
def fit(
    db: str = typer.Option(..., "--db", help="The study to fit: a file path or an SQLAlchemy "
                                            "URL (a pilot or any batak study, unblinded)."),
    base: Path = typer.Option(None, "--base",
                              help="Population whose distributions the parameters the study "
                                   "does not identify keep (default: subjects/population.toml)."),
    out: Path = typer.Option(..., "--out", help="The fitted population file to write (TOML)."),
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of the bootstrap over subjects."),
    bootstrap: int = typer.Option(200, "--bootstrap", min=20, max=100_000,
                                  help="Bootstrap resamples of the subjects (the intervals)."),
) -> None:
    """Fit a population of simulated subjects to a study; write it as a population file."""
    from batak.analysis.export import atomic_path
    from batak.errors import ConfigError
    from batak.sim.fit import fit_population, fit_record
    from batak.sim.fit_data import read_study
    from batak.sim.population import (
        POPULATION_FILE,
        load_population,
        parse_population,
        population_text,
    )

    if out.is_dir():
        raise ConfigError(f"--out {out} is a directory; give the population file's path")
    if not out.parent.is_dir():
        raise ConfigError(f"--out {out}: no folder {out.parent}")
    base_pop = load_population(base or POPULATION_FILE)
    data = read_study(db)
    pop, fits = fit_population(data, base_pop, seed, bootstrap)
    pop = replace(pop, name=f"{data.study_name or 'study'}-fit",
                  description=f"fitted to {data.source} by batak sim fit",
                  fit=fit_record(fits, data, base_pop, seed, bootstrap))
    text = population_text(pop, FILE_HEADER.format(db=data.source, base=base_pop.source))
    parse_population(tomllib.loads(text), out)  # what is written reads back
    with atomic_path(out) as tmp:  # beside its target, renamed in: nothing half-written
        tmp.write_text(text, encoding="utf-8")
    _show(fits, len(data.subjects), out)


FILE_HEADER = """A population fitted by `batak sim fit` to {db}.
Keys the study did not identify keep {base}'s distributions: see [fit.param] (status
fitted / centre / kept, how, 95 % bootstrap intervals) and batak/sim/ASSUMPTIONS.md
("Fitting a population")."""


def _show(fits, n_subjects: int, out: Path) -> None:
    table = Table(title=f"population fitted to {n_subjects} subjects")
    table.add_column("key", no_wrap=True)
    table.add_column("status")
    for col in ("centre", "95 %", "spread", "95 %"):
        table.add_column(col, justify="right")

    def ci(lo_hi):
        return "" if not all(map(math.isfinite, lo_hi)) else f"{lo_hi[0]:.3g}-{lo_hi[1]:.3g}"

    for f in fits:
        spread = "" if not math.isfinite(f.spread) else f"{f.spread:.3g}"
        table.add_row(f.key, f.status, f"{f.centre:.4g}", ci(f.centre_ci), spread,
                      ci(f.spread_ci))
    console.print(table)
    kept = [f.key for f in fits if f.status == "kept"]
    console.print(f"{len(fits) - len(kept)} fitted, {len(kept)} kept from the base population "
                  "(not identified by this study; each key's reason is in the file's "
                  "[fit.param]).", soft_wrap=True)
    console.print(f"wrote {out}", soft_wrap=True)
