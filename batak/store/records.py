"""Frozen records the read API returns to the engine and the resume command.

Bulk reads for exports (trials, hits, stimuli, events, samples) are DataFrames instead;
see ``queries.py``.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class StudyInfo:
    id: str
    name: str
    protocol_text: str
    protocol_sha256: str
    software_version: str
    seed: int
    created_at: str


@dataclass(frozen=True, slots=True)
class SubjectInfo:
    id: str
    code: str
    l1_m: float
    upper_arm_m: float
    forearm_m: float
    source_sha256: str | None
    created_at: str


@dataclass(frozen=True, slots=True)
class AllocationSlot:
    """One slot of the allocation list; ``subject_code`` is None until claimed."""

    slot: int
    mapping_order: tuple[str, ...]
    seed: int
    subject_code: str | None
    claimed_at: str | None


@dataclass(frozen=True, slots=True)
class Unblinding:
    id: str
    who: str
    at: str
    reason: str
    scope: str


@dataclass(frozen=True, slots=True)
class SessionInfo:
    id: str
    subject_code: str
    section: str
    operator: str
    started_at: str
    rig_config: str
    firmware_version: str | None
    board_id: str | None
    boot_count: int | None
    software_version: str
    protocol_sha256: str
    status: str | None  # None while the session has no session_end row
    ended_at: str | None


@dataclass(frozen=True, slots=True)
class TestProgress:
    """Where one test of one part stands.

    ``ended`` lists trial numbers with a trial_end row (complete or not), ``complete``
    those that ended complete; ``interrupted`` are trials started but never ended (a
    crash or kill); ``next_number`` is the number the next trial gets.
    """

    test_id: str
    name: str
    index: int
    ended: tuple[int, ...]
    complete: tuple[int, ...]
    interrupted: tuple[int, ...]
    interrupted_ids: tuple[str, ...]
    next_number: int


@dataclass(frozen=True, slots=True)
class PartProgress:
    part_id: str
    index: int
    mapping_code: str | None
    tests: tuple[TestProgress, ...]


@dataclass(frozen=True, slots=True)
class SessionProgress:
    """Where a session stands; ``resumes`` is what ``Store.resume_session`` expects."""

    session: SessionInfo
    parts: tuple[PartProgress, ...]
    resumes: int


class SealedMapping:
    """A mapping name the engine needs to switch the teleop loop, kept out of sight.

    Its repr and str show only the code, so a log line, an f-string or an error message
    cannot name the mapping by accident; ``unseal()`` is the one deliberate way out.
    """

    __slots__ = ("_code", "_name")

    def __init__(self, code: str, name: str) -> None:
        self._code = code
        self._name = name

    @property
    def code(self) -> str:
        return self._code

    def unseal(self) -> str:
        """The mapping name, for the teleop loop only: never show or log it."""
        return self._name

    def __repr__(self) -> str:
        return f"SealedMapping(code={self._code!r})"

    __str__ = __repr__

    def __eq__(self, other: object) -> bool:
        return isinstance(other, SealedMapping) and other._code == self._code

    def __hash__(self) -> int:
        return hash(self._code)
