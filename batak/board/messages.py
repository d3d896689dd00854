"""The board protocol's messages as frozen dataclasses, and their payload layouts.

Every message has a one-byte type code and a fixed little-endian payload (``struct``
format). Host-to-board types are 0x01-0x3F, board-to-host types 0x81-0xBF.
Board times are the low 32 bits of the board's microsecond clock; the host unwraps.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, fields
from enum import IntEnum
from operator import attrgetter
from typing import ClassVar

PROTOCOL_VERSION = 1
N_TARGETS = 6
TARGETS = ("TL", "TM", "TR", "BL", "BM", "BR")
"""Target names in index order: the top row left to right, then the bottom row."""
NO_TARGET = 0xFF


class Source(IntEnum):
    """Which switch of a target fired."""

    BUTTON = 1
    PROXIMITY = 2


class OnsetMode(IntEnum):
    """How ``ScheduleOnset.time_us`` is read by the board."""

    AT = 0  # at this board time (low 32 bits)
    AFTER_HIT = 1  # this many microseconds after the last hit of an armed target
    AFTER_NOW = 2  # this many microseconds after the command arrives


class NackCode(IntEnum):
    BAD_TYPE = 1
    BAD_LENGTH = 2
    BAD_TARGET = 3
    BAD_ARG = 4
    GONE = 5  # a resend asked for frames no longer in the ring buffer
    NOT_READY = 6  # a command before the HELLO handshake


class FaultCode(IntEnum):
    STUCK_SWITCH = 1  # a switch closed longer than the stuck limit; its hits are suppressed
    SWITCH_RELEASED = 2  # a stuck switch opened again
    WATCHDOG = 3  # the host was silent too long: LEDs off, detection disarmed, onset cancelled
    HOST_RETURNED = 4  # the first host frame after a watchdog trip
    RX_OVERFLOW = 5  # the board's receive buffer overflowed and bytes were dropped


class StatusFlag(IntEnum):
    WATCHDOG_TRIPPED = 0x01  # since the last HELLO
    RING_WRAPPED = 0x02  # the event ring has overwritten frames since boot


class Message:
    """Base of all messages; subclasses are frozen dataclasses with a TYPE and FORMAT."""

    TYPE: ClassVar[int]
    FORMAT: ClassVar[str]
    SEQUENCED: ClassVar[bool] = True
    """Board messages that take a new sequence number and enter the resend ring."""
    _struct: ClassVar[struct.Struct]

    def payload(self) -> bytes:  # replaced per class by _message
        raise NotImplementedError


def _message(type_code: int, fmt: str, sequenced: bool = True):
    def wrap(cls):
        cls = dataclass(frozen=True, slots=True)(cls)
        cls.TYPE = type_code
        cls.FORMAT = fmt
        cls.SEQUENCED = sequenced
        cls._struct = struct.Struct("<" + fmt)
        names = tuple(f.name for f in fields(cls))
        if len(names) != len(struct.unpack("<" + fmt, bytes(cls._struct.size))):
            raise TypeError(f"{cls.__name__}: fields and format disagree")
        cls.payload = _fast_payload(cls._struct.pack, names)
        return cls

    return wrap


def _fast_payload(pack, names):
    """A payload() specialised to one class's fields (the codec's hot path)."""
    if not names:
        empty = pack()
        return lambda self: empty
    get = attrgetter(*names)
    if len(names) == 1:
        return lambda self: pack(get(self))
    return lambda self: pack(*get(self))


# ----------------------------------------------------------------- host -> board


@_message(0x01, "BHH")
class Hello(Message):
    """Handshake; sets the host watchdog (0 = off) and the heartbeat period."""

    protocol: int = PROTOCOL_VERSION
    watchdog_ms: int = 1000
    heartbeat_ms: int = 100


@_message(0x02, "B")
class SetLeds(Message):
    """LEDs on for the targets whose bits are set (bit i = target i), off for the rest."""

    mask: int


@_message(0x03, "BBI")
class ScheduleOnset(Message):
    """Light one target at a board time, or after a delay; replaces a pending onset."""

    target: int
    mode: int
    time_us: int


@_message(0x04, "")
class CancelOnset(Message):
    """Drop a pending onset, if any."""


@_message(0x05, "B")
class Arm(Message):
    """Hit detection on for the targets whose bits are set, off for the rest."""

    mask: int


@_message(0x06, "BH")
class SetProximity(Message):
    """Proximity detection distance of one target, in millimetres."""

    target: int
    distance_mm: int


@_message(0x07, "")
class StatusRequest(Message):
    """Ask for a Status frame."""


@_message(0x08, "I")
class Ping(Message):
    """Time-sync ping; the board answers with a Pong carrying its receive and send times."""

    token: int


@_message(0x09, "")
class HostHeartbeat(Message):
    """Keeps the board's host watchdog fed when the host has nothing else to say."""


@_message(0x0A, "HB")
class Resend(Message):
    """Ask the board to send again ``count`` sequenced frames starting at ``first_seq``."""

    first_seq: int
    count: int


# ----------------------------------------------------------------- board -> host


@_message(0x81, "BBBBIBIHI")
class HelloReply(Message):
    protocol: int
    fw_major: int
    fw_minor: int
    fw_patch: int
    board_id: int
    n_targets: int
    clock_hz: int
    boot_count: int
    time_us: int


@_message(0x82, "H")
class Ack(Message):
    host_seq: int


@_message(0x83, "HB")
class Nack(Message):
    host_seq: int
    code: int


@_message(0x84, "BBI")
class Hit(Message):
    target: int
    source: int
    time_us: int


@_message(0x85, "BI")
class Onset(Message):
    """A target's LED went on; ``time_us`` is the board time it actually did."""

    target: int
    time_us: int


@_message(0x86, "IBBBIBBHH")
class Status(Message):
    time_us: int
    leds: int
    armed: int
    pending_target: int
    pending_time_us: int
    flags: int
    stuck: int
    rx_frames: int
    rx_errors: int


@_message(0x87, "III", sequenced=False)
class Pong(Message):
    token: int
    rx_time_us: int
    tx_time_us: int


@_message(0x88, "I", sequenced=False)
class Heartbeat(Message):
    """Sent every heartbeat period; its seq field repeats the last sequenced frame's."""

    time_us: int


@_message(0x89, "BBI")
class Fault(Message):
    code: int
    target: int
    time_us: int


HOST_MESSAGES = (Hello, SetLeds, ScheduleOnset, CancelOnset, Arm, SetProximity,
                 StatusRequest, Ping, HostHeartbeat, Resend)
BOARD_MESSAGES = (HelloReply, Ack, Nack, Hit, Onset, Status, Pong, Heartbeat, Fault)
COMMANDS = (SetLeds, ScheduleOnset, CancelOnset, Arm, SetProximity)
"""Host messages answered by Ack/Nack and executed at most once per sequence number."""
BY_TYPE: dict[int, type[Message]] = {m.TYPE: m for m in HOST_MESSAGES + BOARD_MESSAGES}


def target_index(name: str) -> int:
    try:
        return TARGETS.index(name)
    except ValueError:
        raise ValueError(f"unknown target {name!r}: expected one of {', '.join(TARGETS)}") from None
