"""A live session as an operator runs it, in a real terminal: resumed, signalled, aborted.

Each test drives ``batak run --board virtual --realtime`` (and ``resume``) on a pty on
the wall clock: it reads the console's board to see which target is lit and presses
keys 1-6 the way an operator rehearsing would.
"""

import os
import re
import signal
import subprocess
import sys

import pytest

from batak.store import open_store
from tests.cli.terminal import SEQ_KEYS, calibrate, session, study, to_first_trial
from tests.cli.test_commands import ok

NAMES = ("TL", "TM", "TR", "BL", "BM", "BR")


def strike_seq(term) -> None:
    """One Seq trial: press each target when the console shows it lit."""
    for key in SEQ_KEYS:
        i = int(key) - 1
        term.frame(f"{key} {NAMES[i]} LIT")
        term.type(key)


def test_a_resumed_section_times_its_first_trial_like_any_other(tmp_path):
    db = study(tmp_path)
    with session(db) as term:
        to_first_trial(term)
        strike_seq(term)  # trial 1 complete
        term.frame("Seq  trial 2 of 3")
        term.signal(signal.SIGKILL)
        assert term.proc.wait(timeout=20) == -signal.SIGKILL
    with session(db, "resume") as term:
        # trial 2 was cut by the kill; the counts go on from what is committed
        screen = term.frame("Seq  trial 2 of 3  (no. 3)")
        assert "1 of 7 complete trials" in screen
        strike_seq(term)
        term.frame("Seq  trial 3 of 3  (no. 4)")
        term.type("a")
        term.frame("abort?")
        term.type("y")
        code, _ = term.finish()
        assert code != 0
    store = open_store(db)
    trials = store.trials()
    third = trials[trials["trial_number"] == 3].iloc[0]
    assert bool(third["complete"]), third["reason"]  # not a timeout at the first tick
    hits = store.hits()
    mine = hits[hits["trial_number"] == 3]
    assert list(mine["target"]) == ["TL", "TM", "TR", "BR", "BM", "BL"]
    assert mine["flag"].isna().all() and mine["rt_us"].notna().sum() == 5
    assert not (hits["flag"] == "miss").any()
    strays = store.events()
    assert not (strays["kind"] == "stray_hit").any()


def test_no_terminal_is_refused_at_once_and_writes_nothing(tmp_path):
    db = study(tmp_path)
    proc = subprocess.run([sys.executable, "-m", "batak", "run", "--subject", "S01",
                           "--section", "human", "--board", "virtual", "--realtime",
                           "--db", db], stdin=subprocess.DEVNULL, capture_output=True,
                          text=True, timeout=30, check=False)
    assert proc.returncode == 2
    [line] = proc.stderr.strip().splitlines()
    assert "standard input is not a terminal" in line and "batak demo" in line
    assert open_store(db).sessions() == []


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_a_signal_ends_the_session_resumable(tmp_path, sig):
    db = study(tmp_path)
    with session(db) as term:
        to_first_trial(term)
        term.type("1")
        term.frame("2 TM LIT")
        term.signal(sig)
        code, out = term.finish()
    assert code == 128 + sig
    lines = [x for x in out.splitlines() if x.startswith("error:")]
    assert len(lines) == 1 and signal.Signals(sig).name in lines[0]
    assert "batak resume --subject S01 --section human" in lines[0]
    store = open_store(db)
    [s] = store.sessions("S01")
    assert s.status is None  # open: resumable
    [trial] = store.trials().itertuples()
    assert not trial.complete and trial.reason == "interrupted"
    with session(db, "resume") as term:
        term.frame("Seq  trial 1 of 3  (no. 2)")
        term.type("ay")
        assert term.finish()[0] != 0


def test_abort_asks_and_an_aborted_session_says_what_to_do(tmp_path):
    db = study(tmp_path)
    with session(db) as term:
        to_first_trial(term)
        term.type("a")
        assert "Abort the session?" in term.frame("abort?")
        term.type("n")  # no: the trial goes on, TL still lit
        term.type("1")
        term.frame("2 TM LIT")
        term.type("\x03")  # Ctrl-C: pauses and asks
        screen = term.frame("abort?")
        term.frame("Paused.")
        term.type("x")  # no again: resumed, a new trial
        term.frame("1 TL LIT")
        term.type("a")  # 'a' asks without pausing; Ctrl-C while asked confirms
        term.frame("abort?")
        term.type("\x03")
        code, out = term.finish()
    assert "Abort the session?" in screen
    assert code == 1 and "aborted by the operator at part 1 Seq trial 2" in out
    store = open_store(db)
    [s] = store.sessions("S01")
    assert s.status == "aborted"
    trials = store.trials()
    assert list(trials["reason"]) == ["paused", "aborted"]
    status = " ".join(ok("status", "--db", db).split())
    assert "aborted at part 1 Seq trial 2" in status and "from trial 1" in status
    proc = subprocess.run([sys.executable, "-m", "batak", "resume", "--subject", "S01",
                           "--section", "human", "--board", "virtual", "--realtime",
                           "--db", db], stdin=subprocess.DEVNULL, capture_output=True,
                          text=True, timeout=30, check=False)
    [line] = proc.stderr.strip().splitlines()
    assert proc.returncode == 6 and "was aborted at part 1 Seq trial 2" in line
    assert "'batak run --subject S01 --section human' starts a new session" in line


def test_the_board_shows_a_miss_as_it_happens(tmp_path):
    db = study(tmp_path)
    with session(db) as term:
        screen = to_first_trial(term)
        assert "1 TL LIT" in screen and "2 TM armed" in screen
        screen = term.frame("MISS TL")  # nobody pressed within the protocol's 3 s
        assert "trial 1 ended incomplete (timeout)" in screen
        term.type("ay")
        term.finish()


def test_safety_interventions_are_real_ones_by_kind(tmp_path):
    db = study(tmp_path)
    with session(db, section="robot", teleop="sim") as term:
        calibrate(term)
        term.wait_for("then confirm")
        # the robot is held until the mapping is chosen: that hold is shown as such, and
        # neither it nor its release counts as an intervention
        held = term.frame("teleop ")
        assert "E-STOP held" in held
        term.type("c")
        screen = term.frame("Seq  trial 1 of")
        term.type("ay")
        term.finish()
    for text in (held, screen):
        row = re.search(r"safety interventions (\d+) \((.*?)\)", text)
        kinds = dict(re.findall(r"([a-z_]+) (\d+)", row.group(2)))
        assert sum(map(int, kinds.values())) == int(row.group(1))
        assert not {"estop", "estop_reset"} & set(kinds)
    events = open_store(db).events()
    safety = events[events["kind"] == "safety"]
    assert len(safety)  # every safety event is still in the study log


def test_closing_the_terminal_leaves_the_session_resumable(tmp_path):
    db = study(tmp_path)
    term = session(db)
    to_first_trial(term)
    term.type("1")
    term.frame("2 TM LIT")
    os.close(term.master)  # the terminal window goes: SIGHUP, and nothing to print on
    assert term.proc.wait(timeout=30) == 128 + signal.SIGHUP
    store = open_store(db)
    assert store.sessions("S01")[0].status is None
    [trial] = store.trials().itertuples()
    assert not trial.complete and trial.reason == "interrupted"
