"""The live operator console in a real terminal: rehearsal on the virtual board.

``batak run --board virtual --realtime`` runs on the wall clock in a pseudo-terminal;
the test reads the screen and types like an operator: Enter for the instructions,
keys 1-6 to touch the targets at calibration, then 'a' and 'y' for a safe abort.
"""

import os
import re
import select
import subprocess
import sys
import time

from batak.store import open_store
from tests.cli.test_commands import SUBJECTS, ok


def read_until(fd, text: str, timeout: float = 20.0) -> str:
    seen = ""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if select.select([fd], [], [], 0.1)[0]:
            try:
                seen += os.read(fd, 65536).decode(errors="ignore")
            except OSError:
                break
            if text in seen:
                return seen
    raise AssertionError(f"{text!r} never appeared on the screen; last: {seen[-400:]!r}")


ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")
BOTTOM = re.compile(r"\n╰─+╯")  # the console's own bottom border, not the operator panel's


def read_frame(fd, text: str, timeout: float = 20.0) -> str:
    """The first whole frame of the console with ``text`` on it, escape codes removed.

    A frame can come in several reads (the more so on a busy machine), so reading stops
    at the frame's bottom border, not where ``text`` first shows."""
    seen = ""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        seen += read_until(fd, text if text not in seen else "╯",
                           max(deadline - time.monotonic(), 0.1))
        plain = ANSI.sub("", seen)
        at = plain.find(text)
        end = BOTTOM.search(plain, at) if at >= 0 else None
        if end is not None:
            return plain[plain.rfind("╭", 0, at):end.end()]
    raise AssertionError(f"no whole frame with {text!r}; last: {seen[-400:]!r}")


def test_rehearsal_console_calibrate_then_abort(tmp_path):
    db = str(tmp_path / "study.sqlite")
    ok("init", "--protocol", "short", "--seed", "1", "--db", db)
    ok("subject", "add", "--file", str(SUBJECTS / "S01.toml"), "--db", db)
    master, slave = os.openpty()
    env = dict(os.environ, COLUMNS="110", LINES="40", TERM="xterm")
    proc = subprocess.Popen(
        [sys.executable, "-m", "batak", "run", "--subject", "S01", "--section", "human",
         "--board", "virtual", "--realtime", "--db", db],
        stdin=slave, stdout=slave, stderr=slave, env=env, close_fds=True)
    os.close(slave)
    try:
        read_until(master, "Read to the subject")
        os.write(master, b"\r")
        for i, name in enumerate(("TL", "TM", "TR", "BL", "BM", "BR")):
            read_until(master, f"centre of {name}")
            os.write(master, str(i + 1).encode())
        screen = read_frame(master, "trial 1 of")
        assert "mapping (human)" in screen and "board" in screen and "fw 1." in screen
        assert "[c] mapping switched" in screen and "[a] abort" in screen
        assert "centre of BR" not in screen  # the calibration notice is over
        os.write(master, b"a")
        read_until(master, "Abort the session?")
        os.write(master, b"y")
        read_until(master, "aborted")
        assert proc.wait(timeout=20) == 1  # an aborted session is no success
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)
    store = open_store(db)
    [session] = store.sessions("S01")
    assert session.status == "aborted"
    assert len(store.table("calibration")) == 6
    assert len(store.table("instruction")) == 3
