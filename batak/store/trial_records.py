"""Trial records: parts, tests, trials, stimuli, hits and corrections.

Each is one insert committed when the method returns (a hit before the next stimulus is
armed); a correction is a new row, never an update of the hit or trial it corrects.
"""

from __future__ import annotations

import sqlalchemy as sa

from batak.errors import StoreError
from batak.store import db
from batak.store import schema as S
from batak.store.transactions import Transactions, check_in, int_or_none


class TrialRecords(Transactions):
    """The Store's trial records (``add_part`` reads the session: ``SessionRecords``)."""

    def add_part(self, session_id: str, index: int, mapping_code: str | None = None) -> str:
        """A part of a session: a mapping code in the robot section, None in the human one."""
        section = self.session(session_id).section
        if (section == "human") != (mapping_code is None):
            raise StoreError(f"a {section} part takes "
                             f"{'no mapping code' if section == 'human' else 'a mapping code'}")
        return self._insert(S.part, f"add part {index}",
                            f"part {index} already exists in session {session_id}",
                            session_id=session_id, index=int(index), mapping_code=mapping_code,
                            started_at=db.utc_now())

    def add_test(self, part_id: str, name: str, index: int) -> str:
        check_in(name, S.TEST_NAMES, "test name")
        return self._insert(S.test, f"add test {name}",
                            f"test {name} (or index {index}) already exists in this part",
                            part_id=part_id, name=name, index=int(index),
                            started_at=db.utc_now())

    def next_trial_number(self, test_id: str) -> int:
        with self._read("read the trial numbers") as conn:
            top = conn.execute(sa.select(sa.func.max(S.trial.c.number))
                               .where(S.trial.c.test_id == test_id)).scalar()
        return (top or 0) + 1

    def start_trial(self, test_id: str, number: int, start_board_us: int | None = None) -> str:
        return self._insert(S.trial, f"start trial {number}",
                            f"trial {number} already exists in this test", test_id=test_id,
                            number=int(number), started_at=db.utc_now(),
                            start_board_us=int_or_none(start_board_us))

    def end_trial(self, trial_id: str, complete: bool, reason: str | None = None,
                  end_board_us: int | None = None) -> str:
        """The trial's end row, written once (complete, or incomplete with a reason)."""
        return self._insert(S.trial_end, "end the trial", f"trial {trial_id} has already ended",
                            trial_id=trial_id, complete=bool(complete), reason=reason,
                            ended_at=db.utc_now(), end_board_us=int_or_none(end_board_us))

    def add_stimulus(self, trial_id: str, index: int, target: str,
                     planned_delay_us: int | None = None,
                     onset_board_us: int | None = None) -> str:
        return self._insert(S.stimulus, f"add stimulus {index}",
                            f"stimulus {index} already exists in this trial", trial_id=trial_id,
                            index=int(index), target=target,
                            planned_delay_us=int_or_none(planned_delay_us),
                            onset_board_us=int_or_none(onset_board_us), at=db.utc_now())

    def add_hit(self, trial_id: str, index: int, target: str, source: str | None,
                board_us: int | None, rt_us: int | None = None, flag: str | None = None,
                stimulus_id: str | None = None) -> str:
        """Record a hit; it is committed (and on SQLite synced) when this returns.

        A miss is a row with ``flag='miss'`` and no source (``board_us`` may then be None).
        """
        if source is not None:
            check_in(source, S.HIT_SOURCES, "hit source")
        elif flag != "miss":
            raise StoreError("a hit needs a source ('button' or 'proximity') unless it is a miss")
        return self._insert(S.hit, f"add hit {index}",
                            f"hit {index} already exists in this trial", trial_id=trial_id,
                            stimulus_id=stimulus_id, index=int(index), target=target,
                            source=source, board_us=int_or_none(board_us),
                            rt_us=int_or_none(rt_us), flag=flag, at=db.utc_now())

    def add_correction(self, kind: str, reason: str, who: str, *, hit_id: str | None = None,
                       trial_id: str | None = None, value: str | None = None) -> str:
        """Exclude, reinstate or re-flag a hit or a trial, as a new row (never an update)."""
        check_in(kind, S.CORRECTION_KINDS, "correction kind")
        if (hit_id is None) == (trial_id is None):
            raise StoreError("a correction names exactly one of hit_id and trial_id")
        if not reason.strip() or not who.strip():
            raise StoreError("a correction needs who and a reason")
        return self._insert(S.correction, f"record the {kind}", hit_id=hit_id,
                            trial_id=trial_id, kind=kind, value=value, reason=reason, who=who,
                            at=db.utc_now())
