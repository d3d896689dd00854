"""The report's "Planning the next study" part: the power a study like this one would have.

A pilot's question is what it says about the study to come. The answer is the two tools a
lab would run by hand, composed: the population fitted to this database (``batak sim fit``:
``sim.fit``) and simulated studies of it (``batak power``: ``sim.power``), for the paper's
outcomes (adaptation speed in Seq, the stable means of each test) with the pilot's own
effects as the truth. Left out while the study is blinded (the fit is per mapping name), for
a protocol the surrogate does not cover, and with too few complete subjects to fit; the page
says which.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

QUESTIONS = (("adaptation", "Seq"), ("stable", "Seq"), ("stable", "RxnS"), ("stable", "RxnM"))
"""The outcomes a power curve is drawn for: the paper's finding first."""
NS = tuple(range(4, 25, 2))
STUDIES = 200
"""Simulated studies per N by default: a power of 0.8 to +-0.06 (95 %); the four curves and
their calibration took 24 s on the six-subject demo (two cores)."""
TITLE = "## Planning the next study: power from this study's fitted population\n"
BLINDED = (TITLE + "\n_Computed after a recorded unblinding: the fitted population is per "
           "mapping name, and its effects beside this page's tables would tell which code is "
           "which. `batak sim fit` and `batak power` give it by hand then._\n")


def observed_sizes(stable: pd.DataFrame, subjects) -> dict[str, float]:
    """Per test, this study's stable-mean effect in ``batak power``'s terms: the mean over
    ``subjects`` of the joint mapping's stable means over the task's, minus 1."""
    robot = stable[(stable["section"] == "robot") & stable["subject"].isin(subjects)]
    means = robot.groupby(["test", "mapping"])["stable_mean_ms"].mean()
    return {test: float(means[(test, "joint")] / means[(test, "task")] - 1.0)
            for test in robot["test"].unique()
            if (test, "joint") in means.index and (test, "task") in means.index}


CALIBRATION_N, CALIBRATION_STUDIES = 12, 200
"""The studies that find the lasting slowdown behind an observed stable-mean ratio."""


def slowdown_for(design, pop, test: str, observed: float, seed: int = 0,
                 executor=None) -> float:
    """The joint mapping's lasting slowdown (``batak power --effect stable --size``) whose
    simulated studies show ``observed`` as their joint / task - 1 of stable means: a slowdown
    scales only part of a response (the reaction's own share is not the mapping's), so the
    two differ. One secant step from no slowdown, on common random numbers (the same seeds
    for both sizes), the response being linear in the size."""
    from batak.sim.power import Question
    from batak.sim.power_sweep import points, sweep, units

    def relative(size: float) -> float:
        q = Question(effect="stable", test=test, size=size)
        [pt] = points(sweep(units(design, pop, q, [CALIBRATION_N], CALIBRATION_STUDIES,
                                  seed), executor), q)
        return pt.relative_difference

    probe = observed if abs(observed) > 1e-3 else 0.01
    gain = (relative(probe) - relative(0.0)) / probe
    return observed / gain


