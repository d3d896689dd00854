"""A population of simulated subjects (``subjects/population.toml``), and subjects drawn from it.

The six subject files are fixed examples; a power analysis needs as many subjects as a study
might have, each a different person. A population file gives, for every number of a subject
file (``subject_file.SUBJECT``: reaction, movement, noise, learning per mapping, transfer,
fatigue, error rates, arm lengths), a distribution (``normal``, ``lognormal`` or ``fixed``),
correlations between some of them (a Gaussian copula), and the mapping effects as named
assumptions (``[effects]``): the joint mapping's lasting slowdown is the task mapping's times
``joint_over_task_asymptote``, the task mapping's learning rate the joint mapping's times
``task_over_joint_rate``. Those two keys are therefore not drawn on their own.

Drawn values are clipped into the subject file's own ranges, so every drawn subject is valid
for the subject model (``draw_subjects`` builds them through ``subject_file.SUBJECT`` itself).
Drawing is a pure function of (population, n, seed).

A population fitted to a study (``batak sim fit``, ``batak.sim.fit``) carries a ``[fit]``
table: where it came from and, per key, whether it was fitted and its 95 % intervals. It is
read here for the record and draws nothing; ``population_text`` writes a population file.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from batak import tomlread as tl
from batak.builtin import SUBJECTS_DIR
from batak.errors import InvalidValue
from batak.sim.subject_file import SUBJECT, SubjectParams, parse_subject

POPULATION_FILE = SUBJECTS_DIR / "population.toml"
"""The shipped population (a file of the subjects directory that is not a subject)."""
SECTIONS = ("anthropometrics", "reaction", "movement", "noise", "learning", "transfer",
            "fatigue")
CURVES = ("human", "joint", "task")
DERIVED = {"learning.joint.asymptote": ("learning.task.asymptote", "joint_over_task_asymptote"),
           "learning.task.rate": ("learning.joint.rate", "task_over_joint_rate")}
"""Keys set by an effect: key -> (the key it is a multiple of, the effect's name)."""
RATED = ("learning.joint", "learning.task")
"""Curves learnt at a rate (exponential only): task_over_joint_rate relates their rates."""


@dataclass(frozen=True)
class Dist:
    """One parameter's distribution: normal(mean=centre, sd=spread), lognormal(median=centre,
    sd of the log=spread) or fixed(centre); draws are clipped into [lo, hi]."""

    kind: str
    centre: float
    spread: float
    lo: float
    hi: float

    def values(self, z: np.ndarray) -> np.ndarray:
        """The draws for standard-normal scores ``z`` (the copula's)."""
        if self.kind == "normal":
            x = self.centre + self.spread * z
        elif self.kind == "lognormal":
            x = self.centre * np.exp(self.spread * z)
        else:
            x = np.full(np.shape(z), self.centre)
        return np.clip(x, self.lo, self.hi)


@dataclass(frozen=True)
class Correlation:
    between: tuple[str, str]
    r: float


@dataclass(frozen=True)
class Effects:
    """The mapping effects, as named assumptions (see ASSUMPTIONS.md, "Population")."""

    joint_over_task_asymptote: float
    task_over_joint_rate: float


@dataclass(frozen=True)
class Population:
    name: str
    description: str
    params: dict[str, Dist]  # dotted subject-file key -> its distribution
    curve_models: dict[str, str]  # 'human', 'joint', 'task' -> 'power' or 'exponential'
    correlations: tuple[Correlation, ...]
    effects: Effects
    source: str = ""
    fit: dict[str, Any] | None = None  # the [fit] table of a fitted population, as read

    def with_effects(self, **changes: float) -> Population:
        """The same population with some effects changed (a power analysis's hypothesis)."""
        return replace(self, effects=replace(self.effects, **changes))


def _dist(p: tl.Number) -> tl.Tagged:
    """A distribution of one subject-file number ``p``: its centre within p's range."""
    spread = tl.Number(0.0, max(p.hi - p.lo, 0.0), p.unit)
    positive = replace(p, lo=max(p.lo, 1e-9))
    build = functools.partial(Dist, lo=p.lo, hi=p.hi)
    return tl.Tagged(tag="dist", tables={
        "normal": tl.Table({"dist": tl.OneOf(("normal",), to="kind"),
                            "mean": replace(p, to="centre", default=tl.REQUIRED),
                            "sd": replace(spread, to="spread")}, into=build),
        "lognormal": tl.Table({"dist": tl.OneOf(("lognormal",), to="kind"),
                               "median": replace(positive, to="centre", default=tl.REQUIRED),
                               "sd_log": tl.Number(0.0, 2.0, to="spread")}, into=build),
        "fixed": tl.Table({"dist": tl.OneOf(("fixed",), to="kind"),
                           "value": replace(p, to="centre", default=tl.REQUIRED)},
                          into=functools.partial(build, spread=0.0)),
    })


def _dists(table: tl.Table, prefix: str) -> tl.Table:
    """The population's mirror of a subject-file table: each number becomes a distribution."""
    fields: dict[str, tl.Field] = {}
    for key, f in table.fields.items():
        dotted = f"{prefix}.{key}"
        if dotted in DERIVED or key == "task3d":
            continue  # set by an effect; task3d is learnt as 'task' (subject_file)
        if isinstance(f, tl.Number):
            fields[key] = _dist(f)
        elif isinstance(f, tl.Tagged):
            models = ("exponential",) if dotted in RATED else tuple(f.tables)
            fields[key] = tl.Tagged(tag=f.tag, tables={
                model: _dists(f.tables[model], dotted) for model in models})
        elif isinstance(f, tl.OneOf):
            fields[key] = f
    return tl.Table(fields)


RATIO = tl.Number(0.2, 5.0, hint="a ratio of the two mappings' values")
FIT_STATUS = ("fitted", "centre", "kept")
"""fitted: centre and spread from the study; centre: the spread kept from the base; kept: the
base population's distribution (the study did not identify it)."""
INTERVAL = tl.List(tl.Number(), n=2, default=None, hint="a 95 % bootstrap interval")
FIT = tl.Table({
    "study": tl.Text(blank=True), "database": tl.Text(), "base": tl.Text(),
    "subjects": tl.Number(1, 1e9, integer=True), "seed": tl.Number(0, 2**63, integer=True),
    "bootstrap": tl.Number(0, 1e9, integer=True),
    "param": tl.AnyKeys(value=tl.Table({
        "status": tl.OneOf(FIT_STATUS), "how": tl.Text(blank=True, default=""),
        "subjects": tl.Number(0, 1e9, integer=True, default=0),
        "centre_95": INTERVAL, "spread_95": INTERVAL}), default={}),
}, default=None)
"""A fitted population's record (ASSUMPTIONS.md, "Fitting a population")."""
CORRELATION = tl.Table({"between": tl.List(tl.Text(), n=2, unique=True),
                        "r": tl.Number(-0.95, 0.95)})
POPULATION = tl.Table({
    "name": tl.Text(),
    "description": tl.Text(default=""),
    **{s: _dists(SUBJECT.fields[s], s) for s in SECTIONS},
    "correlation": tl.List(CORRELATION, default=()),
    "effects": tl.Table({"joint_over_task_asymptote": RATIO, "task_over_joint_rate": RATIO},
                        into=Effects),
    "fit": FIT,
})
"""The population file's schema: the subject file's tables, each number a distribution."""


def _flatten(values: dict[str, Any], prefix: str, params: dict, models: dict) -> None:
    for key, v in values.items():
        dotted = f"{prefix}.{key}"
        if isinstance(v, Dist):
            params[dotted] = v
        elif isinstance(v, dict):
            if "model" in v:
                models[key] = v["model"]
            _flatten(v, dotted, params, models)


def parse_population(data: dict[str, Any], path: Path) -> Population:
    """Validate a decoded population file; ``path`` only names it in errors."""
    v = tl.check(data, POPULATION, path)
    params: dict[str, Dist] = {}
    models: dict[str, str] = {}
    for s in SECTIONS:
        _flatten(v[s], s, params, models)
    correlations = []
    for i, c in enumerate(v["correlation"]):
        for j, name in enumerate(c["between"]):
            if name not in params:
                raise tl.fault(path, ("correlation", i, "between", j),
                               f"not a drawn key; drawn keys are e.g. reaction.mu_s, got {name!r}")
        correlations.append(Correlation(tuple(c["between"]), c["r"]))
    pop = Population(v["name"], v["description"], params, models, tuple(correlations),
                     v["effects"], str(path), v["fit"])
    try:
        _cholesky(pop)
    except InvalidValue as exc:
        raise tl.fault(path, "correlation", str(exc)) from None
    return pop


def load_population(path: str | Path = POPULATION_FILE) -> Population:
    """Read and validate a population file (default: the shipped one)."""
    path = Path(path)
    return parse_population(tl.parse(tl.read(path, "population"), path), path)


def _dist_table(d: Dist) -> dict[str, Any]:
    if d.kind == "normal":
        return {"dist": "normal", "mean": _g(d.centre), "sd": _g(d.spread)}
    if d.kind == "lognormal":
        return {"dist": "lognormal", "median": _g(d.centre), "sd_log": _g(d.spread)}
    return {"dist": "fixed", "value": _g(d.centre)}


def _g(x: float) -> float:
    """Five significant digits: what a fit can tell, and readable."""
    return float(f"{x:.5g}")


def population_data(pop: Population) -> dict[str, Any]:
    """The population as a decoded population file (``parse_population`` reads it back)."""
    data: dict[str, Any] = {"name": pop.name, "description": pop.description}
    for key, d in pop.params.items():
        *tables, leaf = key.split(".")
        node = data
        for t in tables:
            node = node.setdefault(t, {})
        node[leaf] = _dist_table(d)
    for curve, model in pop.curve_models.items():
        data["learning"][curve] = {"model": model, **data["learning"][curve]}
    data["correlation"] = [{"between": list(c.between), "r": c.r} for c in pop.correlations]
    data["effects"] = {k: _g(v) for k, v in vars(pop.effects).items()}
    if pop.fit is not None:
        data["fit"] = pop.fit
    return data


def population_text(pop: Population, header: str = "") -> str:
    """A population file's text (TOML, by tomli-w), ``header`` as comment lines first."""
    import tomli_w

    lines = "".join(f"# {line}\n".replace("# \n", "#\n") for line in header.splitlines())
    return lines + tomli_w.dumps(population_data(pop), indent=2)


def _cholesky(pop: Population) -> np.ndarray:
    names = list(pop.params)
    corr = np.eye(len(names))
    for c in pop.correlations:
        i, j = names.index(c.between[0]), names.index(c.between[1])
        corr[i, j] = corr[j, i] = c.r
    try:
        return np.linalg.cholesky(corr)
    except np.linalg.LinAlgError:
        raise InvalidValue("the correlations together are not a valid correlation matrix "
                           "(not positive definite)") from None


def draw_values(pop: Population, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """``n`` subjects' parameters as arrays by dotted key, the effects' keys included."""
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    chol = _cholesky(pop)
    z = rng.standard_normal((n, len(pop.params))) @ chol.T
    out = {k: d.values(z[:, i]) for i, (k, d) in enumerate(pop.params.items())}
    for key, (base, effect) in DERIVED.items():
        lo, hi = _range(key)
        out[key] = np.clip(out[base] * getattr(pop.effects, effect), lo, hi)
    return out


def _range(dotted: str) -> tuple[float, float]:
    """A subject-file number's range, for the keys an effect sets."""
    section, curve, key = dotted.split(".")
    tagged = SUBJECT.fields[section].fields[curve]
    f = tagged.tables["exponential"].fields[key]
    return f.lo, f.hi


def _subject_dict(values: dict[str, np.ndarray], i: int, pop: Population, code: str) -> dict:
    data: dict[str, Any] = {"code": code, "description": f"drawn from population {pop.name}"}
    for key, arr in values.items():
        *tables, leaf = key.split(".")
        node = data
        for t in tables:
            node = node.setdefault(t, {})
        node[leaf] = float(arr[i])
    for curve, model in pop.curve_models.items():
        data["learning"][curve]["model"] = model
    return data


def draw_subjects(pop: Population, n: int, seed: int) -> tuple[SubjectParams, ...]:
    """``n`` subjects drawn from ``pop`` with ``seed``: codes P001.., each checked by the
    subject file's own schema (so valid for the subject model)."""
    values = draw_values(pop, n, np.random.default_rng(seed))
    where = Path(pop.source or "population")
    return tuple(parse_subject(_subject_dict(values, i, pop, f"P{i + 1:03d}"), where)
                 for i in range(n))
