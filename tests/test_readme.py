"""The README's study walkthrough, pasted line by line as a newcomer would, in an empty folder.

Every line runs as written, through the installed ``batak`` (a real process each). The two
``batak run`` lines are rehearsals at the keyboard: they run in a pseudo-terminal where this
test is the operator and the subject, reading the console as a person would (its prompts, and
which target the virtual board lights); the questionnaire's and the unblinding's prompts are
answered on standard input.
"""

from __future__ import annotations

import os
import re
import select
import shlex
import shutil
import subprocess
import time
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
TARGETS = ("TL", "TM", "TR", "BL", "BM", "BR")


def walkthrough() -> list[str]:
    """The commands of the first ``sh`` block under '## Running a study', comments dropped."""
    text = README.read_text()
    section = text[text.index("## Running a study"):]
    block = section[section.index("```sh\n") + 6:section.index("\n```", section.index("```sh"))]
    return [line.split("  #")[0].strip() for line in block.splitlines()
            if line.strip() and not line.lstrip().startswith("#")]


ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")
LIT = re.compile(r"\b[1-6] (TL|TM|TR|BL|BM|BR) LIT\b")
"""A lit target in the console's board view (key, name, state)."""


def _rehearse(argv: list[str], env: dict, cwd: Path, timeout: float = 900) -> None:
    """Operator and subject at the keyboard, reading the newest whole frame of the console:
    Enter when an instruction is to be read, keys 1-6 to touch each target at calibration
    and to press the lit one, c when asked to switch the mapping; until the session ends."""
    master, slave = os.openpty()
    proc = subprocess.Popen(argv, stdin=slave, stdout=slave, stderr=slave, cwd=cwd,
                            env={**env, "COLUMNS": "110", "LINES": "40", "TERM": "xterm"},
                            close_fds=True)
    os.close(slave)
    seen, answered, pressed = "", None, None
    deadline = time.monotonic() + timeout
    try:
        while proc.poll() is None:
            assert time.monotonic() < deadline, f"session still running; last: {seen[-800:]!r}"
            if not select.select([master], [], [], 0.05)[0]:
                continue
            try:
                seen = (seen + ANSI.sub("", os.read(master, 65536).decode(errors="ignore")))
            except OSError:
                break
            seen = seen[-20000:]
            end = seen.rfind("[a] abort")
            start = seen.rfind("batak session", 0, end)
            if start < 0 or end < 0:
                continue
            frame = seen[start:end]
            prompt = frame[frame.find("operator"):] if "operator" in frame else ""
            key = None
            if "Read to the subject" in prompt or "Switch the teleoperation" in prompt:
                if prompt != answered:
                    key, answered = ("c" if "Switch" in prompt else "\r"), prompt
            elif (m := re.search(r"centre of (TL|TM|TR|BL|BM|BR)", prompt)):
                if prompt != answered:
                    key, answered = str(TARGETS.index(m.group(1)) + 1), prompt
            elif "1 TL" in frame:  # the board view: press the lit target, once
                lit = m.group(1) if (m := LIT.search(frame)) else None
                if lit is None:
                    pressed = None
                elif lit != pressed:
                    key, pressed = str(TARGETS.index(lit) + 1), lit
            if key is not None:
                os.write(master, key.encode())
        assert proc.wait(timeout=60) == 0, seen[-800:]
        assert ": complete." in seen[-400:], seen[-400:]
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)


@pytest.mark.slow
def test_the_readme_walkthrough_runs_line_by_line(tmp_path):
    lines = walkthrough()
    assert any(" run " in f" {line} " and "--board virtual --realtime" in line for line in lines)
    batak = shutil.which("batak")
    assert batak, "the batak command is installed with the package"
    env = {k: v for k, v in os.environ.items() if k != "BATAK_DB"}
    for line in lines:
        argv = shlex.split(line)
        if argv[0] == "export":  # the shell's export: VAR=value
            name, value = argv[1].split("=", 1)
            env[name] = value
            continue
        assert argv[0] == "batak", line
        argv[0] = batak
        if argv[1] == "run":
            _rehearse(argv, env, tmp_path)
            continue
        proc = subprocess.run(argv, cwd=tmp_path, env=env, input="joint\nnothing\ny\n",
                              capture_output=True, text=True, timeout=300, check=False)
        assert proc.returncode == 0, (line, proc.stdout[-2000:], proc.stderr[-2000:])
    db = tmp_path / env["BATAK_DB"]
    assert db.is_file()
    assert (tmp_path / "data" / "hits.parquet").is_file()
    assert (tmp_path / "data" / "report").is_dir()
