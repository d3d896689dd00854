"""A trial-level surrogate of the robot section: many simulated subjects' per-trial means at once.

A power curve needs thousands of simulated studies; the full chain (board, engine, 1 kHz teleop
loop, robot dynamics) runs one subject in seconds. The surrogate keeps what makes the stable
means and the adaptation differ between subjects and mappings: the same subject model
(``learning``: practice per skill and test with cross-test and transfer shares, fatigue, the
AR(1) trial noise; ``reaction``: ex-Gaussian onsets, Hick-Hyman; ``reaching``: Fitts' law with
minimum-jerk entry into the target's sphere), the protocol's tests, stop rules (``stopping``)
and layout, and the rig's scale (the fist's targets are the robot's scaled to the arm). A
trial's mean over its hits is drawn from its distribution (sums of the hits' ex-Gaussian and
lapse parts, and the movement noise over the hits), not hit by hit. Left out: the teleop
chain's lag, the robot's dynamics and its pace floor (``RIG_FACTOR`` stands for them, measured
on the full chain: ASSUMPTIONS.md), corrective submovements, anticipations' hit times.
All subjects are arrays of parameters (``population.draw_values``), stepped trial by trial.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from batak.analysis.stats import first_gap, last_n_means
from batak.engine.protocol import Protocol, StopRule
from batak.engine.stopping import stable_windows
from batak.errors import ConfigError
from batak.sim.learning import LearningState, fatigue_factor, next_trial_noise
from batak.sim.reaching import fitts_duration, min_jerk_shape
from batak.sim.subject_file import (
    CurveParams,
    FatigueParams,
    LearningParams,
    NoiseParams,
    SubjectParams,
    TransferParams,
)
from batak.teleop.rig import load_rig

MAPPINGS = ("joint", "task")
STABLE_TRIALS = 10
"""Trials a stable mean is the mean of (the last ten, as the report's)."""
RIG_FACTOR = {("joint", "Seq"): 1.19, ("task", "Seq"): 1.15, ("joint", "RxnS"): 1.065,
              ("task", "RxnS"): 0.99, ("joint", "RxnM"): 1.057, ("task", "RxnM"): 1.07}
"""Per mapping and test, the full chain's per-trial means over the fist's (what the robot,
the teleop chain and the rig's pace floor add): the ratio of stable means, full chain over
surrogate, of S01 and S02 in a wang2021 demo at seed 1 (ASSUMPTIONS.md, "Power surrogate")."""
_S = np.linspace(0.0, 1.0, 2001)
_U = min_jerk_shape(_S)


def entry_fraction(distance_m, radius_m) -> np.ndarray:
    """Share of a minimum-jerk stroke's duration before the fist enters the target's sphere."""
    u = np.clip(1.0 - np.asarray(radius_m) / np.asarray(distance_m), 0.0, 1.0)
    return np.interp(u, _U, _S)


@dataclass(frozen=True)
class Design:
    """What the surrogate takes from a protocol and the rig: the robot section."""

    protocol: Protocol
    robot_length_m: float

    @property
    def section(self):
        return self.protocol.section("robot")


def design(protocol: Protocol, rig=None) -> Design:
    """The protocol's robot section as the surrogate runs it; a protocol it cannot run (no
    robot section, not both mappings, a test with fewer than ten trials for a stable mean,
    a mapping 'task3d') is a ConfigError naming what is missing."""
    where = protocol.source or protocol.name
    robot = protocol.section("robot")
    if set(protocol.mappings) != set(MAPPINGS):
        raise ConfigError(f"{where}: a power analysis compares the mappings joint and task, "
                          f"the protocol has {', '.join(protocol.mappings)}")
    for t in robot.tests:
        if t.stop.limit < STABLE_TRIALS:
            raise ConfigError(f"{where}: robot test {t.name} runs at most {t.stop.limit} "
                              f"trials; a stable mean needs {STABLE_TRIALS}")
    return Design(protocol, (rig or load_rig()).robot.length)


@dataclass(frozen=True)
class Trials:
    """Per-trial means (s) per test and mapping, NaN after a subject's last trial: (m, max)."""

    means: dict[tuple[str, str], np.ndarray]
    errors: dict[tuple[str, str], np.ndarray]  # anticipations and wrong targets per trial
    joint_first: np.ndarray

    def n_trials(self, test: str, mapping: str) -> np.ndarray:
        return np.isfinite(self.means[(test, mapping)]).sum(axis=1)

    def stable_means(self, test: str, mapping: str, n_last: int = STABLE_TRIALS) -> np.ndarray:
        """Mean of each subject's last ``n_last`` trials (the stable mean)."""
        return last_n_means(self.means[(test, mapping)], n_last)

    def first_gap(self, test: str, mapping: str, n: int = STABLE_TRIALS) -> np.ndarray:
        """First-ten over last-ten mean, minus 1: how much was left to learn (the report's
        ``analysis.stats.first_gap``)."""
        return first_gap(self.means[(test, mapping)], n)


def values_of(subjects: tuple[SubjectParams, ...]) -> dict[str, np.ndarray]:
    """Fixed subjects (subject files) as the arrays ``simulate`` takes."""
    out: dict[str, list] = {}
    for s in subjects:
        for section in ("anthropometrics", "reaction", "movement", "noise", "transfer",
                        "fatigue"):
            for k, v in vars(getattr(s, section)).items():
                out.setdefault(f"{section}.{k}", []).append(v)
        for k in ("cross_test", "reaction_share"):
            out.setdefault(f"learning.{k}", []).append(getattr(s.learning, k))
        for m in MAPPINGS:
            c = s.learning.curve(m)
            if c.model != "exponential":
                raise ValueError(f"{s.code}: the surrogate needs exponential {m} curves")
            for k in ("gain", "asymptote", "rate"):
                out.setdefault(f"learning.{m}.{k}", []).append(getattr(c, k))
    return {k: np.asarray(v, float) for k, v in out.items()}


def _state(v: dict[str, np.ndarray]) -> LearningState:
    def curve(m):
        return CurveParams("exponential", v[f"learning.{m}.gain"], v[f"learning.{m}.asymptote"],
                           rate=v[f"learning.{m}.rate"])
    flat = CurveParams("exponential", 0.0, 1.0, rate=1.0)  # the human section: not simulated
    learning = LearningParams(flat, curve("joint"), curve("task"), v["learning.cross_test"],
                              v["learning.reaction_share"])
    return LearningState(learning, TransferParams(v["transfer.joint_to_task"],
                                                  v["transfer.task_to_joint"]))


class _Geometry:
    """Per subject: the fist's distances and sphere (m), the stroke times' entry shares."""

    def __init__(self, d: Design, v: dict[str, np.ndarray]) -> None:
        p = d.protocol
        arm = v["anthropometrics.upper_arm_m"] + v["anthropometrics.forearm_m"]
        self.radius = p.timing.proximity_mm / 1000.0 * arm / d.robot_length_m
        self.points = {k: np.asarray(x) for k, x in p.targets_ndl.items()}
        self.home = np.asarray(p.home_ndl)
        self.arm, self.v = arm, v
        fitts = np.vectorize(fitts_duration)
        self._fitts = lambda dist: fitts(dist, 2 * self.radius, v["movement.fitts_a_s"],
                                         v["movement.fitts_b_s_per_bit"])

    def stroke(self, a, b) -> tuple[np.ndarray, np.ndarray]:
        """(duration, entry share) of a stroke from point a to b (ndl) for each subject."""
        dist = float(np.linalg.norm(self.points[b] - (self.home if a is None
                                                     else self.points[a]))) * self.arm
        return self._fitts(dist), entry_fraction(dist, self.radius)


def _base(d: Design, geo: _Geometry, test) -> dict[str, np.ndarray]:
    """A trial's deterministic parts before the trial's factors: movement (to entry)
    mean and spread over targets, per hit; Seq's inter-hit movement and dwell."""
    if test.name == "Seq":
        order = test.targets
        strokes = [geo.stroke(a, b) for a, b in itertools.pairwise(order)]
        first = geo.stroke(None, order[0])
        prev = [first, *strokes[:-1]]
        move = sum(t0 * (1 - e0) + t1 * e1 for (t0, e0), (t1, e1) in zip(prev, strokes,
                                                                            strict=True))
        return {"move": move / len(strokes), "spread": np.zeros_like(move),
                "intervals": len(strokes)}
    reach = np.array([t * e for t, e in (geo.stroke(None, k) for k in test.targets)])
    return {"move": reach.mean(axis=0), "spread": reach.std(axis=0), "intervals": test.hits}


def _trial_means(test, base, v, rf, mf, s, rng) -> tuple[np.ndarray, np.ndarray]:
    """One trial's mean over its hits, and its error count, for every subject."""
    m = rf.shape[0]
    k = base["intervals"]
    cv = v["movement.duration_cv"]
    move = base["move"] * mf * s
    move_noise = np.sqrt((cv * base["move"]) ** 2 + base["spread"] ** 2) / math.sqrt(k)
    move = move + mf * s * move_noise * rng.standard_normal(m)
    if test.name == "Seq":
        dwell = v["movement.seq_dwell_s"] * rf * s
        return move + dwell, np.zeros(m)
    n_alt = len(test.targets)
    rt = v["reaction.mu_s"] + v["reaction.hick_b_s_per_bit"] * math.log2(n_alt)
    onset = rf * s * (rt + v["reaction.sigma_s"] * rng.standard_normal(m) / math.sqrt(k)
                      + v["reaction.tau_s"] * rng.gamma(k, 1.0, m) / k)
    lapses = (rng.random((m, k)) < v["reaction.lapse_p"][:, None]).sum(axis=1)
    some = np.flatnonzero(lapses)
    onset[some] += v["reaction.lapse_mean_s"][some] * rng.gamma(lapses[some]) / k
    p_err = v["reaction.anticipation_p"] + (v["reaction.wrong_target_p"] if n_alt > 1 else 0.0)
    # errors before the k-th valid hit: negative binomial, as a gamma-Poisson mixture
    errors = rng.poisson(rng.gamma(k, 1.0, m) * p_err / (1.0 - p_err))
    return onset + move, errors.astype(float)


def _trial_s(test, mean, d: Design) -> np.ndarray:
    """Time on task of one trial (for fatigue): hits, delays, returns and the rest after."""
    t = d.protocol.timing
    per_hit = mean if test.name == "Seq" else 2.0 * mean + float(np.mean(t.delay_s))
    return test.hits * per_hit + t.inter_trial_s


def _stopped(rule: StopRule, y: np.ndarray, n: int) -> np.ndarray:
    """Which subjects' stop rule ends the test after their first n trials (all running)."""
    if rule.rule == "fixed":
        return np.full(y.shape[0], n >= rule.trials)
    if n >= rule.max_trials:
        return np.ones(y.shape[0], bool)
    if n < max(rule.min_trials, rule.window):
        return np.zeros(y.shape[0], bool)
    return stable_windows(np.nan_to_num(y[:, n - rule.window:n], nan=-1.0), rule.max_cv,
                          rule.max_trend)


def simulate(d: Design, v: dict[str, np.ndarray], joint_first: np.ndarray,
             rng: np.random.Generator, rig: dict[tuple[str, str], float] | None = None) -> Trials:
    """The robot section of every subject (arrays ``v``), in each one's mapping order;
    ``rig``: the factor per (mapping, test) of the rig (default ``RIG_FACTOR``)."""
    rig = RIG_FACTOR if rig is None else rig
    m = len(joint_first)
    state = _state(v)
    geo = _Geometry(d, v)
    noise = NoiseParams(v["noise.trial_sd"], v["noise.trial_rho"])
    fatigue = FatigueParams(v["fatigue.max_slowdown"], v["fatigue.tau_h"])
    tests = d.section.tests
    bases = {t.name: _base(d, geo, t) for t in tests}
    z = np.zeros(m)
    clock = np.zeros(m)
    means = {(t.name, mp): np.full((m, t.stop.limit), np.nan) for t in tests for mp in MAPPINGS}
    errors = {k: y.copy() for k, y in means.items()}
    for part in range(2):
        for test in tests:
            limit = test.stop.limit
            first = part == 0
            ys = {mp: means[(test.name, mp)] for mp in MAPPINGS}
            running = np.ones(m, bool)
            for n in range(limit):
                z = np.where(running, next_trial_noise(z, noise, rng), z)
                s = fatigue_factor(fatigue, clock) * np.exp(z)
                for mapping in MAPPINGS:
                    mine = running & ((joint_first == first) if mapping == "joint"
                                      else (joint_first != first))
                    if not mine.any():
                        continue
                    rf, mf = state.split(mapping, test.name)
                    y, err = _trial_means(test, bases[test.name], v, rf, mf, s, rng)
                    y = y * rig[(mapping, test.name)]
                    state.record_trial(mapping, test.name, mine.astype(float))
                    ys[mapping][mine, n] = y[mine]
                    errors[(test.name, mapping)][mine, n] = err[mine]
                    clock = np.where(mine, clock + _trial_s(test, y, d), clock)
                done = np.zeros(m, bool)
                for mapping in MAPPINGS:
                    done |= _stopped(test.stop, ys[mapping], n + 1)
                running &= ~done
                if not running.any():
                    break
    return Trials(means, errors, np.asarray(joint_first, bool))
