"""The emulator's Protocol 2.0 codec against the protocol's published example packets.

The examples are ROBOTIS' e-manual's (Protocol 2.0 page: ping, read, write and sync read of
ID 1 and 2, an XM430 answering ping with model 1060, firmware 38, and present position 166 and
2079); the codec must make the same bytes and parse them back.
"""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from batak.teleop.actuators import dxl_packets as P

PING = "FF FF FD 00 01 03 00 01 19 4E"
PING_STATUS = "FF FF FD 00 01 07 00 55 00 06 04 26 65 5D"
READ = "FF FF FD 00 01 07 00 02 84 00 04 00 1D 15"
READ_STATUS = "FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0"
WRITE = "FF FF FD 00 01 09 00 03 74 00 00 02 00 00 CA 89"
WRITE_STATUS = "FF FF FD 00 01 04 00 55 00 A1 0C"
SYNC_READ = "FF FF FD 00 FE 09 00 82 84 00 04 00 01 02 CE FA"
SYNC_STATUS_2 = "FF FF FD 00 02 08 00 55 00 1F 08 00 00 BA BE"
BROADCAST_PING = "FF FF FD 00 FE 03 00 01 31 42"


def h(s: str) -> bytes:
    return bytes.fromhex(s)


@pytest.mark.parametrize(("packet", "ident", "inst", "params"), [
    (PING, 1, P.PING, b""),
    (BROADCAST_PING, P.BROADCAST_ID, P.PING, b""),
    (READ, 1, P.READ, bytes([0x84, 0, 4, 0])),
    (WRITE, 1, P.WRITE, bytes([0x74, 0, 0, 2, 0, 0])),
    (SYNC_READ, P.BROADCAST_ID, P.SYNC_READ, bytes([0x84, 0, 4, 0, 1, 2])),
])
def test_instructions_encode_and_parse_as_published(packet, ident, inst, params):
    assert P.encode(ident, inst, params) == h(packet)
    (pkt,) = P.PacketParser().feed(h(packet))
    assert (pkt.ident, pkt.inst, pkt.params) == (ident, inst, params)


@pytest.mark.parametrize(("packet", "ident", "params"), [
    (PING_STATUS, 1, bytes([0x06, 0x04, 0x26])),
    (READ_STATUS, 1, (166).to_bytes(4, "little")),
    (WRITE_STATUS, 1, b""),
    (SYNC_STATUS_2, 2, (2079).to_bytes(4, "little")),
])
def test_status_packets_encode_as_published(packet, ident, params):
    assert P.encode_status(ident, 0, params) == h(packet)
    (pkt,) = P.PacketParser().feed(h(packet))
    assert (pkt.ident, pkt.inst, pkt.error, pkt.params[1:]) == (ident, P.STATUS, 0, params)


def test_crc_is_the_0x8005_polynomial():
    # the CRC of the published ping, and the check value of CRC-16/BUYPASS (poly 0x8005, init 0)
    assert P.crc16(h(PING)[:-2]) == 0x4E19
    assert P.crc16(b"123456789") == 0xFEE8


def test_byte_stuffing_round_trips_and_hides_the_header():
    params = bytes([0xFF, 0xFF, 0xFD, 0x00, 0xFF, 0xFF, 0xFD])
    pkt = P.encode(3, P.WRITE, params)
    assert pkt.count(b"\xff\xff\xfd") == 3  # the header and the two stuffed runs
    assert pkt.count(b"\xff\xff\xfd\xfd") == 2
    length = pkt[5] | pkt[6] << 8
    assert length == 1 + len(params) + 2 + 2  # LEN counts the stuffed bytes
    (out,) = P.PacketParser().feed(pkt)
    assert out.params == params


def test_parser_skips_noise_counts_bad_crc_and_keeps_the_next_packet():
    bad = bytearray(h(READ))
    bad[-1] ^= 0xFF
    parser = P.PacketParser()
    stream = b"\x00\x13\xff" + bytes(bad) + h(PING)
    out = []
    for i in range(0, len(stream), 3):  # arriving in pieces
        out += parser.feed(stream[i:i + 3])
    assert [p.inst for p in out] == [P.PING]
    assert parser.crc_errors == 1 and parser.bad == [1]
    assert parser.noise == 3


# ------------------------------------------------------------------ properties
IDS = st.sampled_from([*range(253), P.BROADCAST_ID])


@given(IDS, st.integers(0, 255), st.binary(max_size=300))
def test_any_packet_round_trips_through_stuffing(ident, inst, params):
    (pkt,) = P.PacketParser().feed(P.encode(ident, inst, params))
    assert (pkt.ident, pkt.inst, pkt.params) == (ident, inst, params)


@given(st.binary(max_size=400), st.binary(max_size=40), st.integers(1, 50))
def test_garbage_never_raises_and_the_parser_resyncs_within_one_max_length(garbage, params,
                                                                           chunk):
    # the length field is trusted once a header is seen (a servo trusts it too): a bogus header
    # in noise can swallow up to MAX_LENGTH + 7 bytes, never more
    good = P.encode(7, P.WRITE, params)
    stream = garbage + bytes(P.MAX_LENGTH + 7) + good
    parser = P.PacketParser()
    out = []
    for i in range(0, len(stream), chunk):
        out += parser.feed(stream[i:i + chunk])
    assert out and (out[-1].ident, out[-1].inst, out[-1].params) == (7, P.WRITE, params)
