"""An emulated rig: each bus of a rig file served by its kind's emulator in a process of its own.

``EmulatedBus`` starts ``python -m <emulator> --rig R --bus N`` (the actuators then live apart
from the host, as real ones do: a host killed with -9 leaves them on their own watchdog or
command timeout), reads where it serves from its first line (``pty <path>``, ``can
<interface>:<channel>``) and talks to its control channel. ``EmulatedRig`` does that for every
bus whose kind has an emulator (``EMULATORS``) and writes a copy of the rig file that points at
them, for ``--teleop robot=<that file>``: a serial bus's ``port`` names its pty (and its reply
timeout is 20 ms); a CAN bus is moved onto python-can's udp_multicast on loopback (one UDP port
each), a line between processes on any machine.
"""

from __future__ import annotations

import queue
import re
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from batak.errors import TeleopError

UDP_GROUP = "239.74.163.2"  # python-can's udp_multicast default IPv4 group


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _can_keys(n: int) -> dict:
    return {"interface": "udp_multicast", "channel": UDP_GROUP, "udp_port": _free_udp_port()}


EMULATORS = {
    # an emulator is a process on a shared machine, not a servo's MCU: replies can be ms late
    "dynamixel": ("batak.teleop.actuators.xm540_emulator", "pty",
                  lambda n: {"reply_timeout_ms": 20}),
    "cheetah": ("batak.teleop.actuators.cheetah_emulator", "can", _can_keys),
}
"""Bus kind -> (module whose ``main`` serves that bus of a rig file, the first word of the line
that says where, the rig keys the emulated copy needs before the emulator starts)."""


class EmulatedBus:
    """One emulator process: its pty ``path``, its control channel, its event lines."""

    def __init__(self, rig_path: str | Path, bus: int, kind: str = "dynamixel",
                 timeout: float = 20.0) -> None:
        module, self.word, _ = EMULATORS[kind]
        self.proc = subprocess.Popen(
            [sys.executable, "-m", module, "--rig", str(rig_path), "--bus", str(bus)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            bufsize=1, start_new_session=True)  # Ctrl-C is for the parent, which quits it
        self.lines: queue.Queue[str] = queue.Queue()
        self.events: list[str] = []  # "watchdog <id> <t>" lines, as they came
        threading.Thread(target=self._pump, daemon=True).start()
        try:  # Ctrl-C while it starts must not leave it running (it is in a session of its own)
            first = self._next(timeout, lambda ln: ln.startswith(self.word + " "))
        except BaseException:
            self.close()
            raise
        if first is None:
            err = self.proc.stderr.read() if self.proc.poll() is not None else ""
            self.close()
            raise TeleopError(f"emulator of bus {bus} did not start: {err.strip()[-300:]}")
        self.path = first.split()[1]  # a pty, or interface:channel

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
        kinds = {n: cfg.kind for n, cfg in enumerate(rig.buses, 1) if cfg.kind in EMULATORS}
        self.buses: dict[int, EmulatedBus] = {}
        self.path = Path(out_path)
        text = with_keys(Path(rig_path).read_text(),
                         {n: EMULATORS[k][2](n) for n, k in kinds.items()})
        self.path.write_text(text)  # what the emulators serve: CAN lines moved already
        try:
            for n, kind in kinds.items():
                self.buses[n] = EmulatedBus(self.path, n, kind)
            self.path.write_text(with_keys(text, {n: {"port": b.path} for n, b in
                                                  self.buses.items() if b.word == "pty"}))
            load_rig(self.path)  # the copy must say what the original says, lines aside
        except BaseException:  # Ctrl-C too: the emulators started so far are stopped
            self.close()
            raise

    def close(self) -> None:
        for b in self.buses.values():
            b.close()

    def __enter__(self) -> EmulatedRig:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def robot_link(robot: str, out_dir: str | Path | None = None):
    """A ``--teleop robot=`` (or ``bench teleop --robot``) value as (``LoopSpec.robot``,
    ``LoopSpec.rig_path``, the ``EmulatedRig`` started for it or None): ``sim`` and
    ``serial:URL`` as they are; ``RIG.toml`` that rig file's actuator buses; ``emulated:RIG.toml``
    the same served by emulators started here (the caller closes them after the loop; the copy
    of the rig goes in ``out_dir``, default a new temporary folder)."""
    if not robot.endswith(".toml"):
        return robot, None, None
    if not robot.startswith("emulated:"):
        return "rig", robot, None
    path = Path(robot.partition(":")[2])
    emulated = EmulatedRig(path, None if out_dir is None else Path(out_dir) / path.name)
    return "rig", str(emulated.path), emulated


_BUS = re.compile(r"^\s*\[\[\s*robot\.bus\s*\]\]", re.M)
_ACTUATOR = re.compile(r"^\s*\[\[\s*robot\.bus\.actuator\s*\]\]", re.M)


def with_keys(text: str, changes: dict[int, dict]) -> str:
    """The rig file ``text`` with keys of the n-th ``[[robot.bus]]`` table set (a key line
    replaced, or added before the bus's first actuator table): changes[n] = {key: value}."""
    starts = [m.start() for m in _BUS.finditer(text)] + [len(text)]
    out = [text[:starts[0]]]
    for n in range(1, len(starts)):
        seg = text[starts[n - 1]:starts[n]]
        cut = m.start() if (m := _ACTUATOR.search(seg)) else len(seg)
        head, tail = seg[:cut], seg[cut:]
        for key, value in changes.get(n, {}).items():
            lit = f'"{value}"' if isinstance(value, str) else str(value)
            pat = re.compile(rf'^(\s*{key}\s*=\s*)("[^"\n]*"|[^\s#]+)', re.M)
            head, k = pat.subn(lambda mm, v=lit: f"{mm.group(1)}{v}", head, count=1)
            if not k:
                head = head.rstrip("\n") + f"\n{key} = {lit}\n"
        out.append(head + tail)
    return "".join(out)
