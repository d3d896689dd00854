"""Hypothesis strategies for board messages, shared by the board tests."""

import struct

from hypothesis import strategies as st

from batak.board import messages as m

_INT = {"B": 8, "H": 16, "I": 32}


def message_of(cls) -> st.SearchStrategy:
    fmt = cls.FORMAT
    parts = [st.integers(0, 2 ** _INT[c] - 1) for c in fmt]
    assert struct.calcsize("<" + fmt) == cls._struct.size
    return st.tuples(*parts).map(lambda args: cls(*args))


any_message = st.one_of([message_of(c) for c in m.HOST_MESSAGES + m.BOARD_MESSAGES])
frames = st.tuples(st.integers(0, 0xFFFF), any_message)
