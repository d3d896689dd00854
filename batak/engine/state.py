"""The engine's state: the trial in progress, the engine's own and mutable; and the view
of it all that the console and the simulator read, a frozen copy, never a handle on the
engine, so nothing outside changes the engine but by an input. The view names mappings
by their codes only: the engine knows no more (codes are resolved at the edge, behind
the blinding)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from batak.engine.transitions import Phase


@dataclass(slots=True)
class RunningTrial:
    """The trial in progress, as the engine keeps it."""

    number: int
    stimulus: int = 0  # stimuli presented (or attempted) so far
    hit: int = 0  # hit rows so far
    valid: int = 0
    times_ms: list[float] = field(default_factory=list)
    target: str | None = None  # the current stimulus (reaction) or the next target (Seq)
    plan: tuple[str, ...] = ()  # reaction tests: the target of each valid hit, planned up front
    delay_us: int | None = None
    onset_us: int | None = None
    lit_at: float = 0.0
    last_hit_us: int | None = None
    seq_pos: int = 0
    rng: np.random.Generator | None = None


@dataclass(frozen=True, slots=True)
class EngineState:
    """Where the engine stands (``SessionEngine.state``)."""

    phase: Phase
    status: str | None  # 'complete' | 'aborted' once done
    accepts: frozenset[str]  # the operator decisions this phase takes
    subject: str
    section: str
    part: int  # 1-based, of ``parts``
    parts: int
    mapping_code: str | None  # the part's code; None in the human section
    test: str  # the current test's name
    test_number: int  # 1-based in the section
    targets: tuple[str, ...]  # the current test's targets (Seq: their order)
    trial: int | None  # the number of the trial in progress
    target: str | None  # its current stimulus (reaction) or the next target (Seq)
    seq_pos: int | None  # Seq: targets struck in order so far in this trial
    stimuli: int  # stimuli presented (or attempted) in this trial
    hits: int  # hits recorded in this trial (misses and flagged ones included)
    valid: int  # valid hits in this trial
    complete: Mapping[tuple[int, str], int]  # complete trials per (part, test), resumed too
    calibrated: bool  # the six targets are calibrated (now or in an earlier run)
    calibrated_targets: tuple[str, ...]

    @property
    def done(self) -> bool:
        return self.phase is Phase.DONE
