"""Practice, transfer between mappings, fatigue and trial-to-trial noise.

All effects are multiplicative slowdowns on time (1.0 = the subject's rested,
fully practised human-section speed), so they compose by multiplication and keep the
ex-Gaussian's shape. Practice is counted in trials per (skill, test): skill is
'human' in the human section and the active mapping ('joint' or 'task') in the robot
section. Transfer is asymmetric and therefore order-dependent, as the paper saw:
subjects who used the joint-space mapping first adapted to the task-space mapping
faster than subjects who went the other way.
"""

from __future__ import annotations

import math

import numpy as np

from batak.sim.subject_file import (
    SKILLS,
    CurveParams,
    FatigueParams,
    LearningParams,
    NoiseParams,
    TransferParams,
)

TESTS = ("Seq", "RxnS", "RxnM")
MAPPINGS = ("joint", "task", "task3d")
TASK_FAMILY_TRANSFER = 0.8
"""Share of practice carried between the two task-space mappings ('task', 'task3d'): both
move the robot's end-effector where the fist goes, so most of what is learnt carries over."""


def check_test(test: str) -> str:
    if test not in TESTS:
        raise ValueError(f"test must be one of {', '.join(TESTS)}, got {test!r}")
    return test


def practice_remaining(curve: CurveParams, n) -> float | np.ndarray:
    """g(n): the share of the first-trial excess still left after n trials (1 -> 0)."""
    n = np.maximum(np.asarray(n, dtype=float), 0.0)
    if curve.model == "power":
        g = ((n + curve.offset) / curve.offset) ** -curve.alpha
    else:
        g = np.exp(-curve.rate * n)
    return float(g) if g.ndim == 0 else g


def practice_factor(curve: CurveParams, n) -> float | np.ndarray:
    """Slowdown after n trials: asymptote * (1 + gain * g(n)); T(n) = A + B (n + E)^-alpha
    with A = asymptote and B scaled so that the first trial is (1 + gain) times A."""
    return curve.asymptote * (1.0 + curve.gain * practice_remaining(curve, n))


def fatigue_factor(params: FatigueParams, time_on_task_s):
    """Slow saturating drift: 1 + max * (1 - exp(-t / tau)); 1.0 when rested. Arrays of
    parameters and times (the power surrogate's many subjects at once) broadcast."""
    if np.ndim(time_on_task_s) == 0 and np.ndim(params.max_slowdown) == 0:
        if time_on_task_s <= 0:
            return 1.0
        return 1.0 + params.max_slowdown * (
            1.0 - math.exp(-time_on_task_s / (3600.0 * params.tau_h)))
    t = np.maximum(np.asarray(time_on_task_s, dtype=float), 0.0)
    return 1.0 + params.max_slowdown * (1.0 - np.exp(-t / (3600.0 * params.tau_h)))


def next_trial_noise(z_prev, params: NoiseParams, rng: np.random.Generator):
    """AR(1) step of the log speed factor; stationary sd is ``trial_sd``.

    Attention and arousal wander slowly, so neighbouring trials are correlated. An array
    ``z_prev`` (with arrays of parameters) steps many subjects at once.
    """
    rho = params.trial_rho
    if np.ndim(z_prev) == 0:
        return rho * z_prev + math.sqrt(1.0 - rho * rho) * params.trial_sd * float(
            rng.standard_normal()
        )
    eps = rng.standard_normal(np.shape(z_prev))
    return rho * z_prev + np.sqrt(1.0 - rho * rho) * params.trial_sd * eps


def transfer_share(transfer: TransferParams, source: str, target: str) -> float:
    """Share of a trial with mapping ``source`` that counts as practice for ``target``."""
    if source == target:
        return 1.0
    if {source, target} == {"task", "task3d"}:
        return TASK_FAMILY_TRANSFER
    if source == "joint" and target in ("task", "task3d"):
        return transfer.joint_to_task
    if source in ("task", "task3d") and target == "joint":
        return transfer.task_to_joint
    return 0.0  # the human section does not teach teleoperation


class LearningState:
    """Trials done per (skill, test); one per simulated subject, never shared.

    Effective practice for (skill, test) = own trials of that test
    + cross_test * own trials of the other tests
    + transfer(other skill -> skill) * the other skill's practice counted the same way.
    """

    def __init__(self, learning: LearningParams, transfer: TransferParams) -> None:
        self.learning = learning
        self.transfer = transfer
        self._counts: dict[tuple[str, str], int] = {}

    def trials(self, skill: str, test: str):
        return self._counts.get((skill, test), 0)

    def record_trial(self, skill: str, test: str, n=1) -> None:
        """One more trial; ``n``: an array of 0/1 when the state holds many subjects (arrays
        as the parameters), those still running this test (the power surrogate)."""
        if skill not in SKILLS:
            raise ValueError(f"skill must be one of {', '.join(SKILLS)}, got {skill!r}")
        check_test(test)
        self._counts[(skill, test)] = self.trials(skill, test) + n

    def _own(self, skill: str, test: str) -> float:
        others = sum(self.trials(skill, t) for t in TESTS if t != test)
        return self.trials(skill, test) + self.learning.cross_test * others

    def effective_practice(self, skill: str, test: str) -> float:
        check_test(test)
        return sum(transfer_share(self.transfer, s, skill) * self._own(s, test) for s in SKILLS)

    def factor(self, skill: str, test: str) -> float:
        """Practice slowdown for the next trial of this (skill, test)."""
        f = practice_factor(self.learning.curve(skill), self.effective_practice(skill, test))
        return float(f) if np.ndim(f) == 0 else f

    def split(self, skill: str, test: str) -> tuple[float, float]:
        """(reaction factor, movement factor): the practice excess shared out."""
        f = self.factor(skill, test)
        return 1.0 + (f - 1.0) * self.learning.reaction_share, f
