"""DYNAMIXEL Protocol 2.0 packets, byte for byte: the servo side's codec (pure, no I/O).

The host side is ``dynamixel-sdk``; this codec is what the emulated servo parses and answers
with, written from the protocol's description, so that the two meet only on the wire.

Packet: ``FF FF FD 00 | ID | LEN_L LEN_H | INST | params... | CRC_L CRC_H``; LEN counts INST,
the (stuffed) parameters and the CRC. Byte stuffing: inside INST..params, every ``FF FF FD``
is sent as ``FF FF FD FD`` so that no header appears in a packet's body. CRC-16 with the
polynomial 0x8005 (x^16 + x^15 + x^2 + 1), initial value 0, not reflected, over everything
before the CRC (stuffed). A status packet is ``INST = 0x55`` followed by the error byte: bit 7
is the hardware-error alert, bits 0-6 the error number of the instruction (``ERR_*``).
"""

from __future__ import annotations

from dataclasses import dataclass

HEADER = b"\xff\xff\xfd\x00"
BROADCAST_ID = 0xFE
MAX_LENGTH = 1024  # longer LEN fields are noise, not packets

PING, READ, WRITE, REG_WRITE, ACTION, FACTORY_RESET, REBOOT, CLEAR = (
    0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x08, 0x10)
STATUS = 0x55
SYNC_READ, SYNC_WRITE, FAST_SYNC_READ = 0x82, 0x83, 0x8A
BULK_READ, BULK_WRITE, FAST_BULK_READ = 0x92, 0x93, 0x9A

ERR_RESULT_FAIL, ERR_INSTRUCTION, ERR_CRC, ERR_DATA_RANGE = 0x01, 0x02, 0x03, 0x04
ERR_DATA_LENGTH, ERR_DATA_LIMIT, ERR_ACCESS = 0x05, 0x06, 0x07
ALERT = 0x80


def _table() -> tuple[int, ...]:
    out = []
    for b in range(256):
        c = b << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x8005) if c & 0x8000 else c << 1
        out.append(c & 0xFFFF)
    return tuple(out)


_CRC = _table()


def crc16(data: bytes, crc: int = 0) -> int:
    for b in data:
        crc = ((crc << 8) ^ _CRC[((crc >> 8) ^ b) & 0xFF]) & 0xFFFF
    return crc


def stuff(body: bytes) -> bytes:
    """``FF FF FD`` -> ``FF FF FD FD`` throughout ``body`` (INST and parameters)."""
    return body.replace(b"\xff\xff\xfd", b"\xff\xff\xfd\xfd")


def unstuff(body: bytes) -> bytes:
    return body.replace(b"\xff\xff\xfd\xfd", b"\xff\xff\xfd")


def encode(ident: int, inst: int, params: bytes = b"") -> bytes:
    """A packet (instruction, or status with ``inst=STATUS`` and the error as params[0])."""
    body = stuff(bytes([inst]) + bytes(params))
    n = len(body) + 2
    head = HEADER + bytes([ident, n & 0xFF, n >> 8])
    crc = crc16(head + body)
    return head + body + bytes([crc & 0xFF, crc >> 8])


def encode_status(ident: int, error: int, params: bytes = b"") -> bytes:
    return encode(ident, STATUS, bytes([error]) + bytes(params))


@dataclass(frozen=True)
class Packet:
    ident: int
    inst: int
    params: bytes  # unstuffed; for a status packet params[0] is the error byte

    @property
    def error(self) -> int:
        return self.params[0]


class PacketParser:
    """Feeds on a byte stream; yields whole packets, counts what it throws away."""

    def __init__(self) -> None:
        self.buf = bytearray()
        self.crc_errors = 0
        self.noise = 0          # bytes skipped looking for a header
        self.bad: list[int] = []  # ids of packets dropped for their CRC (a servo answers those)

    def feed(self, data: bytes) -> list[Packet]:
        self.buf += data
        out = []
        while True:
            i = self.buf.find(HEADER)
            if i < 0:
                keep = 3 if self.buf.endswith(b"\xff\xff\xfd") else (
                    2 if self.buf.endswith(b"\xff\xff") else int(self.buf.endswith(b"\xff")))
                self.noise += len(self.buf) - keep
                del self.buf[: len(self.buf) - keep]
                return out
            if i:
                self.noise += i
                del self.buf[:i]
            if len(self.buf) < 7:
                return out
            n = self.buf[5] | self.buf[6] << 8
            if n < 3 or n > MAX_LENGTH:
                self.noise += 1
                del self.buf[:1]
                continue
            if len(self.buf) < 7 + n:
                return out
            raw = bytes(self.buf[: 7 + n])
            del self.buf[: 7 + n]
            if crc16(raw[:-2]) != (raw[-2] | raw[-1] << 8):
                self.crc_errors += 1
                self.bad.append(raw[4])
                continue
            body = unstuff(raw[7:-2])
            out.append(Packet(raw[4], body[0], body[1:]))
