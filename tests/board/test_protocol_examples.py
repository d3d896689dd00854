"""Every byte-level example in PROTOCOL.md is what the codec produces."""

import re
from pathlib import Path

import pytest

import batak.board
from batak.board import messages as m
from batak.board.codec import FrameDecoder, encode
from batak.board.framing import crc16

DOC = Path(batak.board.__file__).with_name("PROTOCOL.md").read_text()
ROW = (r"^\| `(\w+)\(([^)]*)\)` \| (\d+) \| `([0-9a-f ]+)` \| `([0-9a-f]{4})` "
       r"\| `([0-9a-f ]+)` \|$")
ROWS = re.findall(ROW, DOC, re.MULTILINE)


def test_every_message_has_an_example():
    names = {r[0] for r in ROWS}
    assert names == {c.__name__ for c in m.HOST_MESSAGES + m.BOARD_MESSAGES}


@pytest.mark.parametrize("name,args,seq,body,crc,wire", ROWS, ids=[r[0] for r in ROWS])
def test_example(name, args, seq, body, crc, wire):
    cls = getattr(m, name)
    kwargs = {k: int(v) for k, v in (a.split("=") for a in args.split(", ") if a)}
    msg = cls(**kwargs)
    assert (bytes([cls.TYPE]) + int(seq).to_bytes(2, "little") + msg.payload()).hex(" ") == body
    assert f"{crc16(bytes.fromhex(body)):04x}" == crc
    assert encode(int(seq), msg).hex(" ") == wire
    assert FrameDecoder().feed(bytes.fromhex(wire))[0].msg == msg
