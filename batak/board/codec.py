"""The pure codec: messages in, bytes out; bytes in, frames out. No I/O, no clock.

Invariant (checked by property tests): any byte string fed to ``FrameDecoder`` yields
frames or counted rejects, never an exception, and a valid frame that follows garbage
is never lost.
"""

from __future__ import annotations

import struct
from collections import Counter
from dataclasses import dataclass

from batak.board.framing import DELIMITER, MAX_BODY, frame_bytes, unframe
from batak.board.messages import BY_TYPE, Message

_HEADER = struct.Struct("<BH")
MAX_PENDING = 4 * (MAX_BODY + 8)
"""Bytes kept while waiting for a delimiter; more means noise, dropped and counted."""


@dataclass(frozen=True, slots=True)
class Frame:
    """One decoded frame: the sender's sequence number and the message."""

    seq: int
    msg: Message


def encode(seq: int, msg: Message) -> bytes:
    """Wire bytes of one frame, the trailing 0x00 delimiter included."""
    return frame_bytes(_HEADER.pack(msg.TYPE, seq & 0xFFFF) + msg.payload())


def decode_body(body: bytes) -> Frame | str:
    """A frame from a CRC-checked body, or the name of the reason it is rejected."""
    cls = BY_TYPE.get(body[0])
    if cls is None:
        return "unknown_type"
    st = cls._struct
    if len(body) != 3 + st.size:
        return "length"
    return Frame(body[1] | body[2] << 8, cls(*st.unpack_from(body, 3)))


class FrameDecoder:
    """Stream decoder: ``feed(bytes) -> list[Frame]``; rejects are counted by reason."""

    __slots__ = ("_buf", "frames", "rejects")

    def __init__(self) -> None:
        self._buf = b""
        self.frames = 0
        self.rejects: Counter[str] = Counter()

    @property
    def errors(self) -> int:
        return sum(self.rejects.values())

    def feed(self, data: bytes) -> list[Frame]:
        buf = self._buf + data if self._buf else bytes(data)
        chunks = buf.split(DELIMITER)
        tail = chunks.pop()
        if len(tail) > MAX_PENDING:
            self.rejects["overflow"] += 1
            tail = b""
        self._buf = tail
        out: list[Frame] = []
        for chunk in chunks:
            if not chunk:
                continue  # back-to-back delimiters: idle line or resync
            body, reason = unframe(chunk)
            if body is None:
                self.rejects[reason or "cobs"] += 1
                continue
            try:
                result = decode_body(body)
            except struct.error:  # pragma: no cover - sizes are checked above
                result = "length"
            if isinstance(result, str):
                self.rejects[result] += 1
            else:
                self.frames += 1
                out.append(result)
        return out
