"""Subject files: ``subjects/S01.toml`` .. ``S06.toml`` read into frozen dataclasses.

A subject file holds everything that makes one simulated person differ from another:
arm geometry (which drives the real kinematic chain), reaction-time distribution,
Fitts' law constants, practice curves per mapping, transfer between mappings,
fatigue, noise and error rates. Every value is range-checked here, once (the schema
``SUBJECT``, read by ``batak.tomlread``), so the models downstream can trust their
inputs. Any problem raises ``ConfigError`` with one line naming the file, the key and
what is allowed.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

from batak import tomlread as tl
from batak.errors import ConfigError

SKILLS = ("human", "joint", "task", "task3d")
"""Learning curves: the human section ('human') and the robot-section mappings. 'task3d' (our
3-D task-space mapping) is optional in a subject file and defaults to the 'task' curve."""
CURVE_MODELS = ("power", "exponential")


LENGTHS_M = {"l1_m": (0.0, 0.15), "upper_arm_m": (0.18, 0.40), "forearm_m": (0.22, 0.45)}
"""The arm lengths batak accepts, in metres, from a subject file and from ``batak subject add``
alike (one rule): an adult's, generously; outside them a length is a typo or a wrong unit.
The database adds that each is above zero."""


@dataclass(frozen=True)
class Anthropometrics:
    """Topological arm of the paper: O->D offset, upper arm D->E, forearm E->fist (m)."""

    l1_m: float
    upper_arm_m: float
    forearm_m: float

    @property
    def arm_length_m(self) -> float:
        """L_H, the length the paper divides by for nondimensional trajectories."""
        return self.upper_arm_m + self.forearm_m

    @property
    def reach_m(self) -> float:
        """Upper bound on the fist's distance from the shoulder joint O."""
        return self.l1_m + self.upper_arm_m + self.forearm_m


@dataclass(frozen=True)
class ReactionParams:
    """Simple RT is ex-Gaussian(mu, sigma, tau); choice adds b*log2(n) (Hick-Hyman)."""

    mu_s: float
    sigma_s: float
    tau_s: float
    hick_b_s_per_bit: float
    anticipation_p: float
    wrong_target_p: float
    lapse_p: float
    lapse_mean_s: float


@dataclass(frozen=True)
class MovementParams:
    """Fitts' law MT = a + b*log2(D/W + 1), plus variability of duration and endpoint."""

    fitts_a_s: float
    fitts_b_s_per_bit: float
    duration_cv: float
    endpoint_sd_m: float
    seq_dwell_s: float
    return_pause_s: float
    robot_path_share: float = 1.0
    """Teleoperating, how much of a stroke is planned straight for the robot's end-effector
    (1) rather than for the subject's own fist (0): batak/sim/ASSUMPTIONS.md."""


@dataclass(frozen=True)
class NoiseParams:
    """Trial-to-trial drift of speed: AR(1) in log space, sd and lag-1 correlation."""

    trial_sd: float
    trial_rho: float


@dataclass(frozen=True)
class CurveParams:
    """One practice curve: factor(n) = asymptote * (1 + gain * g(n)), g(0) = 1, g -> 0.

    power: g(n) = ((n + offset) / offset) ** -alpha  (T(n) = A + B (n + E)^-alpha)
    exponential: g(n) = exp(-rate * n)
    """

    model: Literal["power", "exponential"]
    gain: float
    asymptote: float
    alpha: float = 0.0
    offset: float = 1.0
    rate: float = 0.0


@dataclass(frozen=True)
class LearningParams:
    """Practice curves per skill, how much practice carries across tests, and its split.

    ``cross_test``: share of a trial's practice that also counts for the other tests
    with the same mapping (the mapping is learnt in Seq and used again in RxnS/RxnM).
    ``reaction_share``: share of the practice slowdown that also lands on reaction
    onset (caution in the first teleoperated trials); movement time carries all of it.
    """

    human: CurveParams
    joint: CurveParams
    task: CurveParams
    cross_test: float
    reaction_share: float
    task3d: CurveParams | None = None  # None: learnt like the 'task' mapping

    def curve(self, skill: str) -> CurveParams:
        if skill not in SKILLS:
            raise ValueError(f"skill must be one of {', '.join(SKILLS)}, got {skill!r}")
        if skill == "task3d" and self.task3d is None:
            return self.task
        return getattr(self, skill)


@dataclass(frozen=True)
class TransferParams:
    """Share of practice with one mapping that counts for the other (asymmetric)."""

    joint_to_task: float
    task_to_joint: float


@dataclass(frozen=True)
class FatigueParams:
    """Slowdown with time on task: 1 + max_slowdown * (1 - exp(-t / tau))."""

    max_slowdown: float
    tau_h: float


@dataclass(frozen=True)
class SubjectParams:
    code: str
    description: str
    anthropometrics: Anthropometrics
    reaction: ReactionParams
    movement: MovementParams
    noise: NoiseParams
    learning: LearningParams
    transfer: TransferParams
    fatigue: FatigueParams
    source: str = ""


