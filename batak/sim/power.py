"""Power by simulated studies (``batak power``): how many subjects a study needs.

For each N, many studies of N subjects drawn from a population (``population``) run through
the trial-level surrogate of the robot section (``surrogate``); each study's paired outcome
(joint vs task, per subject) goes through the test ``batak report`` uses (paired t and exact
Wilcoxon: ``analysis.stats.paired_comparison``; or the sign-flip test below), and the share
of studies with p <= alpha is the power, with its exact (Clopper-Pearson) interval.

The effect of interest is a hypothesis about the population. ``size=None`` takes the
population file as it is (its [effects] are the truth). With a size, the two mappings are
first made exchangeable (``exchangeable``: the joint mapping learnt as the task one, symmetric
transfer, no pace difference), then one difference is put in: ``stable``, the joint mapping's
lasting slowdown (1 + size) times the task's; ``adaptation``, the task mapping's learning rate
``size`` times the joint's. With no difference the rejection rate is alpha (the tests' level).
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy import stats

from batak.analysis.stats import paired_comparison
from batak.engine.protocol import Protocol
from batak.sim import surrogate as sg
from batak.sim.population import Population, draw_values

SEQ_ORDER = ("TL", "TM", "TR", "BR", "BM", "BL")


@dataclass(frozen=True)
class Layout:
    """Target centres and the home position in the shoulder frame (m), x forward, z up."""

    targets: Mapping[str, tuple[float, float, float]]
    home: tuple[float, float, float]
    detect_radius_m: float = 0.03


def default_layout() -> Layout:
    """Two rows of three in a vertical plane 0.45 m ahead of the shoulder, 0.25 m apart."""
    x, dy, z = 0.45, 0.25, 0.15
    targets = {
        "TL": (x, dy, z),
        "TM": (x, 0.0, z),
        "TR": (x, -dy, z),
        "BL": (x, dy, -z),
        "BM": (x, 0.0, -z),
        "BR": (x, -dy, -z),
    }
    return Layout(targets=targets, home=(0.25, 0.0, -0.30))


EFFECTS = ("stable", "adaptation")
STATS = ("t", "wilcoxon", "signflip")
EXACT_FLIPS = 16
"""Up to this many subjects the sign-flip test enumerates all 2^n flips; above, it draws
``RANDOM_FLIPS`` of them (a seeded Monte-Carlo permutation p value, (b + 1) / (B + 1))."""
RANDOM_FLIPS = 20_000


def sign_flip_p(differences: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
    """Two-sided paired permutation p values of rows of differences (studies, n), or one row."""
    d = np.atleast_2d(np.asarray(differences, dtype=float))
    n = d.shape[1]
    if n < 1:
        raise ValueError("need at least one paired difference")
    if n <= EXACT_FLIPS:
        signs = np.array(list(itertools.product((1.0, -1.0), repeat=n)))
        p = np.mean(np.abs(signs @ d.T) >= np.abs(d.sum(axis=1)) - 1e-12, axis=0)
    else:
        rng = rng or np.random.default_rng(0)
        signs = rng.choice((1.0, -1.0), size=(RANDOM_FLIPS, n))
        b = np.sum(np.abs(signs @ d.T) >= np.abs(d.sum(axis=1)) - 1e-12, axis=0)
        p = (b + 1) / (RANDOM_FLIPS + 1)
    return p if np.ndim(differences) > 1 else float(p[0])


def p_values(a: np.ndarray, b: np.ndarray, stat: str, rng: np.random.Generator) -> np.ndarray:
    """Per study (rows), the two-sided p of the paired test ``stat`` of a vs b."""
    if stat == "signflip":
        return sign_flip_p(a - b, rng)
    key = {"t": "p_t", "wilcoxon": "p_wilcoxon"}[stat]
    return np.array([paired_comparison(x, y, n_boot=1)[key] for x, y in zip(a, b, strict=True)])


def exchangeable(pop: Population) -> Population:
    """The population with no difference between the mappings: joint learnt as task (its gain
    and rate), the same lasting slowdown, symmetric transfer (joint_to_task both ways)."""
    params = dict(pop.params)
    params["learning.joint.gain"] = params["learning.task.gain"]
    params["transfer.task_to_joint"] = params["transfer.joint_to_task"]
    swapped = replace(pop, params=params)
    return swapped.with_effects(joint_over_task_asymptote=1.0, task_over_joint_rate=1.0)


@dataclass(frozen=True)
class Question:
    """What a power analysis asks: the outcome, the hypothesis and the test."""

    effect: str = "adaptation"
    size: float | None = None  # None: the population as it is
    test: str = "Seq"
    stat: str = "t"
    alpha: float = 0.05
    target: float = 0.8

    def __post_init__(self) -> None:
        if self.effect not in EFFECTS:
            raise ValueError(f"effect must be one of {', '.join(EFFECTS)}, got {self.effect!r}")
        if self.stat not in STATS:
            raise ValueError(f"stat must be one of {', '.join(STATS)}, got {self.stat!r}")
        if not 0 < self.alpha < 1 or not 0 < self.target < 1:
            raise ValueError(f"alpha and target must be in (0, 1), got {self.alpha}, "
                             f"{self.target}")


def hypothesis(pop: Population, q: Question) -> tuple[Population, dict | None]:
    """The population the studies are drawn from, and the surrogate's rig factors (None: the
    rig's own, ``surrogate.RIG_FACTOR``) under the question's hypothesis; with a size, the
    rig treats both mappings as it treats the task mapping."""
    if q.size is None:
        return pop, None
    even = exchangeable(pop)
    rig = {(m, t): sg.RIG_FACTOR[("task", t)] for (_, t) in sg.RIG_FACTOR for m in sg.MAPPINGS}
    if q.effect == "stable":
        return even.with_effects(joint_over_task_asymptote=1.0 + q.size), rig
    return even.with_effects(task_over_joint_rate=q.size), rig


def outcomes(trials: sg.Trials, q: Question) -> tuple[np.ndarray, np.ndarray]:
    """Per subject (joint, task): stable means (s) or first-ten gaps (how much was left)."""
    if q.effect == "stable":
        return trials.stable_means(q.test, "joint"), trials.stable_means(q.test, "task")
    return trials.first_gap(q.test, "joint"), trials.first_gap(q.test, "task")


def simulate_outcomes(design: sg.Design, pop: Population, q: Question, n: int, studies: int,
                      seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(joint, task) outcomes of ``studies`` simulated studies of ``n`` subjects: (studies, n)
    each; half the subjects (the even places) joint-first, as the allocation balances them."""
    pop_h, rig = hypothesis(pop, q)
    rng = np.random.default_rng([seed, n])
    values = draw_values(pop_h, studies * n, rng)
    joint_first = np.tile(np.arange(n) % 2 == 0, studies)
    trials = sg.simulate(design, values, joint_first, rng, rig=rig)
    a, b = outcomes(trials, q)
    return a.reshape(studies, n), b.reshape(studies, n)


