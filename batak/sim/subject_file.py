"""Subject files: ``subjects/S01.toml`` .. ``S06.toml`` read into frozen dataclasses.

A subject file holds everything that makes one simulated person differ from another:
arm geometry (which drives the real kinematic chain), reaction-time distribution,
Fitts' law constants, practice curves per mapping, transfer between mappings,
fatigue, noise and error rates. Every value is range-checked here, once, so the
models downstream can trust their inputs. Any problem raises ``ConfigError`` with
one line naming the file, the key and what is allowed.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from batak.errors import ConfigError
from batak.textfile import config_text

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


class _Reader:
    """Checks one TOML table; every error names the file and the dotted key."""

    def __init__(self, path: Path, table: Any, prefix: str) -> None:
        self.path = path
        self.prefix = prefix
        if not isinstance(table, dict):
            self.fail(prefix.rstrip("."), "a table", table)
        self.table: dict[str, Any] = table
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.prefix}{name}"

    def fail(self, key: str, allowed: str, got: Any) -> None:
        raise ConfigError(f"{self.path}: key '{key}' must be {allowed}, got {got!r}")

    def raw(self, name: str, allowed: str, default: Any = ...) -> Any:
        self.used.add(name)
        if name not in self.table:
            if default is not ...:
                return default
            raise ConfigError(f"{self.path}: missing key '{self.key(name)}' ({allowed})")
        return self.table[name]

    def number(self, name: str, lo: float, hi: float, unit: str = "", default: Any = ...) -> float:
        allowed = f"a number in [{lo}, {hi}]{' ' + unit if unit else ''}"
        value = self.raw(name, allowed, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not lo <= value <= hi:
            self.fail(self.key(name), allowed, value)
        return float(value)

    def choice(self, name: str, allowed: tuple[str, ...]) -> str:
        text = "one of " + ", ".join(repr(a) for a in allowed)
        value = self.raw(name, text)
        if value not in allowed:
            self.fail(self.key(name), text, value)
        return value

    def string(self, name: str, default: Any = ...) -> str:
        value = self.raw(name, "a string", default)
        if not isinstance(value, str) or not value.strip():
            self.fail(self.key(name), "a non-empty string", value)
        return value

    def sub(self, name: str) -> _Reader:
        return _Reader(self.path, self.raw(name, "a table"), f"{self.prefix}{name}.")

    def done(self) -> None:
        extra = sorted(set(self.table) - self.used)
        if extra:
            allowed = ", ".join(sorted(self.used))
            raise ConfigError(
                f"{self.path}: unknown key '{self.key(extra[0])}' (allowed here: {allowed})"
            )


def _curve(r: _Reader, skill: str) -> CurveParams:
    c = r.sub(skill)
    model = c.choice("model", CURVE_MODELS)
    gain = c.number("gain", 0.0, 5.0, "(extra fraction of time on the first trial)")
    # The human section has no teleoperation, so its asymptote is the person (1.0).
    hi = 1.0 if skill == "human" else 3.0
    asymptote = c.number("asymptote", 1.0, hi, "(slowdown after full practice)", default=1.0)
    if model == "power":
        curve = CurveParams(
            model="power",
            gain=gain,
            asymptote=asymptote,
            alpha=c.number("alpha", 0.05, 1.5),
            offset=c.number("offset", 0.1, 1000.0, "trials"),
        )
    else:
        curve = CurveParams(
            model="exponential",
            gain=gain,
            asymptote=asymptote,
            rate=c.number("rate", 0.001, 2.0, "per trial"),
        )
    c.done()
    return curve


def parse_subject(data: dict[str, Any], path: Path) -> SubjectParams:
    """Validate a decoded subject file; ``path`` is only used in error messages."""
    top = _Reader(path, data, "")
    code = top.string("code")

    a = top.sub("anthropometrics")
    anthro = Anthropometrics(
        **{key: a.number(key, lo, hi, "m") for key, (lo, hi) in LENGTHS_M.items()},
    )
    a.done()

    r = top.sub("reaction")
    reaction = ReactionParams(
        mu_s=r.number("mu_s", 0.10, 0.40, "s"),
        sigma_s=r.number("sigma_s", 0.0, 0.10, "s"),
        tau_s=r.number("tau_s", 0.0, 0.30, "s"),
        hick_b_s_per_bit=r.number("hick_b_s_per_bit", 0.0, 0.30, "s/bit"),
        anticipation_p=r.number("anticipation_p", 0.0, 0.2),
        wrong_target_p=r.number("wrong_target_p", 0.0, 0.2),
        lapse_p=r.number("lapse_p", 0.0, 0.2),
        lapse_mean_s=r.number("lapse_mean_s", 0.0, 5.0, "s"),
    )
    r.done()

    m = top.sub("movement")
    movement = MovementParams(
        fitts_a_s=m.number("fitts_a_s", 0.0, 0.5, "s"),
        fitts_b_s_per_bit=m.number("fitts_b_s_per_bit", 0.01, 0.5, "s/bit"),
        duration_cv=m.number("duration_cv", 0.0, 0.5),
        endpoint_sd_m=m.number("endpoint_sd_m", 0.0, 0.05, "m"),
        seq_dwell_s=m.number("seq_dwell_s", 0.0, 0.5, "s"),
        return_pause_s=m.number("return_pause_s", 0.0, 1.0, "s"),
    )
    m.done()

    n = top.sub("noise")
    noise = NoiseParams(
        trial_sd=n.number("trial_sd", 0.0, 0.5, "(log units)"),
        trial_rho=n.number("trial_rho", 0.0, 0.99),
    )
    n.done()

    lr = top.sub("learning")
    learning = LearningParams(
        human=_curve(lr, "human"),
        joint=_curve(lr, "joint"),
        task=_curve(lr, "task"),
        cross_test=lr.number("cross_test", 0.0, 1.0),
        reaction_share=lr.number("reaction_share", 0.0, 1.0),
        task3d=_curve(lr, "task3d") if "task3d" in lr.table else None,
    )
    lr.used.add("task3d")
    lr.done()

    t = top.sub("transfer")
    transfer = TransferParams(
        joint_to_task=t.number("joint_to_task", 0.0, 1.0),
        task_to_joint=t.number("task_to_joint", 0.0, 1.0),
    )
    t.done()

    f = top.sub("fatigue")
    fatigue = FatigueParams(
        max_slowdown=f.number("max_slowdown", 0.0, 1.0, "(fraction)"),
        tau_h=f.number("tau_h", 0.1, 50.0, "h"),
    )
    f.done()

    description = top.string("description", default=code)
    top.done()
    return SubjectParams(
        code=code,
        description=description,
        anthropometrics=anthro,
        reaction=reaction,
        movement=movement,
        noise=noise,
        learning=learning,
        transfer=transfer,
        fatigue=fatigue,
        source=str(path),
    )


def load_subject(path: str | Path) -> SubjectParams:
    """Read and validate one subject file."""
    path = Path(path)
    try:
        data = tomllib.loads(config_text(path.read_bytes(), str(path)))
    except FileNotFoundError as exc:
        raise ConfigError(f"{path}: subject file not found") from exc
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read subject file ({exc.strerror})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from exc
    return parse_subject(data, path)


def load_subjects(directory: str | Path) -> tuple[SubjectParams, ...]:
    """Every ``*.toml`` in a directory, sorted by file name; codes must be unique."""
    directory = Path(directory)
    files = sorted(directory.glob("*.toml"))
    if not files:
        raise ConfigError(f"{directory}: no subject files (*.toml) found")
    subjects = tuple(load_subject(p) for p in files)
    seen: dict[str, Path] = {}
    for p, s in zip(files, subjects, strict=True):
        if s.code in seen:
            raise ConfigError(
                f"{p}: key 'code' must be unique, {s.code!r} is also in {seen[s.code]}"
            )
        seen[s.code] = p
    return subjects
