"""The engine stepped input by input, asserting its phase and actions after each."""

import pytest

from batak.board import messages as m
from batak.engine import events as ev
from batak.engine.machine import Phase, ResumePoint, SessionEngine, SessionPlan
from batak.engine.protocol import StopRule, load_protocol
from batak.engine.stopping import should_stop
from batak.errors import EngineError

P = load_protocol("short")


def engine(section="human", codes=(None,), **kw) -> SessionEngine:
    plan = SessionPlan(P, P.section(section), codes, 0.6, seed=1, subject="S01")
    return SessionEngine(plan, track_home=False, **kw)


def kinds(actions):
    return [type(a).__name__ for a in actions]


def board_msgs(actions):
    return [a.msg for a in actions if isinstance(a, ev.Board)]


def calibrate(e: SessionEngine):
    e.start()
    e.handle(ev.Operator("ack"))
    for i, name in enumerate(m.TARGETS):
        assert e.phase is Phase.CALIBRATE and e.cal_index == i
        out = e.handle(ev.Hit(name, "button", 1000 * (i + 1)))
        assert m.SetProximity(i, P.timing.proximity_mm) in board_msgs(out)
    return out


def test_instructions_are_shown_then_recorded_when_acknowledged():
    e = engine()
    out = e.start()
    [prompt] = [a for a in out if isinstance(a, ev.Prompt)]
    assert prompt.wait == "ack" and "Minimise torso" in prompt.text and "fist" in prompt.text
    assert e.phase is Phase.INSTRUCT
    out = e.handle(ev.Operator("ack"))
    assert [a.text for a in out if isinstance(a, ev.RecordInstruction)] == [
        *P.instructions["all"], *P.instructions["human"]]
    assert e.phase is Phase.CALIBRATE


def test_illegal_operator_input_raises_and_leaves_state_unchanged():
    e = engine()
    e.start()
    with pytest.raises(EngineError, match="'confirm' is not possible while instruct"):
        e.handle(ev.Operator("confirm", "A"))
    assert e.phase is Phase.INSTRUCT
    with pytest.raises(EngineError, match="'resume'"):
        e.handle(ev.Operator("resume"))
    assert e.phase is Phase.INSTRUCT


def test_calibration_records_positions_and_sets_proximity():
    e = engine()
    e.start()
    e.handle(ev.Operator("ack"))
    e.handle(ev.Effector((0.4, 0.2, 0.0), 1.0))
    out = e.handle(ev.Hit("TM", "button", 5))  # wrong target: not a calibration touch
    assert kinds(out) == ["RecordEvent"] and e.cal_index == 0
    out = e.handle(ev.Hit("TL", "proximity", 6))
    assert ev.RecordCalibration("TL", (0.4, 0.2, 0.0), 40) in out
    assert e.cal_index == 1


def test_seq_trial_times_and_wrong_targets():
    e = engine()
    out = calibrate(e)
    assert ev.StartPart(1, None) in out and ev.StartTest("Seq", 1) in out
    assert ev.StartTrial(1) in out and e.phase is Phase.SEQ
    assert m.SetLeds(1 << m.target_index("TL")) in board_msgs(out)
    t = 1_000_000
    records = []
    for i, name in enumerate(("TL", "TM", "TR", "BR", "BM", "BL")):
        if i == 2:
            out = e.handle(ev.Hit("BL", "button", t))  # out of order: an error, not a time
            assert [a.flag for a in out if isinstance(a, ev.RecordHit)] == ["wrong_target"]
        t += 300_000 + 1000 * i
        out = e.handle(ev.Hit(name, "button", t))
        records += [a for a in out if isinstance(a, ev.RecordHit)]
    assert [r.rt_us for r in records] == [None, 301_000, 302_000, 303_000, 304_000, 305_000]
    [end] = [a for a in out if isinstance(a, ev.EndTrial)]
    assert end.complete and end.mean_ms == pytest.approx(303.0)
    assert e.phase is Phase.REST


def rxn_engine():
    e = engine(resume={(1, "Seq"): ResumePoint(4, (300.0, 300.0, 300.0))})
    out = calibrate(e)
    assert ev.StartTest("RxnS", 2) in out and e.phase is Phase.SCHEDULED
    return e, out


def test_reaction_trial_anticipation_is_flagged_and_repeated():
    e, out = rxn_engine()
    [sched] = [x for x in board_msgs(out) if isinstance(x, m.ScheduleOnset)]
    assert sched.target == m.target_index("TM") and 500_000 <= sched.time_us <= 1_000_000
    assert sched.mode == m.OnsetMode.AFTER_NOW
    out = e.handle(ev.Hit("TM", "button", 2_000_000))  # before the onset
    assert m.CancelOnset() in board_msgs(out)
    [stim] = [a for a in out if isinstance(a, ev.RecordStimulus)]
    assert stim.onset_board_us is None and stim.planned_delay_us == sched.time_us
    assert [a.flag for a in out if isinstance(a, ev.RecordHit)] == ["anticipation"]
    assert e.phase is Phase.SCHEDULED  # the stimulus is repeated
    e.handle(ev.Onset("TM", 3_000_000))
    assert e.phase is Phase.LIT
    out = e.handle(ev.Hit("TM", "button", 3_050_000))  # faster than the 100 ms floor
    assert [a.flag for a in out if isinstance(a, ev.RecordHit)] == ["anticipation"]
    e.handle(ev.Onset("TM", 4_000_000))
    out = e.handle(ev.Hit("TM", "proximity", 4_250_000))
    [hit] = [a for a in out if isinstance(a, ev.RecordHit)]
    assert hit.flag is None and hit.rt_us == 250_000 and hit.stimulus_index == 2
    assert e.trial.valid == 1


