"""A tiny power-analysis helper driven by the subject model alone (no board, no robot).

It answers "with six subjects like these, how often would a study see a difference
between the joint and task mappings?" by drawing many simulated studies. Times are
the fist's hit times in human space, so robot dynamics and the teleop chain are left
out: use it to size a study, not to predict its numbers.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from batak.sim.behaviour import SimulatedSubject
from batak.sim.subject_file import SubjectParams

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


def _trial_mean(
    subject: SimulatedSubject, test: str, layout: Layout, rng: np.random.Generator
) -> float:
    """Mean recorded time of one trial: 5 inter-hit times (Seq) or 10 reaction hits."""
    if test == "Seq":
        prev, pos, times = None, layout.home, []
        for name in SEQ_ORDER:
            prev = subject.seq_movement(
                name, layout.targets, pos, layout.detect_radius_m, previous=prev
            )
            pos = prev.movement.end
            times.append(prev.hit_s)
        return float(np.mean(times[1:]))
    names = list(layout.targets)
    n_alt = 1 if test == "RxnS" else len(names)
    times = []
    for _ in range(10):
        target = "TM" if test == "RxnS" else names[int(rng.integers(len(names)))]
        r = subject.respond(target, layout.targets, layout.home, n_alt, layout.detect_radius_m)
        if r.hit_s is not None and r.kind != "anticipation":
            times.append(r.hit_s)
    return float(np.mean(times)) if times else float("nan")


def simulate_stable_means(
    subjects: Sequence[SubjectParams],
    orders: Sequence[tuple[str, str]],
    test: str,
    trials_per_mapping: int,
    n_studies: int,
    rng: np.random.Generator,
    layout: Layout | None = None,
) -> np.ndarray:
    """Stable means (mean of the last ten trials) per study, subject and mapping.

    ``orders[i]`` is subject i's mapping order, e.g. ('joint', 'task'). Returns an
    array (n_studies, n_subjects, 2) in seconds, last axis ordered (joint, task).
    """
    if len(orders) != len(subjects):
        raise ValueError(
            f"need one mapping order per subject, got {len(orders)} for {len(subjects)}"
        )
    if trials_per_mapping < 10:
        raise ValueError(f"stable means need >= 10 trials per mapping, got {trials_per_mapping}")
    layout = layout or default_layout()
    out = np.empty((n_studies, len(subjects), 2))
    for k in range(n_studies):
        for i, (params, order) in enumerate(zip(subjects, orders, strict=True)):
            subject = SimulatedSubject(params, rng)
            for mapping in order:
                means = []
                for _ in range(trials_per_mapping):
                    subject.start_trial(test, "robot", mapping)
                    means.append(_trial_mean(subject, test, layout, rng))
                out[k, i, ("joint", "task").index(mapping)] = np.nanmean(means[-10:])
    return out


def sign_flip_p(differences: np.ndarray) -> float:
    """Exact two-sided paired permutation p-value (all 2^n sign flips; n <= 16)."""
    d = np.asarray(differences, dtype=float)
    if d.ndim != 1 or not 1 <= d.size <= 16:
        raise ValueError(f"need 1-16 paired differences, got shape {d.shape}")
    signs = np.array(list(itertools.product((1.0, -1.0), repeat=d.size)))
    null = np.abs(signs @ d)
    return float(np.mean(null >= abs(d.sum()) - 1e-12))


def power(stable_means: np.ndarray, alpha: float = 0.05) -> float:
    """Share of simulated studies whose joint-vs-task sign-flip test has p <= alpha."""
    diffs = stable_means[..., 0] - stable_means[..., 1]
    return float(np.mean([sign_flip_p(d) <= alpha for d in diffs]))