def _curve(hi: float) -> tl.Tagged:
    """A practice curve's table; ``hi``: the largest asymptote (slowdown) allowed."""
    shared = {
        "gain": tl.Number(0.0, 5.0, hint="extra fraction of time on the first trial"),
        "asymptote": tl.Number(1.0, hi, hint="slowdown after full practice", default=1.0),
    }
    return tl.Tagged(tag="model", tables={
        "power": tl.Table({"model": tl.OneOf(("power",)), **shared,
                           "alpha": tl.Number(0.05, 1.5),
                           "offset": tl.Number(0.1, 1000.0, "trials")}, into=CurveParams),
        "exponential": tl.Table({"model": tl.OneOf(("exponential",)), **shared,
                                 "rate": tl.Number(0.001, 2.0, "per trial")}, into=CurveParams),
    })


LENGTH_FIELDS = {key: tl.Number(lo, hi, "m") for key, (lo, hi) in LENGTHS_M.items()}
"""The arm lengths' kinds: the subject file's keys and ``batak subject add``'s options."""
SHARE = tl.Number(0.0, 1.0)
TELEOP_CURVE = _curve(3.0)
SUBJECT = tl.Table({
    "code": tl.Text(),
    "description": tl.Text(default=None, hint="default: the code"),
    "anthropometrics": tl.Table(LENGTH_FIELDS, into=Anthropometrics),
    "reaction": tl.Table({
        "mu_s": tl.Number(0.10, 0.40, "s"),
        "sigma_s": tl.Number(0.0, 0.10, "s"),
        "tau_s": tl.Number(0.0, 0.30, "s"),
        "hick_b_s_per_bit": tl.Number(0.0, 0.30, "s/bit"),
        "anticipation_p": tl.Number(0.0, 0.2),
        "wrong_target_p": tl.Number(0.0, 0.2),
        "lapse_p": tl.Number(0.0, 0.2),
        "lapse_mean_s": tl.Number(0.0, 5.0, "s"),
    }, into=ReactionParams),
    "movement": tl.Table({
        "fitts_a_s": tl.Number(0.0, 0.5, "s"),
        "fitts_b_s_per_bit": tl.Number(0.01, 0.5, "s/bit"),
        "duration_cv": tl.Number(0.0, 0.5),
        "endpoint_sd_m": tl.Number(0.0, 0.05, "m"),
        "seq_dwell_s": tl.Number(0.0, 0.5, "s"),
        "return_pause_s": tl.Number(0.0, 1.0, "s"),
        "robot_path_share": tl.Number(0.0, 1.0, default=1.0),
    }, into=MovementParams),
    "noise": tl.Table({
        "trial_sd": tl.Number(0.0, 0.5, "log units"),
        "trial_rho": tl.Number(0.0, 0.99),
    }, into=NoiseParams),
    "learning": tl.Table({
        # The human section has no teleoperation, so its asymptote is the person (1.0).
        "human": _curve(1.0),
        "joint": TELEOP_CURVE,
        "task": TELEOP_CURVE,
        "task3d": replace(TELEOP_CURVE, default=None, hint="default: the task curve"),
        "cross_test": SHARE,
        "reaction_share": SHARE,
    }, into=LearningParams),
    "transfer": tl.Table({"joint_to_task": SHARE, "task_to_joint": SHARE}, into=TransferParams),
    "fatigue": tl.Table({
        "max_slowdown": tl.Number(0.0, 1.0, hint="fraction"),
        "tau_h": tl.Number(0.1, 50.0, "h"),
    }, into=FatigueParams),
})
"""The subject file's schema: every key, its kind, range and unit."""


def parse_subject(data: dict[str, Any], path: Path) -> SubjectParams:
    """Validate a decoded subject file; ``path`` is only used in error messages."""
    v = tl.check(data, SUBJECT, path)
    if v["description"] is None:
        v["description"] = v["code"]
    return SubjectParams(**v, source=str(path))


def load_subject(path: str | Path) -> SubjectParams:
    """Read and validate one subject file."""
    path = Path(path)
    return parse_subject(tl.parse(tl.read(path, "subject"), path), path)


def load_subjects(directory: str | Path) -> tuple[SubjectParams, ...]:
    """Every ``*.toml`` in a directory but a population file (``population.toml``, see
    ``batak.sim.population``), sorted by file name; codes must be unique."""
    directory = Path(directory)
    files = sorted(p for p in directory.glob("*.toml") if p.name != "population.toml")
    if not files:
        raise ConfigError(f"{directory}: no subject files (*.toml) found")
    subjects = tuple(load_subject(p) for p in files)
    seen: dict[str, Path] = {}
    for p, s in zip(files, subjects, strict=True):
        if s.code in seen:
            raise tl.fault(p, "code", f"must be unique, {s.code!r} is also in {seen[s.code]}")
        seen[s.code] = p
    return subjects
