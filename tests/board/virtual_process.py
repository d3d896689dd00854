"""Start ``batak board virtual`` as its own process and talk to its control channel."""

from __future__ import annotations

import queue
import subprocess
import sys
import threading


class VirtualBoardProcess:
    """The virtual board in a subprocess behind a pty; ground truth from its stdout."""

    def __init__(self, *args: str) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "batak", "board", "virtual", *args],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            bufsize=1)
        self.lines: queue.Queue[str] = queue.Queue()
        first = self.proc.stdout.readline().split()
        if first[:1] != ["pty"]:
            raise RuntimeError(f"virtual board did not start: {first} {self.proc.stderr.read()}")
        self.path = first[1]
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self) -> None:
        for line in self.proc.stdout:
            self.lines.put(line.strip())

    def say(self, line: str) -> None:
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def expect(self, word: str, timeout: float = 10.0) -> list[str]:
        """The next stdout line starting with ``word``, split."""
        while True:
            line = self.lines.get(timeout=timeout)
            if line.split()[0] == word:
                return line.split()

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.say("quit")
                self.proc.wait(timeout=5)
            except (BrokenPipeError, subprocess.TimeoutExpired):
                self.proc.kill()
        self.proc.wait()
