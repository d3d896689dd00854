"""``batak power``: how many subjects a study needs, by simulated studies (batak.sim.power)."""

from __future__ import annotations

import json
from pathlib import Path

import typer
from rich.table import Table

from batak.cli.common import PROTOCOL_HELP, console

EFFECT_HELP = ("stable: a stable-mean difference between the mappings in --test (--size: the "
               "joint mapping's lasting slowdown over the task's, minus 1, e.g. 0.05); "
               "adaptation: a difference in adaptation speed, measured as the first-ten over "
               "last-ten gap in --test (--size: the task mapping's learning rate over the "
               "joint's, e.g. 2); order: the paper's transfer finding, between subjects: the "
               "second mapping's first-ten gap in --test of the joint-first group against the "
               "task-first group's (--size: the transfer asymmetry, how much more of the "
               "joint mapping's practice counts for the task mapping than the other way, as "
               "a share of practice, e.g. 0.4; the population file's is about 0.47). Without "
               "--size, "
               "the population file's own assumptions.")
STAT_HELP = ("t, wilcoxon or signflip, as batak report. stable, adaptation (paired): paired t, "
             "exact Wilcoxon signed-rank, sign-flip permutation. order (two groups): "
             "pooled-variance t on N - 2 df (the crossover's between-subject test), exact "
             "Mann-Whitney U, label permutation (exact up to 2^16 splits, else 20,000 "
             "drawn).")


def _ns(text: str) -> list[int]:
    """'4..24:2' or '6,8,12' -> the Ns."""
    try:
        if ".." in text:
            span, _, step = text.partition(":")
            lo, hi = (int(x) for x in span.split(".."))
            ns = list(range(lo, hi + 1, int(step or 1)))
        else:
            ns = [int(x) for x in text.split(",")]
    except ValueError:
        raise typer.BadParameter(f"expected FROM..TO[:STEP] or a list N,N,..., got {text!r}",
                                 param_hint="--n") from None
    if not ns or min(ns) < 2:
        raise typer.BadParameter(f"every N must be at least 2, got {text!r}", param_hint="--n")
    return ns


def power(
    protocol: str = typer.Option("wang2021", "--protocol", help=PROTOCOL_HELP),
    population: Path = typer.Option(None, "--population",
                                    help="Population file (default: subjects/population.toml)."),
    effect: str = typer.Option("adaptation", "--effect", help=EFFECT_HELP),
    size: float = typer.Option(None, "--size", help="The effect's size (see --effect)."),
    test: str = typer.Option("Seq", "--test", help="The reaction test: Seq, RxnS or RxnM."),
    stat: str = typer.Option("t", "--stat", help=STAT_HELP),
    ns: str = typer.Option("4..24:2", "--n",
                           help="Numbers of subjects: FROM..TO[:STEP] or N,N,..."),
    studies: int = typer.Option(500, "--studies", min=20, help="Simulated studies per N."),
    alpha: float = typer.Option(0.05, "--alpha", min=0.0001, max=0.5,
                                help="The test's significance level."),
    target: float = typer.Option(0.8, "--target", min=0.05, max=0.999,
                                 help="The power the smallest N must reach."),
    seed: int = typer.Option(0, "--seed", help="Seed: the same seed gives the same answer."),
    figure: Path = typer.Option(None, "--figure",
                                help="Save the power curve here (PNG and SVG, suffix replaced)."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON."),
    workers: int = typer.Option(None, "--workers", min=1,
                                help="Processes (or --cluster local's Dask workers) running "
                                     "the studies (default: one per core; 1: this process); "
                                     "a cluster at an ADDRESS has its own workers."),
    cluster: str = typer.Option(None, "--cluster",
                                help="Run the studies on Dask: a scheduler's ADDRESS (e.g. "
                                     "tcp://host:8786) or 'local' (a local Dask cluster of "
                                     "--workers); needs Dask here (batak's extra 'cluster') "
                                     "and batak on the cluster's workers. The answer is the "
                                     "same as without."),
) -> None:
    """Power per N of a planned study, from simulated studies of a subject population."""
    from batak.engine.protocol import TESTS, load_protocol
    from batak.sim.population import POPULATION_FILE, load_population
    from batak.sim.power import EFFECTS, Question
    from batak.sim.power_sweep import executor, power_curve
    from batak.sim.power_tests import STATS

    for name, value, allowed in (("--effect", effect, EFFECTS), ("--stat", stat, STATS),
                                 ("--test", test, TESTS)):
        if value not in allowed:
            raise typer.BadParameter(f"expected one of {', '.join(allowed)}, got {value!r}",
                                     param_hint=name)
    if size is not None and effect == "adaptation" and not size > 0:
        raise typer.BadParameter(f"a rate ratio must be > 0, got {size}", param_hint="--size")
    if size is not None and effect == "stable" and not size > -0.5:
        raise typer.BadParameter(f"must be > -0.5, got {size}", param_hint="--size")
    if size is not None and effect == "order" and not -1 < size < 1:
        raise typer.BadParameter(f"a difference of shares must be in (-1, 1), got {size}",
                                 param_hint="--size")
    n_list = _ns(ns)
    proto = load_protocol(protocol)
    pop = load_population(population or POPULATION_FILE)
    q = Question(effect=effect, size=size, test=test, stat=stat, alpha=alpha, target=target)
    with executor(cluster, workers) as ex:
        result = power_curve(proto, pop, q, n_list, studies, seed, ex)
    if figure is not None:
        from batak.sim.power_figure import power_figure

        result["figure"] = [str(p) for p in power_figure(result, figure)]
    if as_json:
        typer.echo(json.dumps(result, indent=2))
        return
    table = Table(title=f"power: {effect} in {test}, {result['stat_name']} test, alpha {alpha}, "
                        f"{studies} studies per N")
    diff = "mean joint - task" if q.paired else "mean joint-first - task-first"
    for col in ("N", "power", "95 % interval", diff):
        table.add_column(col, justify="right")
    unit = 1000.0 if effect == "stable" else 1.0
    for pt in result["points"]:
        table.add_row(str(pt["n"]), f"{pt['power']:.3f}", f"{pt['low']:.3f}-{pt['high']:.3f}",
                      f"{pt['mean_difference'] * unit:.3g}" + (" ms" if unit > 1 else ""))
    console.print(table)
    smallest = result["smallest_n"]
    console.print(f"smallest N with power >= {target:g}: "
                  + (str(smallest) if smallest is not None else f"none up to {max(n_list)}"))
    console.print("The effects are assumptions of the population file and the hypothesis, "
                  "not findings (batak/sim/ASSUMPTIONS.md).")
    if figure is not None:
        console.print("figure: " + ", ".join(result["figure"]))
