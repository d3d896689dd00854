"""An emulated rig: each serial bus of a rig file served by its emulator in a process of its own.

``EmulatedBus`` starts ``python -m <emulator> --rig R --bus N`` (the servos then live apart from
the host, as real ones do: a host killed with -9 leaves them running on their own watchdog),
reads the pty path it prints and talks to its control channel. ``EmulatedRig`` does that for
every bus whose kind has a serial emulator (``EMULATORS``) and writes a copy of the rig file
whose ``port`` keys name the ptys, for ``--teleop robot=<that file>``. Buses of other kinds are
left as they are (a CAN kind's emulator lives on python-can's virtual bus, in the host's
process).
"""

from __future__ import annotations

import queue
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

from batak.errors import TeleopError

EMULATORS = {"dynamixel": "batak.teleop.actuators.xm540_emulator"}
"""Bus kind -> module whose ``main`` serves that bus of a rig file on a pty."""


class EmulatedBus:
    """One emulator process: its pty ``path``, its control channel, its event lines."""

    def __init__(self, rig_path: str | Path, bus: int, kind: str = "dynamixel",
                 timeout: float = 20.0) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", EMULATORS[kind], "--rig", str(rig_path), "--bus", str(bus)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            bufsize=1, start_new_session=True)  # Ctrl-C is for the parent, which quits it
        self.lines: queue.Queue[str] = queue.Queue()
        self.events: list[str] = []  # "watchdog <id> <t>" lines, as they came
        threading.Thread(target=self._pump, daemon=True).start()
        first = self._next(timeout, lambda ln: ln.startswith("pty "))
        if first is None:
            err = self.proc.stderr.read() if self.proc.poll() is not None else ""
            self.close()
            raise TeleopError(f"emulator of bus {bus} did not start: {err.strip()[-300:]}")
        self.path = first.split()[1]

    def _pump(self) -> None:
        for line in self.proc.stdout:
            line = line.rstrip("\n")
            if line.startswith("watchdog "):
                self.events.append(line)
            self.lines.put(line)

    def _next(self, timeout: float, want) -> str | None:
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            try:
                line = self.lines.get(timeout=left)
            except queue.Empty:
                return None
            if want(line):
                return line
        return None

    def control(self, line: str, timeout: float = 10.0) -> str:
        """Send one control command; its answer (``ok``, ``state ...``; ``error`` raises)."""
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        ans = self._next(timeout, lambda ln: ln == "ok" or ln.startswith(("state ", "error")))
        if ans is None or ans.startswith("error"):
            raise TeleopError(f"emulator: {line!r}: {ans or 'no answer'}")
        return ans

    def state(self, ident: int) -> dict[str, float]:
        words = self.control(f"state {ident}").split()[2:]
        return {k: float(v) for k, v in (w.split("=") for w in words)}

    def wait_event(self, prefix: str, timeout: float = 10.0) -> str | None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for e in self.events:
                if e.startswith(prefix):
                    return e
            time.sleep(0.01)
        return None

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.stdin.write("quit\n")
                self.proc.stdin.flush()
                self.proc.wait(5)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait(5)
        for f in (self.proc.stdin, self.proc.stdout, self.proc.stderr):
            try:
                f.close()
            except OSError:
                pass


class EmulatedRig:
    """Every serial bus of ``rig_path`` emulated; ``path`` is the rig file that points at them."""

    def __init__(self, rig_path: str | Path, out_path: str | Path | None = None) -> None:
        """``out_path``: where the copy goes (default: a new temporary folder)."""
        import tempfile

        from batak.teleop.rig import load_rig

        if out_path is None:
            out_path = Path(tempfile.mkdtemp(prefix="batak-rig-")) / Path(rig_path).name

        rig = load_rig(rig_path)
        self.buses: dict[int, EmulatedBus] = {}
        try:
            for n, cfg in enumerate(rig.buses, 1):
                if cfg.kind in EMULATORS:
                    self.buses[n] = EmulatedBus(rig_path, n, cfg.kind)
            text = Path(rig_path).read_text()
            self.path = Path(out_path)
            self.path.write_text(with_ports(text, {n: b.path for n, b in self.buses.items()}))
            load_rig(self.path)  # the copy must say what the original says, ports aside
        except Exception:
            self.close()
            raise

    def close(self) -> None:
        for b in self.buses.values():
            b.close()

    def __enter__(self) -> EmulatedRig:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


_BUS = re.compile(r"^\s*\[\[\s*robot\.bus\s*\]\]", re.M)
_PORT = re.compile(r'^(\s*port\s*=\s*)"[^"\n]*"', re.M)


def with_ports(text: str, ports: dict[int, str]) -> str:
    """The rig file ``text`` with the ``port`` of the n-th ``[[robot.bus]]`` set to ports[n]."""
    starts = [m.start() for m in _BUS.finditer(text)] + [len(text)]
    out = [text[:starts[0]]]
    for n in range(1, len(starts)):
        seg = text[starts[n - 1]:starts[n]]
        if n in ports:
            seg, k = _PORT.subn(lambda m, p=ports[n]: f'{m.group(1)}"{p}"', seg, count=1)
            if not k:
                raise TeleopError(f"[[robot.bus]] number {n} has no port line to point at "
                                  "its emulator")
        out.append(seg)
    return "".join(out)
