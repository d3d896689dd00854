"""Sources of theta_H and robot links, behind two small interfaces.

Source: ``read(t) -> theta_H (4-tuple) | None`` (None: nothing new since the last call).
Robot link: ``send(t, theta_cmd, theta_dot_cmd)``; ``read(t) -> (phi, phi_dot)``.

Serial frame formats (both reuse the board's framing, ``batak.board.framing``: COBS, CRC-16/CCITT,
0x00 delimiter; multi-byte fields little-endian):

* Linkage encoders -> host, one frame per sample (20-byte body):
  ``'L' (0x4C) | seq u8 | t_us u32 (board clock) | counts u16 x 7`` (q1..q7 raw, counts_per_rev).
* Host -> robot command (34-byte body):
  ``'C' (0x43) | seq u8 | theta_cmd f32 x 4 | theta_dot_cmd f32 x 4`` (rad, rad/s).
* Robot -> host actuator state (34-byte body):
  ``'S' (0x53) | seq u8 | phi f32 x 4 | phi_dot f32 x 4``.

A frame that fails to decode is counted in ``rejects`` and skipped; the next good frame is never
lost. Ports are anything with pyserial's ``read``/``write``/``in_waiting``; ``open_port`` opens one
by URL (a device path, ``loop://``, ``socket://`` ...).
"""

from __future__ import annotations

import math
import struct

import numpy as np

from batak.board.framing import DELIMITER, frame_bytes, unframe
from batak.errors import TeleopError
from batak.teleop import arm
from batak.teleop.arm import ArmGeometry

NATURAL_SWIVEL = -0.5
"""Default elbow swivel of a simulated pilot (rad): elbow down and about 30 deg out to the side."""

LINKAGE_FRAME = struct.Struct("<cBI7H")
COMMAND_FRAME = struct.Struct("<cB8f")
STATE_FRAME = struct.Struct("<cB8f")


def open_port(url: str, baudrate: int = 1_000_000):
    """A pyserial port for ``url``; serial errors become TeleopError."""
    import serial

    try:
        return serial.serial_for_url(url, baudrate=baudrate, timeout=0, write_timeout=0.005)
    except (serial.SerialException, ValueError) as exc:
        raise TeleopError(f"cannot open serial port {url!r}: {exc}") from exc


class _FrameReader:
    """Splits a byte stream at delimiters and decodes bodies of one struct layout."""

    def __init__(self, port, layout: struct.Struct, kind: bytes) -> None:
        self.port, self.layout, self.kind = port, layout, kind
        self.buf = bytearray()
        self.rejects = 0
        self.frames = 0

    def poll(self):
        """All good frames that arrived since the last call, decoded."""
        try:
            n = self.port.in_waiting
            if n:
                self.buf += self.port.read(n)
        except Exception as exc:  # pyserial raises SerialException/OSError subclasses
            raise TeleopError(f"serial read failed: {exc}") from exc
        out = []
        while True:
            i = self.buf.find(DELIMITER)
            if i < 0:
                break
            chunk = bytes(self.buf[:i])
            del self.buf[: i + 1]
            if not chunk:
                continue
            body, err = unframe(chunk)
            if err is not None or len(body) != self.layout.size or body[:1] != self.kind:
                self.rejects += 1
                continue
            self.frames += 1
            out.append(self.layout.unpack(body))
        return out


def encode_linkage_frame(seq: int, t_us: int, counts) -> bytes:
    return frame_bytes(LINKAGE_FRAME.pack(b"L", seq & 0xFF, t_us & 0xFFFFFFFF,
                                          *(int(c) for c in counts)))


def encode_command_frame(seq: int, theta_cmd, theta_dot_cmd) -> bytes:
    return frame_bytes(COMMAND_FRAME.pack(b"C", seq & 0xFF, *theta_cmd, *theta_dot_cmd))


def encode_state_frame(seq: int, phi, phi_dot) -> bytes:
    return frame_bytes(STATE_FRAME.pack(b"S", seq & 0xFF, *phi, *phi_dot))


class SerialLinkageSource:
    """Linkage encoders over serial -> theta_H via the linkage's forward kinematics."""

    def __init__(self, port, linkage) -> None:
        self.linkage = linkage
        self.reader = _FrameReader(port, LINKAGE_FRAME, b"L")
        self.last_seq = None
        self.gaps = 0
        self.board_t_us = None

    def read(self, t: float):
        frames = self.reader.poll()
        if not frames:
            return None
        for f in frames:
            seq = f[1]
            if self.last_seq is not None and seq != (self.last_seq + 1) & 0xFF:
                self.gaps += 1
            self.last_seq = seq
        newest = frames[-1]
        self.board_t_us = newest[2]
        th = self.linkage.theta_h_from_counts(np.array(newest[3:], dtype=float))
        return tuple(float(v) for v in th)