@dataclass(frozen=True)
class PowerPoint:
    n: int
    studies: int
    rejections: int
    power: float
    low: float
    high: float
    mean_difference: float  # mean over studies of the mean joint - task outcome
    relative_difference: float | None  # stable: mean joint / mean task - 1


def power_at(design: sg.Design, pop: Population, q: Question, n: int, studies: int,
             seed: int = 0) -> PowerPoint:
    """Power at one N, with its exact 95 % Monte-Carlo interval (Clopper-Pearson)."""
    if n < 2:
        raise ValueError(f"need at least 2 subjects, got {n}")
    a, b = simulate_outcomes(design, pop, q, n, studies, seed)
    p = p_values(a, b, q.stat, np.random.default_rng([seed, n, 1]))
    k = int(np.sum(p <= q.alpha))
    ci = stats.binomtest(k, studies).proportion_ci(method="exact")
    return PowerPoint(n, studies, k, k / studies, float(ci.low), float(ci.high),
                      float(np.mean(a - b)),
                      float(np.mean(a) / np.mean(b) - 1.0) if q.effect == "stable" else None)


def power_curve(protocol: Protocol, pop: Population, q: Question, ns: Sequence[int],
                studies: int, seed: int = 0) -> dict:
    """Power per N and the smallest N whose power reaches ``q.target`` (None if none)."""
    design = sg.design(protocol)
    points = [power_at(design, pop, q, n, studies, seed) for n in ns]
    reached = [pt.n for pt in points if pt.power >= q.target]
    return {
        "protocol": protocol.name, "population": pop.name, "effect": q.effect,
        "size": q.size, "test": q.test, "stat": q.stat, "alpha": q.alpha,
        "target_power": q.target, "studies_per_n": studies, "seed": seed,
        "smallest_n": min(reached) if reached else None,
        "points": [vars(pt) for pt in points],
    }


def analytic_t_power(n: int, dz: float, alpha: float = 0.05) -> float:
    """Power of the two-sided paired t test for a standardised effect d_z = mean / sd of the
    differences (noncentral t, noncentrality d_z sqrt(n), df n - 1)."""
    df = n - 1
    crit = stats.t.ppf(1 - alpha / 2, df)
    nc = dz * np.sqrt(n)
    return float(stats.nct.sf(crit, df, nc) + stats.nct.cdf(-crit, df, nc))


def run_bench(ns: Sequence[int], studies: int, seed: int = 0) -> dict:
    """``batak bench power``: the wall and CPU time of one power curve (wang2021, the shipped
    population, adaptation in Seq, paired t), and simulated studies per wall second."""
    import os
    import time

    from batak.engine.protocol import load_protocol
    from batak.sim.population import load_population

    proto, pop = load_protocol("wang2021"), load_population()
    t0, c0 = time.perf_counter(), time.process_time()
    result = power_curve(proto, pop, Question(), ns, studies, seed)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    total = studies * len(ns)
    return {"studies_per_s": round(total / wall, 1), "studies": total, "wall_s": round(wall, 2),
            "cpu_s": round(cpu, 2), "studies_per_cpu_s": round(total / cpu, 1),
            "ns": f"{min(ns)}..{max(ns)}", "subjects": studies * sum(ns),
            "smallest_n": result["smallest_n"], "cores": os.cpu_count()}
