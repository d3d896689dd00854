"""``SimulatedSubject``: a person doing Seq, RxnS and RxnM, for the simulation driver.

The driver calls ``start_trial`` once per trial, then ``respond`` per stimulus (RxnS,
RxnM) or ``seq_movement`` per target (Seq), and ``return_home`` after a reaction hit.
Each call returns the fist's planned path in the subject's shoulder frame (metres)
with times in seconds relative to one reference event: stimulus onset for
``respond``, the previous hit for ``seq_movement``. In the human section the driver
feeds these positions to the virtual board's proximity switches; in the robot
section they are the human hand positions that enter the teleop chain, and the hit
time the driver sees is the robot's, not the ``hit_s`` reported here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Protocol

import numpy as np

from batak.sim.learning import (
    MAPPINGS,
    TESTS,
    LearningState,
    check_test,
    fatigue_factor,
    next_trial_noise,
)
from batak.sim.reaching import MinJerkPath, as_point, fitts_duration, inside_sphere
from batak.sim.reaction import ExGaussian, choice_rt
from batak.sim.subject_file import SubjectParams, load_subject

SECTIONS = ("human", "robot")
ResponseKind = Literal["hit", "anticipation", "wrong_target", "miss"]
VIA_STEPS = 16
"""Steps of the path fraction at which a teleoperator's curved fist path is planned (a
spline joins them: the robot's end-effector stays within a few micrometres of its line)."""


class Teleop(Protocol):
    """What a teleoperating subject knows of the robot it steers (``SimulatedRig`` in the
    robot section; None in the human section, where the fist is the striker)."""

    def pace(self, path: MinJerkPath) -> float:
        """The shortest duration (s) in which the robot follows ``path`` (given at 1 s)."""

    def fist_for_robot_line(self, start: np.ndarray, end: np.ndarray,
                            u: np.ndarray) -> np.ndarray | None:
        """Fist positions (len(u), 3) that put the robot's end-effector at fractions ``u``
        of the straight line between where fist ``start`` and fist ``end`` put it; None
        where the mapping cannot (the line leaves the robot's workspace)."""

MIN_REACTION_S = 0.100
"""Below this a response cannot be a reaction to the stimulus (it is an anticipation)."""
ANTICIPATION_WINDOW_S = (-0.25, 0.10)
"""Hit times of anticipatory presses, relative to stimulus onset."""
CORRECTION_LATENCY_S = 0.12
"""Visual feedback loop before a corrective submovement (about 100-150 ms)."""
HOME_WIDTH_M = 0.10
"""The resting position is not a precise target: a wide Fitts width for the return."""


@dataclass(frozen=True)
class Segment:
    """One minimum-jerk submovement starting ``onset_s`` after the reference event."""

    onset_s: float
    path: MinJerkPath

    @property
    def end_s(self) -> float:
        return self.onset_s + self.path.duration_s


