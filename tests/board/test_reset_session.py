"""A board reset in the middle of a section, at every phase, on virtual time: the real
runner, client, store and the virtual board (its ``reset``: new boot count, clock from
zero, state lost, sequence restarting). The session must go on: the reset recorded, the
board greeted again and restored, a trial in progress ended incomplete, the protocol's
trial counts reached and every reaction time the board's own."""

from __future__ import annotations

import json

import numpy as np
import pytest

from batak.board import messages as m
from batak.engine import events as ev
from batak.engine.protocol import load_protocol
from batak.engine.runner import ScriptedOperator, SessionRunner
from batak.engine.study import open_or_resume
from tests.engine.rig import make_rig


def _when(phase: str):
    """A predicate on actions: the first moment of ``phase``."""
    seen = {"n": 0}

    def pred(a: ev.Action) -> bool:
        if phase == "instructions":
            return isinstance(a, ev.Prompt) and a.wait == "ack"
        if phase == "calibration":
            return isinstance(a, ev.Prompt) and "centre of BL" in a.text
        if phase == "lit":  # a reaction stimulus is on (the second RxnS stimulus)
            if isinstance(a, ev.RecordStimulus) and a.onset_board_us is not None:
                seen["n"] += 1
            return seen["n"] == 8  # Seq has none; 4 hits per RxnS trial
        if phase == "scheduled":  # an onset waits on the board
            if isinstance(a, ev.Board) and isinstance(a.msg, m.ScheduleOnset):
                seen["n"] += 1
            return seen["n"] == 3
        if phase == "seq":  # a Seq trial under way (its first target lit)
            if isinstance(a, ev.RecordHit):
                seen["n"] += 1
            return seen["n"] == 6 + 2  # after calibration, the second Seq hit
        if phase == "rest":  # between two trials
            if isinstance(a, ev.EndTrial):
                seen["n"] += 1
            return seen["n"] == 1
        raise ValueError(phase)

    return pred


PHASES = ("instructions", "calibration", "seq", "scheduled", "lit", "rest")


@pytest.mark.parametrize("phase", PHASES)
def test_a_reset_at_every_phase_ends_only_the_trial_in_progress(tmp_path, phase):
    store, clock, board, client, _ = make_rig(str(tmp_path / "s.sqlite"))
    truth: list[tuple[str, int, int]] = []  # (kind, target, board time) as the board stamped
    board.tracers.append(lambda msg, t: truth.append((type(msg).__name__, msg.target, t)))
    sid, engine = open_or_resume(store, "S01", "human", "tester", "virtual rig", 0.6,
                                 track_home=False)
    due = _when(phase)
    fired = []

    def on_action(a: ev.Action) -> None:
        if not fired and due(a):
            fired.append(clock.now())
            board.reset(clock.now() + 0.05)

    status = SessionRunner(engine, client, store, sid, ScriptedOperator(),
                           on_action=on_action).run()
    assert fired and status == "complete"
    assert board.core.boot_count == 2 and client.proto.resets == 1

    events = store.events(sid)
    [reset] = events[events["kind"] == "board_reset"].to_dict("records")
    detail = json.loads(reset["detail"])
    assert detail["boot_count"] == 2 and detail["detected_by"] in ("not_ready", "sequence")

    trials = store.trials()
    spec = load_protocol("short").section("human")
    complete = trials[trials["complete"].astype(bool)]
    assert complete.groupby("test").size().to_dict() == {t.name: t.stop.trials
                                                         for t in spec.tests}
    broken = trials[~trials["complete"].astype(bool)]
    if phase in ("seq", "scheduled", "lit"):
        assert detail["phase"] == {"seq": "seq", "scheduled": "scheduled", "lit": "lit"}[phase]
        assert broken["reason"].tolist() == ["board_reset"]
    else:
        assert broken.empty
    assert len(store.table("calibration")) == 6
    # The proximity distances were given back to the rebooted board.
    if phase not in ("instructions", "calibration"):
        assert [t.proximity_mm for t in board.core.targets] == [40] * 6

    # Every stored reaction time is the board's own onset-to-hit difference.
    hits = store.hits(session_id=sid)
    rxn = hits[hits["stimulus_id"].notna() & hits["rt_us"].notna()]
    onsets = [t for k, _, t in truth if k == "Onset"]
    presses = [t for k, _, t in truth if k == "Hit"]
    true_rts = {h - o for o in onsets for h in presses if 0 < h - o < 3_000_000}
    assert set(rxn["rt_us"].astype(int)) <= true_rts and len(rxn) >= 16
    # Board times stay in order across the reset (the new clock goes on after the old):
    # the hits frame is in session order (test, trial, hit).
    stamped = hits["board_us"].dropna().astype(float).to_numpy()
    assert np.all(np.diff(stamped) > 0)
