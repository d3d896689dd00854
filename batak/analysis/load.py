"""The thin edge between the store and the analyses: one read of everything they need.

Mapping names enter here and nowhere else: ``StudyData.key`` is the code -> mapping key
only when the study has a recorded unblinding, otherwise None, so every table built from
a ``StudyData`` shows codes until the study is unblinded.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from batak.store.bulk import SampleColumns, read_store_samples
from batak.store.store import Store

HUMAN_MAPPING = "none"


@dataclass(frozen=True)
class StudyData:
    """Frames read from one database (see ``Store.hits/trials/stimuli``)."""

    hits: pd.DataFrame
    trials: pd.DataFrame
    stimuli: pd.DataFrame
    subjects: pd.DataFrame  # subject, l1_m, upper_arm_m, forearm_m, arm_length_m
    sessions: pd.DataFrame  # session_id, subject, section, started_at, status, operator
    codes: tuple[str, ...]
    key: dict[str, str] | None  # code -> mapping name, only after an unblinding
    source: str
    study_name: str | None
    clock_sync: pd.DataFrame = field(default_factory=pd.DataFrame)

    @property
    def blinded(self) -> bool:
        return self.key is None

    def label(self, section: str, code: str | None) -> str:
        """The mapping as exports show it: none (human), the code, or its name."""
        if section == "human" or code is None or (isinstance(code, float) and np.isnan(code)):
            return HUMAN_MAPPING
        return code if self.key is None else self.key.get(code, code)

    def labels(self) -> list[str]:
        """Robot mapping labels in code order (so colours survive unblinding)."""
        return [self.label("robot", c) for c in self.codes]


def load_study(store: Store) -> StudyData:
    """Read hits, trials, stimuli, subjects and sessions; reveal the key only if unblinded."""
    subjects = pd.DataFrame(
        [(s.code, s.l1_m, s.upper_arm_m, s.forearm_m, s.upper_arm_m + s.forearm_m)
         for s in store.subjects()],
        columns=["subject", "l1_m", "upper_arm_m", "forearm_m", "arm_length_m"])
    sessions = pd.DataFrame(
        [(s.id, s.subject_code, s.section, s.started_at, s.status, s.operator)
         for s in store.sessions()],
        columns=["session_id", "subject", "section", "started_at", "status", "operator"])
    # by subject and section, then as run: the same study reads the same whichever
    # subject's simulation or rig finished first
    sessions = sessions.sort_values(["subject", "section", "started_at", "session_id"],
                                    kind="stable").reset_index(drop=True)
    key = store.reveal_mapping_key() if store.unblindings() else None
    info = store.study()
    return StudyData(store.hits(), store.trials(), store.stimuli(), subjects, sessions,
                     store.mapping_codes(), key, store.where,
                     None if info is None else info.name, store.table("clock_sync"))


def load_samples(store: Store, data: StudyData,
                 windows: pd.DataFrame | None = None) -> SampleColumns:
    """The logged samples of the study's sessions, decoded in bulk (``store.bulk``).

    Session order then write order, values in their stored width. ``windows`` (session_id,
    t_from, t_to in host seconds) reads only the blocks overlapping them.
    """
    return read_store_samples(store, list(data.sessions["session_id"]), windows)