class ReplaySource:
    """Replays logged theta_H at their own times (t from the first sample, or absolute)."""

    def __init__(self, times, theta_h, t0: float = 0.0, repeat: bool = False) -> None:
        self.times = np.asarray(times, dtype=float) - float(np.asarray(times)[0])
        self.t0 = t0
        self.theta_h = [tuple(float(v) for v in row) for row in np.asarray(theta_h, dtype=float)]
        self.repeat = repeat
        self.span = float(self.times[-1]) + (float(self.times[1] - self.times[0])
                                             if len(self.times) > 1 else 1.0)
        self.i = -1
        self.lap = 0

    @classmethod
    def from_samples(cls, samples: np.ndarray, t0: float = 0.0) -> ReplaySource:
        """From a SAMPLE_DTYPE record array (what the loop logged)."""
        return cls(samples["t"], samples["theta_h"], t0)

    @property
    def finished(self) -> bool:
        return not self.repeat and self.i >= len(self.times) - 1

    def read(self, t: float):
        tr = t - self.t0
        lap = 0
        if self.repeat and tr >= 0:
            lap = int(tr // self.span)
            tr -= lap * self.span
        j = int(np.searchsorted(self.times, tr + 1e-12, side="right")) - 1
        if j < 0 or (lap, j) <= (self.lap, self.i):
            return None
        self.i, self.lap = j, lap
        return self.theta_h[j]


class SimulatedPilot(ReplaySource):
    """A pilot moving the fist along minimum-jerk reaches, through the real linkage chain.

    ``waypoints`` (M, 3) human-frame fist positions, ``durations`` (M-1,) seconds per reach;
    the elbow keeps ``swivel`` (default ``NATURAL_SWIVEL``). With a ``linkage``, joint angles go
    through its inverse, encoder quantisation and forward kinematics, exactly as a worn linkage
    would deliver them.
    """

    def __init__(self, human: ArmGeometry, waypoints, durations, swivel: float | None = None,
                 rate_hz: float = 1000.0, linkage=None, hold_s: float = 0.0, t0: float = 0.0,
                 repeat: bool = False) -> None:
        P = np.asarray(waypoints, dtype=float)
        dur = np.asarray(durations, dtype=float)
        if swivel is None:
            swivel = NATURAL_SWIVEL
        segs = []
        for k in range(len(dur)):
            n = max(2, round(dur[k] * rate_hz))
            s = np.arange(n) / n
            m = 10 * s**3 - 15 * s**4 + 6 * s**5
            segs.append(P[k] + m[:, None] * (P[k + 1] - P[k]))
        nh = round(hold_s * rate_hz)
        segs.append(np.repeat(P[-1:], max(1, nh), axis=0))
        path = np.concatenate(segs)
        theta = arm.ik_position_batch(human, path, np.full(len(path), swivel), 1.0, 0.0)
        if linkage is not None:
            q = linkage.inverse(theta)
            theta = linkage.theta_h_from_counts(linkage.counts_from_q(q))
        self.path = path
        super().__init__(np.arange(len(path)) / rate_hz, theta, t0, repeat)


class SerialRobotLink:
    """Robot command link over serial: theta_cmd, theta_dot_cmd out; actuator state back."""

    def __init__(self, port) -> None:
        self.port = port
        self.reader = _FrameReader(port, STATE_FRAME, b"S")
        self.seq = 0
        self.state = ((math.nan,) * 4, (math.nan,) * 4)
        self.write_errors = 0

    def send(self, t: float, theta_cmd, theta_dot_cmd) -> None:
        try:
            self.port.write(encode_command_frame(self.seq, theta_cmd, theta_dot_cmd))
        # a write timeout must not stall the loop; the robot's watchdog holds
        except Exception as exc:
            self.write_errors += 1
            if self.write_errors > 100:
                raise TeleopError(f"robot link keeps failing to write: {exc}") from exc
        self.seq = (self.seq + 1) & 0xFF

    def read(self, t: float):
        frames = self.reader.poll()
        if frames:
            f = frames[-1]
            self.state = (tuple(f[2:6]), tuple(f[6:10]))
        return self.state


class RobotEndpoint:
    """The robot's side of the serial link around a SimulatedRobot (for bench runs and tests).

    It speaks the same frames as the firmware: decodes commands, steps the simulated robot to the
    caller's time and answers each command with one state frame.
    """

    def __init__(self, port, robot) -> None:
        self.port, self.robot = port, robot
        self.reader = _FrameReader(port, COMMAND_FRAME, b"C")
        self.seq = 0

    def service(self, t: float) -> int:
        frames = self.reader.poll()
        for f in frames:
            self.robot.send(t, f[2:6], f[6:10])
        phi, phi_dot = self.robot.read(t)
        if frames:
            self.port.write(encode_state_frame(self.seq, phi, phi_dot))
            self.seq = (self.seq + 1) & 0xFF
        return len(frames)


class BytePipe:
    """One end of an in-memory full-duplex byte link with pyserial's read/write/in_waiting."""

    def __init__(self) -> None:
        self._rx = bytearray()
        self.peer: BytePipe | None = None

    @classmethod
    def pair(cls) -> tuple[BytePipe, BytePipe]:
        a, b = cls(), cls()
        a.peer, b.peer = b, a
        return a, b

    @property
    def in_waiting(self) -> int:
        return len(self._rx)

    def read(self, n: int = 1) -> bytes:
        out = bytes(self._rx[:n])
        del self._rx[:n]
        return out

    def write(self, data: bytes) -> int:
        self.peer._rx += data
        return len(data)
