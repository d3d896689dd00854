"""Frame layer: CRC-16 and COBS with a 0x00 delimiter. Pure functions, no I/O.

A frame on the wire is ``COBS(body + crc16_le(body)) + b"\\x00"``. COBS removes every
zero from the frame, so a 0x00 always ends a frame and a receiver that lost sync
resynchronises at the next delimiter, whatever noise came before.
"""

from binascii import crc_hqx

MAX_BODY = 60
"""Largest body (type + seq + payload) a frame may carry; the firmware's buffers match."""
DELIMITER = b"\x00"


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no xorout)."""
    return crc_hqx(data, 0xFFFF)


def cobs_encode(data: bytes) -> bytes:
    """Consistent overhead byte stuffing; the output has no 0x00 bytes."""
    out = bytearray()
    for block in data.split(b"\x00"):
        # Runs longer than 254 non-zero bytes need a 0xFF code without an implied zero.
        while len(block) >= 254:
            out.append(0xFF)
            out += block[:254]
            block = block[254:]
        out.append(len(block) + 1)
        out += block
    return bytes(out)


def cobs_decode(data: bytes) -> bytes | None:
    """Inverse of ``cobs_encode``; ``None`` for input that no encoder could produce."""
    if b"\x00" in data:
        return None
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        end = i + code
        if end > n:
            return None
        out += data[i + 1 : end]
        i = end
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)


def frame_bytes(body: bytes) -> bytes:
    """The wire bytes of one frame body, delimiter included."""
    return cobs_encode(body + crc16(body).to_bytes(2, "little")) + DELIMITER


def unframe(chunk: bytes) -> tuple[bytes | None, str | None]:
    """Decode the bytes between two delimiters: ``(body, None)`` or ``(None, reason)``."""
    raw = cobs_decode(chunk)
    if raw is None:
        return None, "cobs"
    if len(raw) < 5:
        return None, "short"
    if len(raw) > MAX_BODY + 2:
        return None, "long"
    body = raw[:-2]
    if crc16(body) != int.from_bytes(raw[-2:], "little"):
        return None, "crc"
    return body, None
