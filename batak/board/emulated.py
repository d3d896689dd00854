"""The board firmware (``firmware/``) running in simavr, for tests and benchmarks.

``EmulatedBoard`` builds the AVR image and the simavr harness if needed, starts the
harness as a subprocess and exposes the pty its UART0 is bridged to (open it like a
real port) plus the harness control channel: inject switch edges at a cycle, read
the exact cycle of every LED edge. Cycles are CPU cycles at 16 MHz (16 per us).

``batak.board.firmware_bench`` measures with it, against the injected cycles, the error
of the onset-to-hit time computed from the board's own timestamps.

Stepped mode (``EmulatedBoard(step=True)``) holds the emulator until told to run:
``EmulatedClock`` is host time = the emulator's cycle count / 16 MHz (``sleep_until``
runs the emulator to that cycle), and ``EmulatedPort`` is a pyserial-like port on the
pty whose blocking reads run the emulator (like ``VirtualPort`` on a ``VirtualClock``),
so ``BoardClient`` and the engine run whole sessions on emulated time, deterministically.
``ScriptedPresser`` is a subject that presses each lit target a fixed number of cycles
after its LED-on edge.
"""

from __future__ import annotations

import math
import os
import queue
import select
import shutil
import subprocess
import threading
import time
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path

from batak.errors import BoardError

CPU_HZ = 16_000_000
CYCLES_PER_US = CPU_HZ // 1_000_000
FIRMWARE_DIR = Path(str(files("batak.firmware")))
"""The firmware's sources: the checkout's firmware/ (editable install) or the wheel's copy."""


def _build_dir() -> Path:
    """firmware/build beside the sources where it can be written (a checkout), else the
    user's cache: an installed package's folder may be read-only."""
    if os.access(FIRMWARE_DIR, os.W_OK):
        return FIRMWARE_DIR / "build"
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "batak" / "firmware"


BUILD_DIR = _build_dir()
ELF = BUILD_DIR / "batak_board.elf"
HARNESS = BUILD_DIR / "batak_harness"
SOURCES = ("button", "prox")


def missing_tools() -> list[str]:
    """What is missing to build and run the emulated firmware (empty when nothing)."""
    missing = [t for t in ("avr-gcc", "avr-objcopy", "make", "cc") if shutil.which(t) is None]
    if not Path("/usr/include/simavr/sim_avr.h").exists() and not (
            shutil.which("pkg-config") and subprocess.run(
                ["pkg-config", "--exists", "simavr"], capture_output=True, check=False
            ).returncode == 0):
        missing.append("libsimavr-dev")
    if not any(Path(p).exists()
               for p in ("/usr/lib/avr/include/avr/io.h", "/usr/avr/include/avr/io.h")):
        missing.append("avr-libc")
    return missing


def build() -> tuple[Path, Path]:
    """Build (make -C firmware all harness, into ``BUILD_DIR``) and return (elf, harness)."""
    missing = missing_tools()
    if missing:
        raise BoardError(
            "the emulated firmware needs avr-gcc and simavr; missing: " + ", ".join(missing)
            + " (apt-get install gcc-avr avr-libc simavr libsimavr-dev libelf-dev)")
    r = subprocess.run(["make", "-C", str(FIRMWARE_DIR), f"BUILD={BUILD_DIR}", "all", "harness"],
                       capture_output=True, text=True, check=False)
    if r.returncode != 0:
        raise BoardError(f"building the firmware failed:\n{r.stdout[-2000:]}{r.stderr[-2000:]}")
    return ELF, HARNESS


@dataclass(frozen=True, slots=True)
class Edge:
    target: int
    value: int  # LED: 1 on; input: 1 closed
    cycle: int
    source: str | None = None  # "button" / "prox" for inputs, None for LEDs


