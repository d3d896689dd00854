"""Power by simulated studies (``batak power``): the question, its hypothesis, the outcomes.

For each N, many studies of N subjects drawn from a population (``population``) run through
the trial-level surrogate of the robot section (``surrogate``); each study's outcomes go through
the test ``batak report`` uses (``power_tests``), and the share of studies with p <= alpha is
the power, with its exact (Clopper-Pearson) interval (``power_sweep`` runs the studies).

The effect of interest is a hypothesis about the population. ``size=None`` takes the
population file as it is (its [effects] and transfer are the truth). With a size, the two
mappings are first made exchangeable (``exchangeable``: the joint mapping learnt as the task
one, symmetric transfer, no pace difference), then one difference is put in: ``stable``, the
joint mapping's lasting slowdown (1 + size) times the task's; ``adaptation``, the task
mapping's learning rate ``size`` times the joint's; ``order``, a transfer asymmetry: the
share of joint practice that counts for the task mapping ``size`` more than the other way.
With no difference the rejection rate is the test's level: exactly for ``order``, somewhat
below it for the paired tests (the period effect: ASSUMPTIONS.md, "Power surrogate").

``stable`` and ``adaptation`` compare each subject's two mappings (paired). ``order`` is the
paper's transfer finding, between subjects: the second mapping's first-ten gap of the
joint-first group against the task-first group's.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from batak.sim import surrogate as sg
from batak.sim.population import Population, draw_values
from batak.sim.power_tests import STATS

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


EFFECTS = ("stable", "adaptation", "order")
PAIRED = ("stable", "adaptation")
"""The effects compared within subjects; ``order`` is compared between the sequence groups."""


def exchangeable(pop: Population) -> Population:
    """The population with no difference between the mappings: joint learnt as task (its gain
    and rate), the same lasting slowdown, symmetric transfer (joint_to_task both ways)."""
    params = dict(pop.params)
    params["learning.joint.gain"] = params["learning.task.gain"]
    params["transfer.task_to_joint"] = params["transfer.joint_to_task"]
    swapped = replace(pop, params=params)
    return swapped.with_effects(joint_over_task_asymptote=1.0, task_over_joint_rate=1.0)


def transfer_asymmetry(pop: Population, size: float) -> Population:
    """``pop`` with task_to_joint drawn as joint_to_task's distribution moved down by ``size``
    (a share of practice; draws stay clipped into the subject file's range)."""
    params = dict(pop.params)
    j2t = params["transfer.joint_to_task"]
    if j2t.kind == "lognormal" and not j2t.centre - size > 0:
        raise ValueError(f"a lognormal transfer's median {j2t.centre} minus the size {size} "
                         "must stay > 0")
    params["transfer.task_to_joint"] = replace(j2t, centre=j2t.centre - size)
    return replace(pop, params=params)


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

    @property
    def paired(self) -> bool:
        return self.effect in PAIRED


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
    if q.effect == "order":
        return transfer_asymmetry(even, q.size), rig
    return even.with_effects(task_over_joint_rate=q.size), rig


def joint_first(n: int) -> np.ndarray:
    """Which of a study's n subjects start with the joint mapping: the even places, so the
    groups are n/2 each, and for odd n the joint-first group has the one more (the study's
    allocation, Williams rows in blocks, makes the counts differ by at most one)."""
    return np.arange(n) % 2 == 0


def outcomes(trials: sg.Trials, q: Question) -> tuple[np.ndarray, np.ndarray]:
    """Per subject (joint, task): stable means (s) or first-ten gaps (how much was left);
    ``order``: every subject's second mapping's first-ten gap, twice (split by group later)."""
    if q.effect == "stable":
        return trials.stable_means(q.test, "joint"), trials.stable_means(q.test, "task")
    joint, task = trials.first_gap(q.test, "joint"), trials.first_gap(q.test, "task")
    if q.effect == "order":
        second = np.where(trials.joint_first, task, joint)
        return second, second
    return joint, task


def simulate_outcomes(design: sg.Design, pop: Population, q: Question, n: int, studies: int,
                      rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The outcomes of ``studies`` simulated studies of ``n`` subjects, compared by the test:
    paired effects (joint, task), (studies, n) each; ``order`` (joint-first group,
    task-first group), (studies, n_joint_first) and (studies, n_task_first)."""
    pop_h, rig = hypothesis(pop, q)
    values = draw_values(pop_h, studies * n, rng)
    first = joint_first(n)
    trials = sg.simulate(design, values, np.tile(first, studies), rng, rig=rig)
    a, b = (x.reshape(studies, n) for x in outcomes(trials, q))
    if q.paired:
        return a, b
    return a[:, first], b[:, ~first]