def report_part(store, data, stable: pd.DataFrame, fig_dir: Path, table_dir: Path,
                studies: int = STUDIES, seed: int = 0
                ) -> tuple[list[Path], dict[str, pd.DataFrame], str]:
    """Power curves of a study like this one (figures, the table ``power``, the section).

    Adaptation: the fitted population as it is (its rate ratio is the fit's estimate).
    Stable means: the population's mappings made exchangeable and this study's observed
    per-test ratio put in (``observed_sizes``), since the fitted population has one lasting
    slowdown for all three tests and the rig's own per-test factors on top of it."""
    from batak.engine.study import study_protocol
    from batak.errors import ConfigError, FitError
    from batak.sim import surrogate as sg
    from batak.sim.fit import fit_population
    from batak.sim.fit_data import read_store
    from batak.sim.population import load_population
    from batak.sim.power import Question
    from batak.sim.power_figure import power_figure
    from batak.sim.power_sweep import executor, power_curve

    if studies == 0:
        return [], {}, TITLE + "\n_Left out (`batak report --power-studies 0`)._\n"
    if data.blinded:
        return [], {}, BLINDED
    try:  # the surrogate's refusal first: it costs nothing, the fit a read of the samples
        design = sg.design(study_protocol(store)[0])
        pilot = read_store(store, data)
    except (ConfigError, FitError) as exc:
        return [], {}, TITLE + f"\n_Left out: {exc}._\n"
    pop, fits = fit_population(pilot, load_population(), seed)
    sizes = observed_sizes(stable, set(pilot.subjects["subject"]))
    rows, paths, smallest = [], [], []
    with executor() as ex:
        for effect, test in QUESTIONS:
            observed = sizes.get(test) if effect == "stable" else None
            if effect == "stable" and observed is None:
                continue
            size = None if observed is None else slowdown_for(design, pop, test, observed,
                                                              seed, ex)
            q = Question(effect=effect, test=test, size=size)
            result = power_curve(pilot.protocol, pop, q, NS, studies, seed, ex)
            name = f"power_{effect}_{test}"
            paths += power_figure(result, fig_dir / name)
            smallest.append({"effect": effect, "test": test, "stat": result["stat_name"],
                             "this study": _observed(observed),
                             "smallest N for 80 %": _smallest(result["smallest_n"]),
                             "figure": name,
                             "power_at_largest": result["points"][-1]["power"]})
            rows += [{"effect": effect, "test": test, **pt} for pt in result["points"]]
    table = pd.DataFrame(rows)
    table.to_csv(table_dir / "power.csv", index=False)
    section = _section(pd.DataFrame(smallest), fits, len(pilot.subjects), studies)
    return paths, {"power": table}, section


def _observed(ratio: float | None) -> str:
    return "fitted rate ratio" if ratio is None else f"joint / task {1 + ratio:.3f}"


def _smallest(n: int | None) -> str:
    return str(n) if n is not None else f"more than {NS[-1]}"


OUTCOMES = {"adaptation": "adaptation speed (first-ten gap), joint vs task",
            "stable": "stable mean, joint vs task"}


def _section(summary: pd.DataFrame, fits, n_pilot: int, studies: int) -> str:
    from batak.analysis.report_sections import md_table  # the page's one table format

    fitted = sum(f.status != "kept" for f in fits)
    shown = summary.assign(outcome=summary["effect"].map(OUTCOMES))
    shown = shown[["outcome", "test", "this study", "stat", "smallest N for 80 %",
                   "power_at_largest"]]
    shown = shown.rename(columns={"power_at_largest": f"power at N = {NS[-1]}"})
    figures = "\n".join(f"![{n}](figures/{n}.png) ([SVG](figures/{n}.svg))\n"
                        for n in summary["figure"])
    return "\n".join([
        TITLE,
        f"How many subjects a study like this one would need, if its subjects were like "
        f"these {n_pilot}: the population fitted to them (`batak sim fit`: {fitted} "
        f"parameters fitted, {len(fits) - fitted} kept from the shipped population, which "
        f"this study does not identify), then {studies} simulated studies per N of "
        f"{NS[0]}-{NS[-1]} subjects (`batak power`, seed 0), each tested as this page tests "
        "the comparison. The effects are this study's own estimates, taken as the truth "
        "(adaptation: the fitted ratio of the mappings' learning rates; stable means: the "
        "observed ratio of the mappings' means, put into the fitted population with the "
        "mappings otherwise alike, as the lasting slowdown that reproduces it): "
        "with few subjects they are rough (their bootstrap intervals are in the fitted "
        "file's `[fit.param]`), so read the N as a planning figure, not a promise. Every "
        "point with its 95 % Monte-Carlo interval: `tables/power.csv`.\n",
        md_table(shown),
        figures,
    ])
