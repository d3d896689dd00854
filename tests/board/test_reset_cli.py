"""A board reset through the CLI: ``batak run`` in a real terminal on a real pty opened
by pyserial, against ``batak board virtual`` in its own process, which is reset twice
(``reset`` on its control channel): while the instructions wait for the operator, and
while a reaction stimulus is lit. The subject is the board's reflex (each lit target
pressed 250 ms after its onset). On SQLite and, when one is up, PostgreSQL."""

from __future__ import annotations

import json
import os
import queue
import select
import subprocess
import sys
import time

from batak.store import open_store
from tests.board.virtual_process import VirtualBoardProcess
from tests.cli.test_commands import SUBJECTS, ok
from tests.cli.test_console_pty import read_until

CALIBRATION_ONSETS = 6
SEQ_ONSETS = 3 * 6  # short.toml: 3 Seq trials of 6 targets


def _resets(db: str) -> int:
    events = open_store(db).table("event")
    return int((events["kind"] == "board_reset").sum()) if len(events) else 0


def _drain_until(master: int, cond, timeout: float = 30.0) -> str:
    """Read the console until ``cond()`` holds."""
    seen = ""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return seen
        if select.select([master], [], [], 0.05)[0]:
            seen += os.read(master, 65536).decode(errors="ignore")
    raise AssertionError(f"condition not met; the console last showed {seen[-400:]!r}")


def _drain_until_onset(vb: VirtualBoardProcess, master: int, timeout: float = 60.0) -> str:
    """Wait for the board's next onset line, reading the console meanwhile (a terminal
    nobody reads fills up and stops the console)."""
    seen = ""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if select.select([master], [], [], 0.05)[0]:
            seen += os.read(master, 65536).decode(errors="ignore")
        try:
            line = vb.lines.get_nowait()
        except queue.Empty:
            continue
        if line.split()[0] == "onset":
            return seen
    raise AssertionError(f"no onset; the console last showed {seen[-400:]!r}")


def test_run_survives_board_resets_in_instructions_and_a_lit_stimulus(new_db):
    db = new_db("reset")
    ok("init", "--protocol", "short", "--seed", "1", "--db", db)
    ok("subject", "add", "--file", str(SUBJECTS / "S01.toml"), "--db", db)
    vb = VirtualBoardProcess()
    master, slave = os.openpty()
    env = dict(os.environ, COLUMNS="110", LINES="40", TERM="xterm")
    proc = subprocess.Popen(
        [sys.executable, "-m", "batak", "run", "--subject", "S01", "--section", "human",
         "--board", vb.path, "--db", db],
        stdin=slave, stdout=slave, stderr=slave, env=env, close_fds=True)
    os.close(slave)
    try:
        vb.say("reflex 250000")
        vb.expect("ok")
        read_until(master, "Read to the subject", timeout=60)
        vb.say("reset")  # the board reboots while the operator reads the instructions
        vb.expect("reset")
        _drain_until(master, lambda: _resets(db) == 1)  # seen by the host while idle
        os.write(master, b"\r")
        screen = ""
        for _ in range(CALIBRATION_ONSETS + SEQ_ONSETS + 2):  # the second RxnS stimulus
            screen += _drain_until_onset(vb, master)
        vb.say("reset")
        vb.expect("reset")
        screen += read_until(master, "Data in", timeout=120)
        assert proc.wait(timeout=30) == 0, screen[-600:]
        assert ": complete." in screen
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)
        vb.close()
    store = open_store(db)
    [session] = store.sessions("S01")
    assert session.status == "complete"
    events = store.events(session.id)
    resets = [json.loads(d) for d in events[events["kind"] == "board_reset"]["detail"]]
    assert [r["boot_count"] for r in resets] == [2, 3]
    assert [r["phase"] for r in resets] == ["instruct", "lit"]
    trials = store.trials()
    broken = trials[~trials["complete"].astype(bool)]
    assert broken["reason"].tolist() == ["board_reset"] and broken["test"].tolist() == ["RxnS"]
    done = trials[trials["complete"].astype(bool)]
    assert done.groupby("test").size().to_dict() == {"Seq": 3, "RxnS": 2, "RxnM": 2}
    hits = store.hits(session_id=session.id)
    rxn = hits[hits["stimulus_id"].notna() & hits["rt_us"].notna() & hits["flag"].isna()]
    assert set(rxn["rt_us"].astype(int)) == {250_000}  # the board's reflex, exactly
    assert rxn["trial_id"].isin(done["trial_id"]).sum() == 16
