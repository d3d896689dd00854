"""The engine's transition table walked: sessions run input by input and, at every state
on the way, every input is tried on a copy (and again one input on from each phase a try
reaches). Every phase is reached, every row is taken and ends in every phase it names,
an input without a row is refused with the state unchanged, and ENGINE.md shows the table
the code has."""

import copy
import dataclasses
from collections import defaultdict
from functools import cache
from pathlib import Path

import pytest

from batak.board import messages as m
from batak.engine import events as ev
from batak.engine import transitions as tr
from batak.engine.machine import ResumePoint, SessionEngine, SessionPlan
from batak.engine.protocol import load_protocol
from batak.engine.transitions import TABLE, Phase
from batak.errors import EngineError

P = load_protocol("short")
DONE = ResumePoint(3, (300.0,) * 2)  # a test with its two trials


def section(name: str, reverse: bool):
    """The section with two trials of two hits a test (short walks), its tests as the
    protocol has them or the other way round (Seq last: a reaction test's last hit then
    begins a Seq trial, a Seq trial's last hit the next part)."""
    tests = tuple(dataclasses.replace(
        t, targets=t.targets[:2] if t.name == "Seq" else t.targets, hits=2,
        stop=dataclasses.replace(t.stop, rule="fixed", trials=2)) for t in P.section(name).tests)
    return dataclasses.replace(P.section(name), tests=tests[::-1] if reverse else tests)


def configs():
    """(plan, engine arguments, steps to walk): fresh sessions of both sections, with and
    without the home check, walked to their end and tried at every step; and the first
    steps of sessions started instructed, calibrated or resumed (only walked: they decide
    where the start, the instructions, the calibration and the switch lead)."""
    resumes = {"none": {}, "first test": {(1, "Seq"): DONE, (1, "RxnM"): DONE},
               "first part": {(1, t.name): DONE for t in P.section("human").tests},
               "all": {(p, t.name): DONE for p in (1, 2) for t in P.section("human").tests}}
    for name, codes in (("human", (None,)), ("robot", ("A", "B"))):
        for reverse in (False, True):
            plan = SessionPlan(P, section(name, reverse), codes, 0.6, seed=2, subject="S01")
            for track_home in (False, True):
                yield plan, dict(track_home=track_home), None
                for done, resume in resumes.items():
                    for instructed, calibrated in ((False, False), (True, False), (False, True),
                                                   (True, True)):
                        if done != "none" or (instructed, calibrated) != (False, False):
                            yield plan, dict(track_home=track_home, instructed=instructed,
                                             calibrated=calibrated, resume=resume), 12


def expected(e: SessionEngine) -> str:
    if e.phase is Phase.CALIBRATE:
        return m.TARGETS[e.cal_index]
    return e.trial.target if e.trial is not None and e.trial.target else "TM"


def other(target: str) -> str:
    return "BL" if target != "BL" else "TR"


def tries(e: SessionEngine, board_us: int) -> list:
    """One input of every kind (the start, each operator decision, and world inputs that
    are due or not, on the right target or not)."""
    home = tuple(float(v) for v in e.plan.home_m)
    t = expected(e)
    lit = e.trial.onset_us if e.trial is not None and e.phase is Phase.LIT else None
    base = board_us if lit is None else lit
    return [tr.START, ev.Tick(e.now), ev.Tick(e.now + 100.0), ev.Effector(home, e.now),
            ev.Effector((0.0, 0.0, 0.0), e.now), ev.Onset(t, board_us),
            ev.Onset(other(t), board_us), ev.Hit(t, "button", base + 300_000),
            ev.Hit(t, "button", base + 50_000), ev.Hit(other(t), "button", base + 300_000),
            ev.Fault("watchdog", None, board_us), ev.Fault("rx_overflow", None, board_us),
            ev.BoardReset(2, "hello", 0), ev.Operator("ack"),
            ev.Operator("confirm", e.mapping_code), ev.Operator("pause"),
            ev.Operator("resume"), ev.Operator("estop"), ev.Operator("abort")]


