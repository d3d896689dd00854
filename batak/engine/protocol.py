"""Study protocols as TOML data, validated on load into frozen dataclasses.

Every error names the file, the key and what was allowed, so an experimenter can
fix a protocol without reading code. See ``protocols/wang2021.toml`` for the
annotated reference protocol.
"""

from __future__ import annotations

import hashlib
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from batak.board.messages import TARGETS
from batak.builtin import PROTOCOLS_DIR
from batak.errors import ConfigError
from batak.textfile import config_text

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


class _Reader:
    """Typed access to a TOML table with errors that name the file and the key."""

    def __init__(self, source: str, data: dict[str, Any], prefix: str = "") -> None:
        self.source, self.data, self.prefix = source, data, prefix

    def fail(self, key: str, why: str) -> ConfigError:
        return ConfigError(f"{self.source}: key '{self.prefix}{key}' {why}")

    def table(self, key: str, required: bool = True) -> _Reader:
        value = self.data.get(key, None if required else {})
        if not isinstance(value, dict):
            raise self.fail(key, "must be a table" if value is not None else "is missing")
        return _Reader(self.source, value, f"{self.prefix}{key}.")

    def get(self, key: str, kind, default: Any = ..., lo=None, hi=None, choices=None):
        if key not in self.data:
            if default is ...:
                raise self.fail(key, "is missing")
            return default
        value = self.data[key]
        ok = isinstance(value, kind) and not (kind in (int, float) and isinstance(value, bool))
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            value, ok = float(value), True
        if not ok:
            raise self.fail(key, f"must be {getattr(kind, '__name__', kind)}, got {value!r}")
        if kind is float and not math.isfinite(value):
            raise self.fail(key, f"must be a finite number, got {value!r}")
        if choices is not None and value not in choices:
            raise self.fail(key, f"is {value!r}; allowed: {', '.join(map(str, choices))}")
        # written so that NaN fails (every comparison with NaN is False)
        if not ((lo is None or lo <= value) and (hi is None or value <= hi)):
            raise self.fail(key, f"is {value!r}; allowed: {lo} to {hi}")
        return value

    def names(self, key: str, choices, default: Any = ..., min_len: int = 1) -> tuple[str, ...]:
        value = self.get(key, list, default)
        if value is default and default is not ...:
            return tuple(value)
        bad = [v for v in value if v not in choices]
        if bad or len(value) < min_len:
            raise self.fail(key, f"is {value!r}; allowed: at least {min_len} of "
                                 f"{', '.join(choices)}")
        return tuple(value)

    def point(self, key: str) -> tuple[float, float, float]:
        value = self.get(key, list)
        if len(value) != 3 or not all(isinstance(v, int | float) and not isinstance(v, bool)
                                      for v in value):
            raise self.fail(key, f"must be three numbers [x, y, z], got {value!r}")
        x, y, z = (float(v) for v in value)
        if not all(math.isfinite(v) for v in (x, y, z)):
            raise self.fail(key, f"must be three finite numbers, got {value!r}")
        if not (all(-REACH_NDL <= v <= REACH_NDL for v in (x, y, z))
                and math.hypot(x, y, z) <= REACH_NDL):
            raise self.fail(key, f"is {value!r}; allowed: within the reach of {REACH_NDL} arm "
                                 f"lengths of the shoulder (every coordinate in "
                                 f"[{-REACH_NDL}, {REACH_NDL}] and |[x, y, z]| <= {REACH_NDL})")
        return (x, y, z)

    def unknown(self, allowed) -> None:
        extra = sorted(set(self.data) - set(allowed))
        if extra:
            raise self.fail(extra[0], f"is not a known key; allowed: {', '.join(sorted(allowed))}")


def _stop(r: _Reader) -> StopRule:
    rule = r.get("rule", str, choices=STOP_RULES)
    if rule == "fixed":
        r.unknown({"rule", "trials"})
        return StopRule("fixed", trials=r.get("trials", int, lo=1, hi=10_000))
    r.unknown({"rule", "min_trials", "max_trials", "window", "max_cv", "max_trend"})
    window = r.get("window", int, 10, lo=2, hi=100)
    lo = r.get("min_trials", int, lo=window, hi=10_000)
    hi = r.get("max_trials", int, lo=lo, hi=10_000)
    return StopRule("stable", min_trials=lo, max_trials=hi, window=window,
                    max_cv=r.get("max_cv", float, 0.15, lo=0.0, hi=10.0),
                    max_trend=r.get("max_trend", float, 0.10, lo=0.0, hi=10.0))


def _test(name: str, tests: _Reader, stop: _Reader) -> TestSpec:
    t = tests.table(name)
    rule = _stop(stop.table(name))
    if name == "Seq":
        t.unknown({"order"})
        order = t.names("order", TARGETS, min_len=2)
        return TestSpec(name, order, len(order), rule)
    if name == "RxnS":
        t.unknown({"target", "hits"})
        target = t.get("target", str, choices=TARGETS)
        return TestSpec(name, (target,), t.get("hits", int, lo=1, hi=1000), rule)
    t.unknown({"targets", "hits"})
    return TestSpec(name, t.names("targets", TARGETS, min_len=2),
                    t.get("hits", int, lo=1, hi=1000), rule)


