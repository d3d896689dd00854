"""The engine's public view (SessionEngine.state): it follows the engine input by input,
is a frozen copy nothing outside can change the engine through, and names mappings by
their codes only, never by the names behind them."""

import dataclasses

import pytest

from batak.board import messages as m
from batak.engine import events as ev
from batak.engine.machine import Phase, ResumePoint, SessionEngine, SessionPlan
from batak.engine.protocol import load_protocol
from batak.engine.runner import ScriptedOperator, SessionRunner
from batak.engine.study import open_or_resume
from tests.engine.rig import make_rig

P = load_protocol("short")


def engine(section="human", codes=(None,), **kw) -> SessionEngine:
    plan = SessionPlan(P, P.section(section), codes, 0.6, seed=1, subject="S01")
    return SessionEngine(plan, track_home=False, **kw)


def test_the_view_follows_the_engine_input_by_input():
    e = engine()
    e.start()
    s = e.state
    assert (s.phase, s.section, s.subject, s.part, s.parts, s.mapping_code) == (
        Phase.INSTRUCT, "human", "S01", 1, 1, None)
    assert s.accepts == {"ack", "estop", "abort"} and not s.calibrated
    assert s.calibrated_targets == () and s.trial is None and not s.done
    e.handle(ev.Operator("ack"))
    for i, name in enumerate(m.TARGETS[:2]):
        e.handle(ev.Hit(name, "button", 1000 * (i + 1)))
    assert e.state.phase is Phase.CALIBRATE and e.state.calibrated_targets == ("TL", "TM")
    for i, name in enumerate(m.TARGETS[2:]):
        e.handle(ev.Hit(name, "button", 5000 + 1000 * i))
    s = e.state
    assert s.calibrated and s.calibrated_targets == m.TARGETS
    assert (s.phase, s.test, s.test_number, s.trial, s.target, s.seq_pos) == (
        Phase.SEQ, "Seq", 1, 1, "TL", 0)
    assert s.targets == P.section("human").tests[0].targets
    e.handle(ev.Hit("TL", "button", 1_000_000))
    e.handle(ev.Hit("BL", "button", 1_200_000))  # a wrong target: recorded, not struck in order
    s = e.state
    assert (s.seq_pos, s.target, s.hits, s.valid) == (1, "TM", 2, 0)
    e.handle(ev.Operator("abort"))
    assert e.state.done and e.state.status == "aborted" and e.state.accepts == frozenset()


def test_complete_trials_count_on_from_the_resume():
    e = engine(resume={(1, "Seq"): ResumePoint(12, (300.0, 310.0))}, instructed=True,
               calibrated=True)
    e.start()
    assert e.state.complete == {(1, "Seq"): 2} and e.state.trial == 12
    for i, name in enumerate(P.section("human").tests[0].targets):
        e.handle(ev.Hit(name, "button", 1_000_000 + 300_000 * i))
    # the third trial is Seq's last: RxnS begins, with none yet
    assert e.state.complete == {(1, "Seq"): 3, (1, "RxnS"): 0} and e.state.test == "RxnS"


def test_the_view_is_a_frozen_copy():
    e = engine()
    e.start()
    held = e.state
    with pytest.raises(dataclasses.FrozenInstanceError):
        held.phase = Phase.DONE
    with pytest.raises(TypeError):
        held.complete[(1, "Seq")] = 5
    e.handle(ev.Operator("ack"))
    assert held.phase is Phase.INSTRUCT and e.state.phase is Phase.CALIBRATE
    assert e.state is e.state  # made once per input, not at every read


def test_the_view_names_mapping_codes_never_mappings(new_db):
    """Through a whole robot section on the virtual rig: after every action the view
    shows the part's code, and no mapping's name is anywhere in it."""
    store, clock, board, client, subject = make_rig(new_db("state"), seed=5)
    sid, e = open_or_resume(store, "S01", "robot", "tester", "virtual rig", 0.6,
                            track_home=False)
    views = []
    runner = SessionRunner(e, client, store, sid, ScriptedOperator(),
                           on_action=lambda _: views.append(e.state))
    assert runner.run() == "complete"
    [order] = [s.mapping_order for s in store.allocation() if s.subject_code == "S01"]
    assert {v.mapping_code for v in views} == set(order) and len(views) > 100
    for view in views:
        for name in P.mappings:
            assert f"'{name}'" not in repr(view)