def test_miss_after_the_timeout_and_wrong_target():
    e, _ = rxn_engine()
    e.handle(ev.Tick(10.0))
    e.handle(ev.Onset("TM", 5_000_000))
    out = e.handle(ev.Tick(10.0 + P.timing.miss_timeout_s + 0.01))
    [miss] = [a for a in out if isinstance(a, ev.RecordHit)]
    assert miss.flag == "miss" and miss.board_us is None and e.phase is Phase.SCHEDULED
    e.handle(ev.Onset("TM", 9_000_000))
    out = e.handle(ev.Hit("BL", "button", 9_300_000))
    assert [a.flag for a in out if isinstance(a, ev.RecordHit)] == ["wrong_target"]
    assert e.trial.valid == 0


def test_onset_arriving_after_a_cancel_is_put_out():
    e, _ = rxn_engine()
    e.handle(ev.Hit("TM", "button", 1_000))
    e.phase = Phase.HOME  # as if waiting for the subject to come home
    out = e.handle(ev.Onset("TM", 2_000))
    assert m.SetLeds(0) in board_msgs(out) and kinds(out)[-1] == "RecordEvent"


def test_robot_part_waits_for_the_blinded_switch():
    e = engine("robot", ("B", "A", "C"))
    out = calibrate(e)
    [prompt] = [a for a in out if isinstance(a, ev.Prompt) and a.wait]
    assert prompt.wait == "confirm" and prompt.code == "B" and "mapping B" in prompt.text
    for name in ("joint", "task"):
        assert name not in prompt.text
    with pytest.raises(EngineError, match="asked for mapping 'B'"):
        e.handle(ev.Operator("confirm", "A"))
    assert e.phase is Phase.SWITCH
    out = e.handle(ev.Operator("confirm", "B"))
    assert out[0] == ev.SwitchMapping("B") and ev.RecordEvent("mapping_switch", {"code": "B"}) \
        in out


def test_estop_ends_the_trial_incomplete_and_resume_starts_a_new_one():
    e, _ = rxn_engine()
    out = e.handle(ev.Operator("estop"))
    assert out[0] == ev.RobotStop(True)  # the robot first
    assert ev.EndTrial(False, "estop", None) in out and m.SetLeds(0) in board_msgs(out)
    assert e.phase is Phase.PAUSED
    with pytest.raises(EngineError):
        e.handle(ev.Operator("pause"))
    out = e.handle(ev.Operator("resume"))
    assert out[0] == ev.RobotStop(False)  # released only by the operator's resume
    assert ev.StartTrial(2) in out  # numbering continues


def test_board_reset_interrupts_the_trial():
    e, _ = rxn_engine()
    out = e.handle(ev.Fault("board_reset", None, None))
    assert ev.EndTrial(False, "board_reset", None) in out and e.phase is Phase.REST


def test_abort_finishes_the_session():
    e, _ = rxn_engine()
    out = e.handle(ev.Operator("abort"))
    assert out[-1] == ev.Finished("aborted") and e.done
    with pytest.raises(EngineError, match="finished"):
        e.handle(ev.Tick(1.0))


def test_stop_rules():
    fixed = StopRule("fixed", trials=3)
    assert not should_stop(fixed, [1, 2]) and should_stop(fixed, [1, 2, 3])
    stable = StopRule("stable", min_trials=12, max_trials=30, window=10, max_cv=0.1,
                      max_trend=0.1)
    learning = [600 - 20 * i for i in range(20)]  # still getting faster
    assert not should_stop(stable, learning)
    assert should_stop(stable, [500, 400] + [300 + (i % 3) for i in range(10)])
    assert not should_stop(stable, [300] * 11)  # below min_trials
    assert should_stop(stable, learning + [100] * 10)  # max_trials reached


def test_resume_after_an_estop_during_the_instructions_asks_for_them_again():
    """Before, the resume re-showed the instructions but stayed paused, where Enter is not
    taken: the session could only be aborted."""
    e = engine()
    e.start()
    e.handle(ev.Operator("estop"))
    out = e.handle(ev.Operator("resume"))
    assert out[0] == ev.RobotStop(False) and e.phase is Phase.INSTRUCT
    assert [a.wait for a in out if isinstance(a, ev.Prompt)] == ["ack"]
    e.handle(ev.Operator("ack"))
    assert e.phase is Phase.CALIBRATE


@pytest.mark.parametrize("where", ["instruct", "calibrate", "switch", "trial"])
def test_a_second_estop_while_paused_keeps_where_the_resume_goes_back_to(where):
    """The e-stop is a panic button, pressed twice as easily as once. Before, the second
    press set the resume point to 'rest': a resume in calibration began a trial of no test
    (AttributeError), in a mapping switch a trial without the switch."""
    e = engine("robot", ("B", "A", "C")) if where == "switch" else engine()
    if where == "trial":
        e, _ = rxn_engine()
    else:
        e.start()
    if where in ("calibrate", "switch"):
        e.handle(ev.Operator("ack"))
    if where == "switch":
        for i, name in enumerate(m.TARGETS):
            e.handle(ev.Hit(name, "button", 1000 * (i + 1)))
    before = e.phase
    e.handle(ev.Operator("estop"))
    e.handle(ev.Operator("estop"))
    assert e.phase is Phase.PAUSED
    out = e.handle(ev.Operator("resume"))
    if where == "trial":
        assert ev.StartTrial(2) in out and e.phase is Phase.SCHEDULED
    else:
        assert e.phase is before and [a for a in out if isinstance(a, ev.Prompt)]
