"""Study-level operations the CLI and the simulator share: create a study, plan a
session, start or resume it. Each is a few store calls around the pure engine."""

from __future__ import annotations

from batak.engine.counterbalance import allocate
from batak.engine.machine import SessionEngine, SessionPlan
from batak.engine.protocol import Protocol, parse_protocol
from batak.engine.runner import resume_state
from batak.errors import ConfigError, EngineError
from batak.store.store import Store


def create_study(store: Store, protocol: Protocol, seed: int, n_slots: int) -> None:
    """Record the study, its blinding key and its allocation list (once, all or nothing:
    the allocation is drawn before anything is written, and written in one transaction)."""
    check_seed(seed)
    key, orders = allocate(protocol.mappings, n_slots, seed)
    store.create_study_with_key(protocol.name, protocol.text, seed, key, orders)


def check_seed(seed: int) -> int:
    """The seed itself, or ConfigError: numpy's generators take no negative seed."""
    if seed < 0:
        raise ConfigError(f"--seed is {seed}; a seed must be 0 or more")
    return seed


def study_protocol(store: Store) -> tuple[Protocol, int]:
    """The protocol as recorded in the study (not as the file on disk may be now)."""
    info = store.study()
    if info is None:
        raise EngineError("this database has no study yet: run 'batak init' first")
    return parse_protocol(info.protocol_text, f"study {info.name!r}"), info.seed


def mapping_order(store: Store, subject: str) -> tuple[str, ...]:
    """The subject's mapping-code order, claiming the next allocation slot if needed."""
    for slot in store.allocation():
        if slot.subject_code == subject:
            return slot.mapping_order
    return store.claim_allocation(subject).mapping_order


def session_plan(store: Store, subject: str, section: str, arm_length_m: float) -> SessionPlan:
    protocol, seed = study_protocol(store)
    spec = protocol.section(section)
    codes = mapping_order(store, subject) if section == "robot" else (None,)
    return SessionPlan(protocol, spec, tuple(codes), arm_length_m, seed, subject)


def open_or_resume(store: Store, subject: str, section: str, operator: str, rig_config: str,
                   arm_length_m: float, *, resume: bool = False, firmware: str | None = None,
                   board_id: str | None = None, boot_count: int | None = None,
                   track_home: bool = True) -> tuple[str, SessionEngine]:
    """A new session (refused if one is open or the section is done), or the open one."""
    plan = session_plan(store, subject, section, arm_length_m)
    sessions = [s for s in store.sessions(subject) if s.section == section]
    open_ = [s for s in sessions if s.status is None]
    if resume:
        if not open_:
            raise EngineError(f"subject {subject} has no open {section} session to resume")
        sid = open_[-1].id
        # Claim the resume first: a second process resuming the same session is refused.
        store.resume_session(sid, store.session_progress(sid).resumes, operator, firmware,
                             board_id, boot_count)
        state, instructed, calibrated = resume_state(store, sid)
        return sid, SessionEngine(plan, track_home=track_home, instructed=instructed,
                                  calibrated=calibrated, resume=state)
    if open_:
        raise EngineError(f"subject {subject} has an open {section} session "
                          f"{open_[-1].id}: use 'batak resume'")
    if any(s.status == "complete" for s in sessions):
        raise EngineError(f"subject {subject} has already completed the {section} section")
    sid = store.start_session(subject, section, operator, rig_config, firmware, board_id,
                              boot_count)
    return sid, SessionEngine(plan, track_home=track_home)