@dataclass(frozen=True)
class Movement:
    """A primary minimum-jerk stroke, plus a corrective one if the first landed off target.

    Times are relative to the owning response's reference event; before the first
    onset the fist is at ``start``, after ``end_s`` it rests at ``end``.
    """

    segments: tuple[Segment, ...]

    @property
    def start(self) -> np.ndarray:
        return self.segments[0].path.start

    @property
    def end(self) -> np.ndarray:
        return self.segments[-1].path.end

    @property
    def onset_s(self) -> float:
        return self.segments[0].onset_s

    @property
    def end_s(self) -> float:
        return self.segments[-1].end_s

    @property
    def duration_s(self) -> float:
        return self.end_s - self.onset_s

    def position_at(self, t):
        """Fist position(s) at reference-relative time(s) t: (3,) or (len(t), 3)."""
        t = np.asarray(t, dtype=float)
        out = self.segments[0].path.position(t - self.segments[0].onset_s)
        for seg in self.segments[1:]:
            later = (t >= seg.onset_s)[..., None] if t.ndim else t >= seg.onset_s
            out = np.where(later, seg.path.position(t - seg.onset_s), out)
        return out

    def sample(self, rate_hz: float, t_ref: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """All loop ticks k/rate (absolute; the reference event at ``t_ref``) from onset to
        rest, with positions (N, 3): a whole movement in one vectorised call."""
        k0 = math.ceil((t_ref + self.onset_s) * rate_hz - 1e-9)
        k1 = math.ceil((t_ref + self.end_s) * rate_hz - 1e-9)
        times = np.arange(k0, k1 + 1) / rate_hz
        return times, self.position_at(times - t_ref)

    def entry_time(self, center, radius_m: float) -> float | None:
        """First reference-relative time the fist is within ``radius_m`` of ``center``."""
        for seg in self.segments:
            te = seg.path.entry_time(center, radius_m)
            if te is not None:
                return seg.onset_s + te
        return None

    def first_sample_inside(
        self, center, radius_m: float, rate_hz: float, t_ref: float = 0.0
    ) -> float | None:
        """The first loop tick (absolute) at which a stepwise loop sees the fist inside."""
        for seg in self.segments:
            tk = seg.path.first_sample_inside(center, radius_m, rate_hz, t0=t_ref + seg.onset_s)
            if tk is not None:
                return tk
        return None


@dataclass(frozen=True)
class Response:
    """One stroke towards a target and what it did.

    ``reaction_s``: movement onset; ``hit_s``: first entry of the fist into the
    detection sphere of ``hit_target``; both relative to the reference event
    (stimulus onset, or the previous hit in Seq). ``aimed_target`` is where the fist
    went (differs from ``target`` for a wrong-target hit or a wrong guess).
    """

    kind: ResponseKind
    target: str
    aimed_target: str
    hit_target: str | None
    reaction_s: float
    hit_s: float | None
    movement: Movement


@dataclass(frozen=True)
class TrialState:
    """The subject's condition for one trial: factors multiply times (1.0 = rested, practised)."""

    test: str
    section: str
    mapping: str | None
    skill: str
    practice_trials: float
    reaction_factor: float
    movement_factor: float
    fatigue_factor: float
    noise_factor: float

    @property
    def speed_factor(self) -> float:
        """What applies to every duration: fatigue times this trial's noise."""
        return self.fatigue_factor * self.noise_factor


class SimulatedSubject:
    """A seeded model person. All randomness comes from the ``rng`` passed in."""

    def __init__(self, params: SubjectParams, rng: np.random.Generator) -> None:
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        self.params = params
        self._rng = rng
        self._learning = LearningState(params.learning, params.transfer)
        self._z = 0.0
        self._trial: TrialState | None = None

    @classmethod
    def from_file(cls, path: str | Path, rng: np.random.Generator) -> SimulatedSubject:
        return cls(load_subject(path), rng)

    @property
    def code(self) -> str:
        return self.params.code

    @property
    def trial(self) -> TrialState | None:
        return self._trial

    def practice(self, skill: str, test: str) -> int:
        """Trials done so far with this skill ('human', 'joint', 'task') and test."""
        return self._learning.trials(skill, test)

    # --- trials -----------------------------------------------------------------------

    def start_trial(
        self, test: str, section: str, mapping: str | None = None, *, session_time_s: float = 0.0
    ) -> TrialState:
        """Begin a trial; practice counts trials started before this one.

        ``mapping`` is None in the human section and 'joint', 'task' or 'task3d' in the robot
        section. ``session_time_s`` is time on task since the section began (fatigue).
        """
        check_test(test)
        if section not in SECTIONS:
            raise ValueError(f"section must be one of {', '.join(SECTIONS)}, got {section!r}")
        if section == "human" and mapping is not None:
            raise ValueError(f"the human section has no mapping, got {mapping!r}")
        if section == "robot" and mapping not in MAPPINGS:
            raise ValueError(
                f"robot section mapping must be one of {', '.join(MAPPINGS)}, got {mapping!r}"
            )
        if session_time_s < 0:
            raise ValueError(f"session_time_s must be >= 0, got {session_time_s}")
        skill = "human" if section == "human" else mapping
        rt_f, mt_f = self._learning.split(skill, test)
        n_eff = self._learning.effective_practice(skill, test)
        self._learning.record_trial(skill, test)
        self._z = next_trial_noise(self._z, self.params.noise, self._rng)
        self._trial = TrialState(
            test=test,
            section=section,
            mapping=mapping,
            skill=skill,
            practice_trials=n_eff,
            reaction_factor=rt_f,
            movement_factor=mt_f,
            fatigue_factor=fatigue_factor(self.params.fatigue, session_time_s),
            noise_factor=math.exp(self._z),
        )
        return self._trial

    def _require(self, tests: Sequence[str]) -> TrialState:
        if self._trial is None or self._trial.test not in tests:
            now = None if self._trial is None else self._trial.test
            raise ValueError(f"call start_trial with test in {tuple(tests)} first (current: {now})")
        return self._trial

    # --- building blocks ------------------------------------------------------------

    def _duration_noise(self) -> float:
        cv = self.params.movement.duration_cv
        return math.exp(cv * float(self._rng.standard_normal()) - 0.5 * cv * cv)

    def _stroke(
        self,
        start: np.ndarray,
        center: np.ndarray,
        onset_s: float,
        width_m: float,
        radius_m: float,
        trial: TrialState,
        teleop: Teleop | None = None,
    ) -> Movement:
        """Aimed punch with endpoint scatter; a corrective submovement if it lands off target."""
        mv = self.params.movement
        end = (
            center + self._rng.normal(0.0, mv.endpoint_sd_m, 3) if mv.endpoint_sd_m > 0 else center
        )
        factor = trial.movement_factor * trial.speed_factor
        primary = self._segment(start, end, onset_s, width_m, factor, teleop)
        if primary.path.entry_time(center, radius_m) is not None:
            return Movement((primary,))
        corr_onset = primary.end_s + CORRECTION_LATENCY_S * trial.speed_factor
        return Movement((primary,
                         self._segment(end, center, corr_onset, width_m, factor, teleop)))

    def _segment(self, start, end, onset_s: float, width_m: float, factor: float,
                 teleop: Teleop | None = None) -> Segment:
        """A minimum-jerk stroke in Fitts time (``path``)."""
        mv = self.params.movement
        distance = float(np.linalg.norm(end - start))
        base = fitts_duration(distance, width_m, mv.fitts_a_s, mv.fitts_b_s_per_bit)
        duration = max(base * factor * self._duration_noise(), 1e-3)
        return Segment(onset_s, self.path(start, end, duration, teleop))

    def path(self, start, end, duration_s: float, teleop: Teleop | None = None) -> MinJerkPath:
        """The fist's path of a stroke from ``start`` to ``end`` taking ``duration_s``.

        Teleoperating, the subject steers the robot's end-effector: a share
        ``robot_path_share`` of the path is planned straight in the robot's space (the fist
        follows whatever curve the mapping asks for), the rest straight in the fist's own
        (batak/sim/ASSUMPTIONS.md); and the stroke never outruns the robot
        (``SimulatedRig.pace``).
        """
        start, end = as_point(start, "start"), as_point(end, "end")
        if teleop is None:
            return MinJerkPath(start, end, duration_s)
        share = self.params.movement.robot_path_share
        via = None
        if share > 0.0:
            u = np.linspace(0.0, 1.0, VIA_STEPS + 1)
            steered = teleop.fist_for_robot_line(start, end, u)
            if steered is not None:
                via = (1.0 - share) * (start + np.multiply.outer(u, end - start)) \
                    + share * steered
                via[0], via[-1] = start, end
        unit = MinJerkPath(start, end, 1.0, via)
        return unit.timed(max(duration_s, teleop.pace(unit)))

    def _simple_rt(self, trial: TrialState) -> ExGaussian:
        r = self.params.reaction
        return ExGaussian(r.mu_s, r.sigma_s, r.tau_s).scaled(
            trial.reaction_factor * trial.speed_factor
        )

    def _wrong_target(self, target: str, points: Mapping[str, np.ndarray]) -> str:
        """Neighbours are confused more often: weight 1/d^2 from the lit target."""
        others = [k for k in points if k != target]
        d2 = np.array([float(np.sum((points[k] - points[target]) ** 2)) for k in others])
        w = 1.0 / np.maximum(d2, 1e-6)
        return others[int(self._rng.choice(len(others), p=w / w.sum()))]

    @staticmethod
    def _points(targets: Mapping[str, object], target: str) -> dict[str, np.ndarray]:
        if target not in targets:
            raise ValueError(f"target {target!r} is not among targets {sorted(targets)}")
        return {k: as_point(v, f"targets[{k!r}]") for k, v in targets.items()}

    @staticmethod
    def _check_geometry(radius_m: float, width_m: float | None) -> float:
        if not radius_m > 0:
            raise ValueError(f"detect_radius_m must be > 0, got {radius_m}")
        width = 2.0 * radius_m if width_m is None else width_m
        if not width > 0:
            raise ValueError(f"target_width_m must be > 0, got {width_m}")
        return width

    # --- what the driver calls ------------------------------------------------------

    def respond(
        self,
        target: str,
        targets: Mapping[str, object],
        start_pos,
        n_alternatives: int,
        detect_radius_m: float,
        *,
        target_width_m: float | None = None,
        timeout_s: float | None = None,
        teleop: Teleop | None = None,
    ) -> Response:
        """React to ``target`` lighting (RxnS: n_alternatives=1, RxnM: 6).

        ``targets`` maps every target name to its centre (the fist position that
        counts as punching it); ``start_pos`` is where the fist is at stimulus onset.
        Times are relative to stimulus onset. Kind 'miss' means no hit by ``timeout_s``.
        """
        trial = self._require(("RxnS", "RxnM"))
        points = self._points(targets, target)
        width = self._check_geometry(detect_radius_m, target_width_m)
        start = as_point(start_pos, "start_pos")
        r = self.params.reaction
        dist = choice_rt(
            self._simple_rt(trial),
            n_alternatives,
            r.hick_b_s_per_bit * trial.reaction_factor * trial.speed_factor,
        )

        u = float(self._rng.random())
        if u < r.anticipation_p:
            kind: ResponseKind = "anticipation"
            pool = list(points) if n_alternatives > 1 else [target]
            aimed = pool[int(self._rng.integers(len(pool)))]
        elif n_alternatives > 1 and len(points) > 1 and u < r.anticipation_p + r.wrong_target_p:
            kind, aimed = "wrong_target", self._wrong_target(target, points)
        else:
            kind, aimed = "hit", target

        if kind == "anticipation":
            hit_s = float(self._rng.uniform(*ANTICIPATION_WINDOW_S))
            probe = self._stroke(start, points[aimed], 0.0, width, detect_radius_m, trial,
                                 teleop)
            shift = hit_s - (probe.entry_time(points[aimed], detect_radius_m) or probe.end_s)
            movement = Movement(tuple(Segment(s.onset_s + shift, s.path) for s in probe.segments))
        else:
            onset = max(dist.sample(self._rng), MIN_REACTION_S)
            if self._rng.random() < r.lapse_p:
                onset += float(self._rng.exponential(r.lapse_mean_s)) if r.lapse_mean_s > 0 else 0.0
            movement = self._stroke(start, points[aimed], onset, width, detect_radius_m, trial,
                                    teleop)
        hit = movement.entry_time(points[aimed], detect_radius_m)
        hit_target = aimed if hit is not None else None
        if hit is None or (timeout_s is not None and hit > timeout_s):
            kind, hit_target = "miss", None
        return Response(kind, target, aimed, hit_target, movement.onset_s, hit, movement)

    def seq_movement(
        self,
        target: str,
        targets: Mapping[str, object],
        start_pos,
        detect_radius_m: float,
        *,
        previous: Response | None = None,
        target_width_m: float | None = None,
        teleop: Teleop | None = None,
    ) -> Response:
        """The next stroke of a Seq trial. The target is known, so there is no decision
        stage: after ``previous`` the fist finishes its stroke, dwells briefly and moves
        on, and the inter-hit time is mostly movement. Times are relative to the
        previous hit (or, for the first stroke, to the go signal, with a simple RT).
        """
        trial = self._require(("Seq",))
        points = self._points(targets, target)
        width = self._check_geometry(detect_radius_m, target_width_m)
        start = as_point(start_pos, "start_pos")
        if previous is None:
            onset = max(self._simple_rt(trial).sample(self._rng), MIN_REACTION_S)
        else:
            if previous.hit_s is None:
                raise ValueError("previous Seq stroke has no hit; repeat it before moving on")
            dwell = self.params.movement.seq_dwell_s * trial.reaction_factor * trial.speed_factor
            onset = previous.movement.end_s - previous.hit_s + dwell * self._duration_noise()
        movement = self._stroke(start, points[target], onset, width, detect_radius_m, trial,
                                teleop)
        hit = movement.entry_time(points[target], detect_radius_m)
        kind: ResponseKind = "hit" if hit is not None else "miss"
        return Response(
            kind, target, target, target if hit is not None else None, onset, hit, movement
        )

    def return_home(self, response: Response, home_pos,
                    teleop: Teleop | None = None) -> Movement:
        """Back to the initial position after a stroke, in the response's time base."""
        trial = self._require(TESTS)
        home = as_point(home_pos, "home_pos")
        pause = self.params.movement.return_pause_s * trial.speed_factor * self._duration_noise()
        onset = response.movement.end_s + pause
        seg = self._segment(
            response.movement.end,
            home,
            onset,
            HOME_WIDTH_M,
            trial.movement_factor * trial.speed_factor,
            teleop,
        )
        return Movement((seg,))


__all__ = [
    "Movement",
    "Response",
    "Segment",
    "SimulatedSubject",
    "Teleop",
    "TrialState",
    "inside_sphere",
]
