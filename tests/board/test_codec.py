"""The codec: round trips, and the invariant that garbage never costs a good frame."""

from hypothesis import given, settings
from hypothesis import strategies as st

from batak.board import messages as m
from batak.board.codec import Frame, FrameDecoder, encode
from batak.board.framing import cobs_decode, cobs_encode, crc16, unframe
from tests.board.strategies import any_message, frames


def test_crc_check_value():
    assert crc16(b"123456789") == 0x29B1


@given(st.binary(max_size=600))
def test_cobs_round_trip_and_no_zeros(data):
    enc = cobs_encode(data)
    assert b"\x00" not in enc
    assert cobs_decode(enc) == data


def test_cobs_rejects_impossible_input():
    assert cobs_decode(b"\x05ab") is None  # block runs past the end
    assert cobs_decode(b"\x02a\x00") is None  # contains a zero


@given(frames)
def test_every_message_round_trips(frame):
    seq, msg = frame
    wire = encode(seq, msg)
    assert wire.endswith(b"\x00") and b"\x00" not in wire[:-1]
    dec = FrameDecoder()
    assert dec.feed(wire) == [Frame(seq, msg)]
    assert dec.errors == 0


@given(frames)
def test_byte_at_a_time_feeding(frame):
    seq, msg = frame
    dec = FrameDecoder()
    out = []
    for b in encode(seq, msg):
        out += dec.feed(bytes([b]))
    assert out == [Frame(seq, msg)]


@settings(max_examples=300)
@given(st.lists(st.tuples(st.binary(max_size=80), frames), max_size=20), st.binary(max_size=80))
def test_garbage_interleaved_never_loses_a_valid_frame(pieces, tail):
    """Any garbage before a frame: the frame is recovered, nothing raises."""
    dec = FrameDecoder()
    wire = b""
    expected = []
    for garbage, (seq, msg) in pieces:
        # A delimiter after the garbage ends it, as the line's idle/previous frame would.
        wire += garbage + b"\x00" + encode(seq, msg)
        expected.append(Frame(seq, msg))
    wire += tail
    got = dec.feed(wire)
    # Garbage can by chance form a valid frame; every real one must be there, in order.
    it = iter(got)
    assert all(any(f == e for f in it) for e in expected)


@given(st.binary(max_size=400))
def test_random_bytes_never_raise(data):
    dec = FrameDecoder()
    dec.feed(data)
    dec.feed(data[::-1])


@given(frames, st.integers(0, 40), st.integers(1, 255))
def test_corrupted_frame_is_counted_not_delivered(frame, pos, flip):
    seq, msg = frame
    wire = bytearray(encode(seq, msg))
    pos %= len(wire) - 1
    wire[pos] ^= flip
    dec = FrameDecoder()
    got = dec.feed(bytes(wire) + encode(1, m.Ack(9)))
    assert got[-1] == Frame(1, m.Ack(9))
    if Frame(seq, msg) not in got:
        assert dec.errors >= 1


def test_truncated_and_unknown_frames_are_counted():
    dec = FrameDecoder()
    good = encode(3, m.Hit(1, 1, 5))
    assert dec.feed(good[:4] + b"\x00") == []
    assert dec.rejects["short"] + dec.rejects["crc"] + dec.rejects["cobs"] == 1
    from batak.board.framing import frame_bytes

    assert dec.feed(frame_bytes(b"\x7f\x01\x00xyz")) == []
    assert dec.rejects["unknown_type"] == 1
    assert dec.feed(frame_bytes(bytes([m.Hit.TYPE, 1, 0, 1]))) == []
    assert dec.rejects["length"] == 1


def test_overlong_line_noise_is_dropped_and_counted():
    dec = FrameDecoder()
    dec.feed(b"\x01" * 5000)
    assert dec.rejects["overflow"] == 1
    assert dec.feed(b"\x00" + encode(2, m.Ack(1))) == [Frame(2, m.Ack(1))]


@given(any_message)
def test_unframe_of_valid_body(msg):
    wire = encode(7, msg)
    body, reason = unframe(wire[:-1])
    assert reason is None and body[0] == msg.TYPE
