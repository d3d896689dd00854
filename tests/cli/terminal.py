"""A batak command in a real pseudo-terminal, read and typed at as an operator would."""

from __future__ import annotations

import fcntl
import os
import select
import signal
import subprocess
import sys
import termios
import time

from tests.cli.test_commands import SUBJECTS, ok
from tests.cli.test_console_pty import ANSI, read_frame, read_until


def study(tmp_path, *subjects: str, db: str | None = None) -> str:
    """A new 'short' study with subjects from subjects/ (S01 by default)."""
    db = db or str(tmp_path / "study.sqlite")
    ok("init", "--protocol", "short", "--seed", "1", "--db", db)
    for code in subjects or ("S01",):
        ok("subject", "add", "--file", str(SUBJECTS / f"{code}.toml"), "--db", db)
    return db


def _controlling_tty() -> None:
    fcntl.ioctl(0, termios.TIOCSCTTY, 0)


class Terminal:
    """``python -m batak ARGS`` on a pty; ``seen`` is everything it printed so far."""

    def __init__(self, *args: str, env: dict | None = None) -> None:
        self.master, slave = os.openpty()
        env = dict(os.environ, COLUMNS="120", LINES="50", TERM="xterm", **(env or {}))
        # A session of its own with the pty as its controlling terminal, as in a terminal
        # window: Ctrl-C typed there is SIGINT, closing it is SIGHUP.
        self.proc = subprocess.Popen([sys.executable, "-m", "batak", *args], stdin=slave,
                                     stdout=slave, stderr=slave, env=env, close_fds=True,
                                     start_new_session=True,
                                     preexec_fn=_controlling_tty)  # noqa: PLW1509 (one ioctl)
        os.close(slave)
        self.seen = ""

    def wait_for(self, text: str, timeout: float = 30.0) -> str:
        self.seen += read_until(self.master, text, timeout)
        return self.seen

    def frame(self, text: str, timeout: float = 30.0) -> str:
        return read_frame(self.master, text, timeout)

    def type(self, keys: str) -> None:
        os.write(self.master, keys.encode())

    def signal(self, sig: int) -> None:
        os.kill(self.proc.pid, sig)

    def finish(self, timeout: float = 30.0) -> tuple[int, str]:
        """Exit code and everything printed (escape codes removed), reading as it goes
        (a full pty would stop the program's output, and the program)."""
        deadline = time.monotonic() + timeout
        rest = ""
        while True:
            ready = select.select([self.master], [], [], 0.1)[0]
            data = b""
            if ready:
                try:
                    data = os.read(self.master, 65536)
                except OSError:  # the program has gone and closed its side
                    data = b""
                rest += data.decode(errors="ignore")
            if not data and self.proc.poll() is not None:
                break
            if time.monotonic() > deadline:
                raise AssertionError(f"still running after {timeout} s: {rest[-400:]!r}")
        return self.proc.wait(), ANSI.sub("", self.seen + rest)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10)
        os.close(self.master)

    def __enter__(self) -> Terminal:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def session(db: str, command: str = "run", subject: str = "S01", section: str = "human",
            env: dict | None = None, teleop: str | None = None) -> Terminal:
    more = ("--teleop", teleop) if teleop else ()
    return Terminal(command, "--subject", subject, "--section", section, "--board", "virtual",
                    "--realtime", *more, "--db", db, env=env)


def calibrate(term: Terminal) -> None:
    """Instructions read, then the six calibration touches."""
    term.wait_for("Read to the subject")
    term.type("\r")
    for i, name in enumerate(("TL", "TM", "TR", "BL", "BM", "BR")):
        term.wait_for(f"centre of {name}")
        term.type(str(i + 1))


def to_first_trial(term: Terminal) -> str:
    """Instructions read, the six calibration touches, then the first Seq trial's frame."""
    calibrate(term)
    return term.frame("Seq  trial 1 of")


SEQ_KEYS = "123654"  # TL TM TR BR BM BL, as keys 1-6 (TL TM TR BL BM BR)


__all__ = ["SEQ_KEYS", "Terminal", "calibrate", "session", "signal", "study", "to_first_trial"]
