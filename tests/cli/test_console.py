"""What the operator console puts on the screen, rendered without a terminal.

The console takes the engine's actions and prompts as they come in a session; these
tests feed it such actions and read the text it would draw.
"""

from rich.console import Console

from batak.board.client import BoardClient
from batak.cli.console import LiveConsole
from batak.engine import events as ev
from batak.engine.machine import SessionPlan
from batak.engine.protocol import load_protocol

P = load_protocol("short")


def console(section="human", codes=(None,)) -> LiveConsole:
    plan = SessionPlan(P, P.section(section), codes, 0.6, seed=1, subject="S01")
    client = BoardClient(lambda: None)  # never opened: no board, no handshake yet
    return LiveConsole(plan, client, console=Console(width=120), keyboard=False)


def screen(live: LiveConsole) -> str:
    out = Console(width=120, record=True, force_terminal=True)
    out.print(live.render())
    return out.export_text()


def test_every_key_is_shown_by_its_name():
    text = screen(console())
    for key in ("[Enter] instructions read", "[c] mapping switched", "[p] pause",
                "[r] resume", "[e] E-STOP", "[a] abort"):
        assert key in text


def test_text_from_files_is_shown_as_written_not_read_as_markup():
    live = console()
    live.prompt("Press [b]start[/b] then [/red] wait", "ack", None)
    assert "Press [b]start[/b] then [/red] wait" in screen(live)


def test_a_notice_ends_when_the_engine_moves_on_but_a_question_stays():
    live = console()
    live.prompt("Calibration: touch the centre of BR.", None, None)
    assert "centre of BR" in screen(live)
    live.observe(ev.StartPart(0, None))
    text = screen(live)
    assert "centre of BR" not in text and "mapping (human)" in text

    live.prompt("Switch the teleoperation to mapping K7, then confirm.", "confirm", "K7")
    live.observe(ev.StartTest("Seq", 0))
    live.observe(ev.StartTrial(1))
    text = screen(live)
    assert "mapping K7, then confirm" in text and "Seq  trial 1 of" in text


def test_counts_go_on_from_committed_trials_and_never_pass_the_protocol():
    from batak.engine.machine import ResumePoint, SessionEngine

    plan = SessionPlan(P, P.section("human"), (None,), 0.6, seed=1, subject="S01")
    # Seq has 2 of its 3 complete trials, after 9 that were cut short
    engine = SessionEngine(plan, resume={(1, "Seq"): ResumePoint(12, (300.0, 310.0))})
    live = LiveConsole(plan, BoardClient(lambda: None), console=Console(width=120),
                       keyboard=False, engine=engine)
    assert "2 of 7 complete trials" in screen(live)
    live.observe(ev.StartPart(1, None))
    live.observe(ev.StartTest("Seq", 1))
    live.observe(ev.StartTrial(12))
    assert "Seq  trial 3 of 3  (no. 12)" in screen(live)
    live.observe(ev.EndTrial(False, "timeout", None))
    live.observe(ev.StartTrial(13))
    assert "Seq  trial 3 of 3  (no. 13)" in screen(live)
    live.observe(ev.EndTrial(True, None, 305.0))
    assert "3 of 7 complete trials" in screen(live)


def test_safety_events_count_by_kind_and_the_estop_hold_is_not_one():
    live = console("robot", ("A", "B", "C"))
    live.health = lambda: {"rate_hz": 1000.0, "estopped": True}
    for kind in ("estop", "estop_reset", "accel_limit", "workspace_wall", "accel_limit"):
        live.observe(ev.RecordEvent("safety", {"kind": kind, "reason": "..."}))
    text = screen(live)
    assert "safety interventions 3 (accel_limit 2, workspace_wall 1)  E-STOP held" in text


def test_the_estop_key_stops_even_while_the_abort_question_is_asked():
    live = console()
    live._fd, keys = None, iter(["a", "e"])
    live._keys = lambda: next(keys)
    assert live.decisions() == []
    assert "abort?" in screen(live)
    assert live.decisions() == [ev.Operator("estop")]
    assert "abort?" not in screen(live)
