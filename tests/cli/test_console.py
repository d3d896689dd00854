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
