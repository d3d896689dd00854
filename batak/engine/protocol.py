"""Study protocols as TOML data, validated on load into frozen dataclasses.

The file's schema is ``PROTOCOL`` (read by ``batak.tomlread``): every error is one
line naming the file, the key and what was allowed, so an experimenter can fix a
protocol without reading code. See ``protocols/wang2021.toml`` for the
annotated reference protocol.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from batak import tomlread as tl
from batak.board.messages import TARGETS
from batak.builtin import PROTOCOLS_DIR
from batak.errors import ConfigError, InvalidValue

TESTS = ("Seq", "RxnS", "RxnM")
SECTIONS = ("human", "robot")
MAPPINGS = ("joint", "task", "task3d")
STOP_RULES = ("fixed", "stable")
PROJECT_PROTOCOLS = PROTOCOLS_DIR
"""The built-in protocols (``batak.protocols``, edited in the checkout's ``protocols/``)."""
REACH_NDL = 1.0
"""Layout coordinates are in arm lengths L from the shoulder: a target or the home the
striker cannot reach (further than one L from the shoulder) would never be hit."""


@dataclass(frozen=True, slots=True)
class StopRule:
    """How many trials a test runs: a fixed count, or until per-trial means are stable.

    ``stable``: after ``min_trials``, stop when the last ``window`` per-trial means
    have a coefficient of variation under ``max_cv`` and a least-squares trend whose
    change over the window is under ``max_trend`` of their mean; never past
    ``max_trials``.
    """

    rule: str
    trials: int = 0
    min_trials: int = 0
    max_trials: int = 0
    window: int = 10
    max_cv: float = 0.15
    max_trend: float = 0.10

    @property
    def limit(self) -> int:
        return self.trials if self.rule == "fixed" else self.max_trials


@dataclass(frozen=True, slots=True)
class TestSpec:
    name: str
    targets: tuple[str, ...]  # Seq: the order; RxnS: the one target; RxnM: the choices
    hits: int  # valid hits per trial (Seq: targets in the order, giving hits - 1 times)
    stop: StopRule


@dataclass(frozen=True, slots=True)
class SectionSpec:
    name: str
    tests: tuple[TestSpec, ...]


@dataclass(frozen=True, slots=True)
class Timing:
    delay_s: tuple[float, float]
    anticipation_ms: float
    miss_timeout_s: float
    home_radius_ndl: float
    inter_trial_s: float
    proximity_mm: int
    calibration_timeout_s: float


@dataclass(frozen=True, slots=True)
class Protocol:
    name: str
    description: str
    mappings: tuple[str, ...]
    sections: tuple[SectionSpec, ...]
    targets_ndl: dict[str, tuple[float, float, float]]
    home_ndl: tuple[float, float, float]
    timing: Timing
    log_rate_hz: float
    instructions: dict[str, tuple[str, ...]]
    questions: tuple[tuple[str, str], ...]
    text: str
    sha256: str
    source: str

    def section(self, name: str) -> SectionSpec:
        for s in self.sections:
            if s.name == name:
                return s
        raise ConfigError(f"{self.source}: protocol has no section {name!r} "
                          f"(has {', '.join(s.name for s in self.sections)})")


@dataclass(frozen=True)
class Point(tl.Field):
    """A place [x, y, z] in arm lengths from the shoulder, within the striker's reach."""

    def kind(self) -> str:
        return (f"three numbers [x, y, z] within {REACH_NDL} arm lengths of the shoulder "
                f"(|[x, y, z]| <= {REACH_NDL})")

    def check(self, value: Any) -> Any:
        if (not isinstance(value, list) or len(value) != 3
                or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
                or not math.hypot(*value) <= REACH_NDL):  # NaN fails too
            raise self._wrong(value)
        return tuple(float(v) for v in value)


def _distinct_targets(v: dict) -> None:
    for i, t in enumerate(TARGETS):
        for other in TARGETS[:i]:
            if v[t] == v[other]:
                raise InvalidValue(f"is {list(v[t])}, the same place as {other}", t)


def _delay_ordered(v: dict) -> None:
    low, high = v["delay_s"]
    if low > high:
        raise InvalidValue(tl.expected("[low, high] with low <= high", [low, high]), "delay_s")


def _stable_window(v: dict) -> None:
    if v["min_trials"] < v["window"]:
        raise InvalidValue(f"must be at least window ({v['window']}), got {v['min_trials']}",
                         "min_trials")
    if v["max_trials"] < v["min_trials"]:
        raise InvalidValue(f"must be at least min_trials ({v['min_trials']}), got "
                         f"{v['max_trials']}", "max_trials")


def _stops_for_listed_tests(v: dict) -> None:
    for name in TESTS:
        if v["stop"][name] is not None and name not in v["tests"]:
            raise InvalidValue(f"not a known key; allowed: {', '.join(v['tests'])} (the tests "
                             f"listed)", ("stop", name))
    for name in v["tests"]:
        if v["stop"][name] is None:
            raise InvalidValue(f"missing; expected {STOP.describe()}", ("stop", name))


TRIALS = tl.Number(1, 10_000, integer=True)
STOP = tl.Tagged(tag="rule", tables={
    "fixed": tl.Table({"rule": tl.OneOf(("fixed",)), "trials": TRIALS}, into=StopRule),
    "stable": tl.Table({
        "rule": tl.OneOf(("stable",)),
        "window": tl.Number(2, 100, integer=True, default=10),
        "min_trials": TRIALS,
        "max_trials": TRIALS,
        "max_cv": tl.Number(0.0, 10.0, default=0.15),
        "max_trend": tl.Number(0.0, 10.0, default=0.10),
    }, into=StopRule, checks=(_stable_window,)),
})
TARGET_NAMES = tl.List(tl.OneOf(TARGETS), min_len=2)
HITS = tl.Number(1, 1000, integer=True)
SECTION = tl.Table({
    "tests": tl.List(tl.OneOf(TESTS), min_len=1, unique=True),
    "stop": tl.Table({name: replace(STOP, default=None) for name in TESTS}),
}, checks=(_stops_for_listed_tests,), hint=f"a study runs both sections ({', '.join(SECTIONS)})")
LINES = tl.List(tl.Text(), default=())
PROTOCOL = tl.Table({
    "study": tl.Table({
        "name": tl.Text(),
        "description": tl.Text(blank=True, default=""),
        "mappings": tl.List(tl.OneOf(MAPPINGS), min_len=1, unique=True),
    }),
    "layout": tl.Table({t: Point() for t in (*TARGETS, "home")}, checks=(_distinct_targets,)),
    "timing": tl.Table({
        "delay_s": tl.List(tl.Number(0, 60, "s"), 2),
        "anticipation_ms": tl.Number(0.0, 1000.0, "ms", default=100.0),
        "miss_timeout_s": tl.Number(0.1, 600.0, "s", default=3.0),
        "home_radius_ndl": tl.Number(0.0, 2.0, "arm lengths", default=0.1),
        "inter_trial_s": tl.Number(0.0, 600.0, "s", default=2.0),
        "proximity_mm": tl.Number(1, 1000, "mm", integer=True, default=40),
        "calibration_timeout_s": tl.Number(1.0, 3600.0, "s", default=60.0),
    }, into=Timing, checks=(_delay_ordered,)),
    "logging": tl.Table({"rate_hz": tl.Number(1.0, 1000.0, "Hz")}),
    "tests": tl.Table({
        "Seq": tl.Table({"order": TARGET_NAMES}, default=None),
        "RxnS": tl.Table({"target": tl.OneOf(TARGETS), "hits": HITS}, default=None),
        "RxnM": tl.Table({"targets": TARGET_NAMES, "hits": HITS}, default=None),
    }),
    "sections": tl.Table({name: SECTION for name in SECTIONS}),
    "instructions": tl.Table({k: LINES for k in ("all", *SECTIONS)}),
    "questionnaire": tl.AnyKeys(tl.Text(), default={}),
})
"""The protocol file's schema: every key, its kind, range and unit."""


def _home_off_targets(v: dict) -> None:
    home, radius = v["layout"]["home"], v["timing"].home_radius_ndl
    for t in TARGETS:
        if math.dist(home, v["layout"][t]) <= radius:
            raise InvalidValue(f"is {list(home)}, on target {t} {list(v['layout'][t])} (within "
                             f"timing.home_radius_ndl = {radius})", ("layout", "home"))


def _test(name: str, spec: dict | None, stop: StopRule) -> TestSpec:
    if spec is None:
        raise InvalidValue(f"missing; expected {PROTOCOL.fields['tests'].fields[name].describe()}"
                         f" (sections list it)", ("tests", name))
    if name == "Seq":
        return TestSpec(name, spec["order"], len(spec["order"]), stop)
    if name == "RxnS":
        return TestSpec(name, (spec["target"],), spec["hits"], stop)
    return TestSpec(name, spec["targets"], spec["hits"], stop)


def parse_protocol(text: str, source: str = "<protocol>") -> Protocol:
    """Validate protocol TOML text; ``ConfigError`` names the file and key on any fault."""
    text = text.removeprefix("\ufeff")  # a byte-order mark is not part of the TOML
    v = tl.check(tl.parse(text, source), PROTOCOL, source)
    try:
        _home_off_targets(v)
        sections = tuple(SectionSpec(sec, tuple(
            _test(n, v["tests"][n], v["sections"][sec]["stop"][n])
            for n in v["sections"][sec]["tests"])) for sec in SECTIONS)
    except InvalidValue as exc:
        raise tl.fault(source, exc.key, str(exc)) from None
    study = v["study"]
    return Protocol(
        name=study["name"], description=study["description"], mappings=study["mappings"],
        sections=sections, targets_ndl={t: v["layout"][t] for t in TARGETS},
        home_ndl=v["layout"]["home"], timing=v["timing"], log_rate_hz=v["logging"]["rate_hz"],
        instructions=v["instructions"], questions=tuple(v["questionnaire"].items()),
        text=text, sha256=hashlib.sha256(text.encode()).hexdigest(), source=source)


def load_protocol(path: str | Path) -> Protocol:
    """Read and validate a protocol file (a path, or the name of a built-in protocol)."""
    p = Path(path)
    if not p.exists() and p.name == str(path) and p.name in known_protocols():
        p = PROJECT_PROTOCOLS / f"{p.name}.toml"
    try:
        text = tl.read(p, "protocol")
    except ConfigError as exc:
        if not isinstance(exc.__cause__, OSError):
            raise
        known = ", ".join(known_protocols()) or "none"
        raise ConfigError(f"{exc}; known protocols: {known} (built in at "
                          f"{PROJECT_PROTOCOLS})") from exc.__cause__
    return parse_protocol(text, str(p))


def known_protocols() -> tuple[str, ...]:
    """The built-in protocols ``load_protocol`` finds by name (the rig file is not one)."""
    return tuple(sorted(f.stem for f in PROJECT_PROTOCOLS.glob("*.toml")
                        if not f.name.startswith("rig")))