class EmulatedBoard:
    """The firmware in simavr behind a pty. Use as a context manager."""

    def __init__(self, free: bool = False, build_first: bool = True, step: bool = False) -> None:
        self.free = free
        self.step = step
        self.at_cycle = 0  # stepped mode: where the emulator is held
        self.bytes_out = 0  # stepped mode: bytes the harness has written to the pty
        self._at_count = 0
        self.host_bytes = 0  # stepped mode: bytes the host has written to the pty
        self.before_run: list = []  # stepped mode: called before the emulator runs on
        self._build = build_first
        self.proc: subprocess.Popen[str] | None = None
        self.port = ""
        self.led_edges: list[Edge] = []
        self.input_edges: list[Edge] = []
        self.resets: list[int] = []
        self._replies: queue.Queue[str] = queue.Queue()
        self._cond = threading.Condition()
        self._reader: threading.Thread | None = None

    # ------------------------------------------------------------ lifecycle
    def start(self) -> str:
        elf, harness = build() if self._build else (ELF, HARNESS)
        if not harness.exists() or not elf.exists():
            raise BoardError(
                f"no harness or image at {harness}, {elf}: run make -C firmware harness")
        mode = ["--step"] if self.step else ["--free"] if self.free else []
        args = [str(harness), *mode, str(elf)]
        self.proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.DEVNULL, text=True, bufsize=1)
        first = self.proc.stdout.readline().split() if self.proc.stdout else []
        if len(first) != 2 or first[0] != "pty":
            self.stop()
            raise BoardError(f"the harness did not report its pty (got {first!r})")
        self.port = first[1]
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        return self.port

    def stop(self) -> None:
        proc, self.proc = self.proc, None
        if proc is None:
            return
        try:
            if proc.stdin:
                proc.stdin.write("quit\n")
                proc.stdin.close()
            proc.wait(timeout=3)
        except (OSError, subprocess.TimeoutExpired):
            proc.kill()
            proc.wait(timeout=3)

    def __enter__(self) -> EmulatedBoard:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _read(self) -> None:
        assert self.proc and self.proc.stdout
        for line in self.proc.stdout:
            f = line.split()
            if not f:
                continue
            with self._cond:
                if f[0] == "led":
                    self.led_edges.append(Edge(int(f[1]), int(f[2]), int(f[3])))
                elif f[0] == "in":
                    self.input_edges.append(Edge(int(f[1]), int(f[3]), int(f[4]), f[2]))
                elif f[0] == "reset":
                    self.resets.append(int(f[1]))
                elif f[0] == "at":
                    self.at_cycle, self.bytes_out = int(f[1]), int(f[2])
                    self._at_count += 1
                else:
                    self._replies.put(line.strip())
                self._cond.notify_all()

    # -------------------------------------------------------------- control
    def _send(self, line: str) -> None:
        if not self.proc or not self.proc.stdin:
            raise BoardError("the emulated board is not running")
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def _ask(self, line: str, timeout: float = 5.0) -> str:
        self._send(line)
        try:
            return self._replies.get(timeout=timeout)
        except queue.Empty:
            raise BoardError(f"the harness did not answer {line!r}") from None

    @staticmethod
    def _when(at_cycle: int | None, delay_us: float | None, after_led_cycles: int | None) -> str:
        if after_led_cycles is not None:
            return f"led+{int(after_led_cycles)}"
        if delay_us is not None:
            return f"+{delay_us}"
        if at_cycle is not None:
            return str(int(at_cycle))
        return "+0"

    def press(self, target: int, source: str = "button", *, at_cycle: int | None = None,
              delay_us: float | None = None, after_led_cycles: int | None = None) -> None:
        """Close a switch at a cycle, after a delay, or a number of cycles after the
        target's next LED-on edge."""
        if source not in SOURCES:
            raise ValueError(f"source must be one of {SOURCES}, not {source!r}")
        self._send(f"press {target} {source} {self._when(at_cycle, delay_us, after_led_cycles)}")

    def release(self, target: int, source: str = "button", *, at_cycle: int | None = None,
                delay_us: float | None = None, after_led_cycles: int | None = None) -> None:
        if source not in SOURCES:
            raise ValueError(f"source must be one of {SOURCES}, not {source!r}")
        self._send(f"release {target} {source} {self._when(at_cycle, delay_us, after_led_cycles)}")

    def leds(self) -> int:
        return int(self._ask("leds?").split()[1])

    def cycle(self) -> int:
        return int(self._ask("cycle?").split()[1])

    def reset(self) -> None:
        """An external reset (RAM lost, EEPROM and so the boot counter kept)."""
        n = len(self.resets)
        self._send("reset")
        self.wait_for(lambda: len(self.resets) > n)

    def wait_for(self, cond, timeout: float = 10.0):
        """Wait until ``cond()`` is truthy (checked on every harness line); return it."""
        end = time.monotonic() + timeout
        with self._cond:
            while not (r := cond()):
                left = end - time.monotonic()
                if left <= 0:
                    raise BoardError("timed out waiting for the emulated board")
                self._cond.wait(left)
            return r

    def run_to(self, cycle: int) -> int:
        """Stepped mode: run to ``cycle`` or until the firmware ends a frame, whichever
        comes first, once the harness has every byte the host wrote; the cycle reached."""
        for hook in self.before_run:
            hook()
        n = self._at_count
        self._send(f"run {int(cycle)} {self.host_bytes}")
        self.wait_for(lambda: self._at_count > n)
        return self.at_cycle

    def led_on_edges(self, target: int) -> list[int]:
        with self._cond:
            return [e.cycle for e in self.led_edges if e.target == target and e.value == 1]