def good(e: SessionEngine, board_us: int):
    """What a subject and an operator with no mishap do next."""
    p = e.phase
    if p is Phase.INSTRUCT:
        return ev.Operator("ack")
    if p is Phase.SWITCH:
        return ev.Operator("confirm", e.mapping_code)
    if p is Phase.REST:
        return ev.Tick(e.now + 2.0)
    if p is Phase.HOME:
        return ev.Effector(tuple(float(v) for v in e.plan.home_m), e.now + 0.01)
    if p is Phase.SCHEDULED:
        return ev.Onset(expected(e), board_us)
    if p is Phase.LIT:
        return ev.Hit(expected(e), "button", e.trial.onset_us + 300_000)
    if p is Phase.PAUSED:
        return ev.Operator("resume")
    return ev.Hit(expected(e), "button", board_us)  # calibration touch, Seq strike


def clone(e: SessionEngine) -> SessionEngine:
    return copy.deepcopy(e, {id(e.plan): e.plan, id(e.timing): e.timing})


def snapshot(e: SessionEngine):
    t = e.trial
    trial = None if t is None else [
        list(v) if isinstance(v, list) else v for v in (getattr(t, f.name)
                                                        for f in dataclasses.fields(t))]
    return dict(vars(e)), list(e.means), trial


def name_of(inp) -> str:
    return inp if inp == tr.START else tr.input_name(inp)


def apply(e: SessionEngine, inp, seen, refused) -> bool:
    """One input: a row's must be taken (and is recorded), any other refused unchanged."""
    before, name = e.phase, name_of(inp)
    if name not in TABLE[before]:
        state = snapshot(e)
        with pytest.raises(EngineError, match=f"'{name}' is not possible while {before.value}"):
            e.start() if inp == tr.START else e.handle(inp)
        assert snapshot(e) == state
        refused.add((before, name))
        return False
    e.start() if inp == tr.START else e.handle(inp)
    seen[(before, name)].add(e.phase)
    return True


@cache
def walk():
    seen: dict[tuple[Phase, str], set[Phase]] = defaultdict(set)
    refused: set[tuple[Phase, str]] = set()
    paused = set()  # where a pause was walked on from: (config, phase, part, test)
    for i, (plan, kw, steps) in enumerate(configs()):
        e = SessionEngine(plan, **kw)
        apply(e, tr.START, seen, refused)
        board_us = 1_000_000
        for _ in range(steps or 10_000):
            if e.done:
                break
            board_us += 1_000_000
            for inp in tries(e, board_us) if steps is None else ():
                x = clone(e)
                if apply(x, inp, seen, refused) and x.phase is Phase.PAUSED:
                    key = (i, e.phase, e.part_index, e.test_index)
                    if key not in paused:
                        paused.add(key)
                        for inp2 in tries(x, board_us + 500_000):
                            apply(clone(x), inp2, seen, refused)
            apply(e, good(e, board_us), seen, refused)
    return seen, refused


def test_every_phase_is_reached():
    seen, _ = walk()
    assert {p for to in seen.values() for p in to} | {Phase.INSTRUCT} == set(Phase)


def test_every_row_is_taken_and_ends_in_every_phase_it_names():
    seen, _ = walk()
    table = {(phase, name): step.to for phase, rows in TABLE.items()
             for name, step in rows.items()}
    assert seen.keys() == table.keys()
    assert {k: frozenset(v) for k, v in seen.items()} == table


def test_an_input_without_a_row_is_refused_and_changes_nothing():
    _, refused = walk()
    every = {(p, n) for p in Phase for n in (tr.START, *tr.WORLD, *tr.OPERATOR)}
    missing = {k for k in every if k[1] not in TABLE[k[0]]}
    assert refused == missing - {(Phase.DONE, n) for n in (tr.START, *tr.WORLD, *tr.OPERATOR)}


def test_the_finished_session_takes_nothing():
    e = SessionEngine(SessionPlan(P, P.section("human"), (None,), 0.6, seed=2, subject="S01"))
    e.start()
    e.handle(ev.Operator("abort"))
    for inp in tries(e, 1):
        with pytest.raises(EngineError, match="not possible while done"):
            e.start() if inp == tr.START else e.handle(inp)


def test_the_operator_keys_of_each_phase_come_from_the_table():
    assert tr.ACCEPTS[Phase.SWITCH] == {"confirm", "estop", "abort"}
    assert tr.ACCEPTS[Phase.LIT] == {"pause", "estop", "abort"}
    assert tr.ACCEPTS[Phase.DONE] == frozenset()


def test_engine_md_shows_the_table_of_the_code():
    doc = (Path(tr.__file__).parent / "ENGINE.md").read_text()
    start = doc.index("| phase | input |")
    end = doc.find("\n\n", start)
    assert doc[start:end if end >= 0 else None].strip() + "\n" == tr.markdown()
