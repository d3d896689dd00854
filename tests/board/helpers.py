"""Drive a BoardCore with host messages in tests: a tiny host with no link."""

from batak.board import messages as m
from batak.board.codec import FrameDecoder, encode
from batak.board.core import BoardCore


class Bench:
    """A BoardCore and a decoder for what it says; times in board microseconds."""

    def __init__(self, core: BoardCore | None = None) -> None:
        self.core = core or BoardCore()
        self.dec = FrameDecoder()
        self.seq = 0

    def send(self, msg: m.Message, at_us: int, seq: int | None = None):
        if seq is None:
            self.seq += 1
            seq = self.seq
        self.core.receive(encode(seq, msg), at_us)
        return self.read()

    def read(self):
        return self.dec.feed(self.core.outgoing())

    def msgs(self, at_us: int | None = None):
        if at_us is not None:
            self.core.step(at_us)
        return [f.msg for f in self.read()]
