"""What one session runs, fixed before it starts: the section, its parts (mapping
codes), the geometry, and the seeded draws (each trial's generator, each test's target
plan), which come from the study seed and the test alone so that a resumed session
draws the same."""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np

from batak.engine.protocol import Protocol, SectionSpec, TestSpec


@dataclass(frozen=True, slots=True)
class SessionPlan:
    """What one session runs: a section, its parts (mapping codes), the geometry."""

    protocol: Protocol
    section: SectionSpec
    mapping_codes: tuple[str | None, ...]  # one per part; (None,) for the human section
    arm_length_m: float  # of whoever strikes: the subject (human) or the robot
    seed: int
    subject: str

    @property
    def targets_m(self) -> dict[str, np.ndarray]:
        return {k: np.array(v) * self.arm_length_m for k, v in self.protocol.targets_ndl.items()}

    @property
    def home_m(self) -> np.ndarray:
        return np.array(self.protocol.home_ndl) * self.arm_length_m

    @property
    def instructions(self) -> tuple[str, ...]:
        """The lines read to the subject: those for all sections, then this section's."""
        items = self.protocol.instructions
        return (*items.get("all", ()), *items.get(self.section.name, ()))

    def rng(self, part: int, key: str) -> np.random.Generator:
        """The generator of ``key`` in part ``part`` (1-based) of this subject's section."""
        key = f"{self.subject}/{self.section.name}/{part}/{key}"
        return np.random.default_rng([self.seed, zlib.crc32(key.encode())])

    def target_plan(self, part: int, spec: TestSpec, number: int) -> tuple[str, ...]:
        """The targets of trial ``number``'s valid hits: its stretch of one sequence per test
        made of shuffled blocks holding each target once (permuted blocks), so every target
        is tested equally often in a test whatever the errors, and a block runs across
        trials."""
        n = len(spec.targets)
        end = number * spec.hits
        rng = self.rng(part, f"{spec.name}/targets")
        order = np.concatenate([rng.permutation(n) for _ in range(-(-end // n))])
        return tuple(spec.targets[int(i)] for i in order[end - spec.hits:end])


@dataclass(frozen=True, slots=True)
class ResumePoint:
    """What a test already has in the database when a session resumes."""

    next_number: int
    means_ms: tuple[float, ...]  # per-trial means of its complete trials, in order