# ------------------------------------------------------------ emulated time
class EmulatedClock:
    """Host time on a stepped emulator: now() is the cycle count / 16 MHz."""

    def __init__(self, board: EmulatedBoard) -> None:
        if not board.step:
            raise BoardError("EmulatedClock needs EmulatedBoard(step=True)")
        self.board = board

    def now(self) -> float:
        return self.board.at_cycle / CPU_HZ

    def sleep_until(self, t: float) -> None:
        target = math.ceil(t * CPU_HZ)
        while self.board.at_cycle < target:
            self.board.run_to(target)


class EmulatedPort:
    """A pyserial-like port on the pty of a stepped emulator. A read returns what has
    arrived; when nothing has, it runs the emulator until the firmware ends a frame or
    the timeout (emulated seconds) is up - a blocking read on emulated time."""

    def __init__(self, board: EmulatedBoard, clock: EmulatedClock) -> None:
        import serial

        self.board = board
        self.clock = clock
        self._s = serial.Serial(board.port, 115200, timeout=0)
        self._s.reset_input_buffer()
        self._got = board.bytes_out  # whatever was written before this port opened is stale
        self.timeout: float | None = 0.0
        self.is_open = True

    @property
    def in_waiting(self) -> int:
        return self._s.in_waiting

    def write(self, data: bytes) -> int:
        n = self._s.write(bytes(data))
        self._s.flush()
        self.board.host_bytes += n
        return n

    def _collect(self) -> bytes:
        """Everything the harness has said it wrote (the pty delivers it asynchronously)."""
        out = bytearray()
        end = time.monotonic() + 5.0
        while True:
            n = self._s.in_waiting
            if n:
                out += self._s.read(n)
            if self._got + len(out) >= self.board.bytes_out or time.monotonic() > end:
                break
            select.select([self._s.fileno()], [], [], 0.01)
        self._got += len(out)
        return bytes(out)

    def read(self, size: int = 1) -> bytes:
        # in whole cycles, at least one further: a float deadline can round to now
        deadline = max(math.ceil((self.clock.now() + (self.timeout or 0.0)) * CPU_HZ),
                       self.board.at_cycle + (1 if self.timeout else 0))
        while True:
            data = self._collect()
            if data or self.board.at_cycle >= deadline:
                return data
            self.board.run_to(deadline)

    def reset_input_buffer(self) -> None:
        self._collect()

    def close(self) -> None:
        if self.is_open:
            self.is_open = False
            self._s.close()


class ScriptedPresser:
    """A subject on a stepped emulator: presses every target ``delay_cycles`` after each
    of its LED-on edges and lets go ``hold_cycles`` later (harness ``led+`` presses,
    re-armed before the emulator runs on once the last one was released)."""

    def __init__(self, board: EmulatedBoard, delay_cycles: int, hold_cycles: int = 800_000,
                 source: str = "button") -> None:
        self.board = board
        self.delay = delay_cycles
        self.hold = hold_cycles
        self.source = source
        self._armed = [0] * 6
        self._resets = 0
        board.before_run.append(self._arm)

    def _arm(self) -> None:
        with self.board._cond:
            released = [0] * 6
            for e in self.board.input_edges:
                if e.value == 0 and e.source == self.source:
                    released[e.target] += 1
            resets = len(self.board.resets)
        if resets != self._resets:  # a reset drops the harness's planned presses
            self._resets = resets
            self._armed = released
        for t in range(6):
            if self._armed[t] <= released[t]:
                self.board.press(t, self.source, after_led_cycles=self.delay)
                self.board.release(t, self.source, after_led_cycles=self.delay + self.hold)
                self._armed[t] += 1