def parse_protocol(text: str, source: str = "<protocol>") -> Protocol:
    """Validate protocol TOML text; ``ConfigError`` names the file and key on any fault."""
    text = text.removeprefix("\ufeff")  # a byte-order mark is not part of the TOML
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML: {exc}") from exc
    r = _Reader(source, data)
    r.unknown({"study", "layout", "timing", "logging", "tests", "sections", "instructions",
               "questionnaire"})
    study = r.table("study")
    study.unknown({"name", "description", "mappings"})
    name = study.get("name", str)
    if not name.strip():
        raise study.fail("name", "must be a non-empty string")
    mappings = study.names("mappings", MAPPINGS)
    if len(set(mappings)) != len(mappings):
        raise study.fail("mappings", f"lists a mapping twice: {list(mappings)}")

    layout = r.table("layout")
    layout.unknown({*TARGETS, "home"})
    targets = {t: layout.point(t) for t in TARGETS}
    home = layout.point("home")
    for i, t in enumerate(TARGETS):
        for other in TARGETS[:i]:
            if targets[t] == targets[other]:
                raise layout.fail(t, f"is {list(targets[t])}, the same place as {other}")

    tm = r.table("timing")
    tm.unknown({"delay_s", "anticipation_ms", "miss_timeout_s", "home_radius_ndl",
                "inter_trial_s", "proximity_mm", "calibration_timeout_s"})
    delay = tm.get("delay_s", list)
    if len(delay) != 2 or not all(isinstance(d, int | float) and not isinstance(d, bool)
                                  for d in delay) \
            or not 0 <= delay[0] <= delay[1] <= 60:
        raise tm.fail("delay_s", f"must be [low, high] seconds with 0 <= low <= high <= 60, "
                                 f"got {delay!r}")
    timing = Timing(
        delay_s=(float(delay[0]), float(delay[1])),
        anticipation_ms=tm.get("anticipation_ms", float, 100.0, lo=0.0, hi=1000.0),
        miss_timeout_s=tm.get("miss_timeout_s", float, 3.0, lo=0.1, hi=600.0),
        home_radius_ndl=tm.get("home_radius_ndl", float, 0.1, lo=0.0, hi=2.0),
        inter_trial_s=tm.get("inter_trial_s", float, 2.0, lo=0.0, hi=600.0),
        proximity_mm=tm.get("proximity_mm", int, 40, lo=1, hi=1000),
        calibration_timeout_s=tm.get("calibration_timeout_s", float, 60.0, lo=1.0, hi=3600.0),
    )
    if delay[1] * 1e6 >= 2**31:
        raise tm.fail("delay_s", "is too long for the board")
    for t in TARGETS:
        if math.dist(home, targets[t]) <= timing.home_radius_ndl:
            raise layout.fail("home", f"is {list(home)}, on target {t} {list(targets[t])} "
                                      f"(within timing.home_radius_ndl = "
                                      f"{timing.home_radius_ndl})")

    logging = r.table("logging")
    logging.unknown({"rate_hz"})
    rate = logging.get("rate_hz", float, lo=1.0, hi=1000.0)

    tests = r.table("tests")
    tests.unknown(TESTS)
    secs = r.table("sections")
    secs.unknown(SECTIONS)
    sections = []
    for sec in SECTIONS:
        if sec not in secs.data:
            # every subject runs both: the human baseline, then the robot section per mapping
            raise secs.fail(sec, "is missing; a study runs both sections "
                                 f"({', '.join(SECTIONS)}), so both must be defined")
        s = secs.table(sec)
        s.unknown({"tests", "stop"})
        names = s.names("tests", TESTS)
        for n in names:
            if names.count(n) > 1:
                raise s.fail("tests", f"is {list(names)}: {n} listed twice")
        stop = s.table("stop")
        stop.unknown(names)
        sections.append(SectionSpec(sec, tuple(_test(n, tests, stop) for n in names)))

    ins = r.table("instructions")
    ins.unknown({"all", *SECTIONS})
    instructions = {k: tuple(ins.get(k, list, [])) for k in ("all", *SECTIONS)}
    for k, items in instructions.items():
        if not all(isinstance(i, str) and i.strip() for i in items):
            raise ins.fail(k, "must be a list of non-empty strings")
    q = r.table("questionnaire", required=False)
    questions = tuple((k, q.get(k, str)) for k in q.data)

    return Protocol(
        name=name, description=study.get("description", str, ""),
        mappings=mappings, sections=tuple(sections), targets_ndl=targets, home_ndl=home,
        timing=timing, log_rate_hz=rate, instructions=instructions, questions=questions,
        text=text, sha256=hashlib.sha256(text.encode()).hexdigest(), source=source)


def load_protocol(path: str | Path) -> Protocol:
    """Read and validate a protocol file (a path, or the name of a built-in protocol)."""
    p = Path(path)
    if not p.exists() and p.name == str(path) and p.name in known_protocols():
        p = PROJECT_PROTOCOLS / f"{p.name}.toml"
    try:
        data = p.read_bytes()
    except OSError as exc:
        known = ", ".join(known_protocols()) or "none"
        raise ConfigError(f"cannot read protocol file {str(p)!r}: {exc.strerror} "
                          f"(known protocols: {known}, built in at {PROJECT_PROTOCOLS})") from exc
    return parse_protocol(config_text(data, str(p)), str(p))


def known_protocols() -> tuple[str, ...]:
    """The built-in protocols ``load_protocol`` finds by name (the rig file is not one)."""
    return tuple(sorted(f.stem for f in PROJECT_PROTOCOLS.glob("*.toml")
                        if not f.name.startswith("rig")))
