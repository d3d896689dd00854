"""The firmware's protocol constants are the Python codec's: read from the C source, no compiler.

``firmware/src/proto.h`` (and the headers it includes) is parsed for its ``#define``s and
enums; ``proto.c`` for its table of payload lengths. Each constant is compared with the
Python one of the same meaning (``batak.board.messages``, ``framing``, ``codec`` and
``core``, the firmware's model). Pairs are found by name, not listed by value, so the test
holds whatever both sides define: a constant on one side only fails with its name, unless it
is listed below with the reason it has no counterpart (and, where there is one, the relation
that holds instead of equality).
"""

from __future__ import annotations

import ast
import re
import struct
from enum import IntEnum
from pathlib import Path

from batak.board import client, codec, core, framing
from batak.board import messages as m

SRC = Path(__file__).resolve().parents[2] / "firmware" / "src"

ENUM_PREFIXES = {m.Source: "SRC_", m.OnsetMode: "MODE_", m.NackCode: "NACK_",
                 m.FaultCode: "FAULT_", m.StatusFlag: "STATUS_"}
"""Each IntEnum of ``messages`` and the prefix of its members' names in C."""
MESSAGE_PREFIX = "T_"
"""Message types: ``T_`` and the class name in upper snake case (HelloReply: T_HELLO_REPLY)."""
PY_MODULES = (m, framing, codec, core)
C_NAMES = {"MAX_BODY": "FRAME_MAX_BODY"}
"""Module-level Python constants whose C name is not their own."""
DEFAULTS = {
    "DEFAULT_HEARTBEAT_MS": ("messages.Hello().heartbeat_ms", m.Hello().heartbeat_ms),
    "DEFAULT_PROXIMITY_MM": ("core.BoardCore().targets[0].proximity_mm",
                             core.BoardCore().targets[0].proximity_mm),
}
"""Defaults the Python side holds as field defaults rather than named constants."""
PY_ONLY = {
    "MAX_PENDING": "codec: bytes the host's decoder keeps while waiting for a delimiter",
    "U32": "core: the 32-bit mask of board times, C's uint32_t",
    "BOOT_HEARTBEAT_US": "core: HELLO's default heartbeat_ms in us (DEFAULT_HEARTBEAT_MS, above)",
}
C_ONLY = {
    "FW_MAJOR": "the firmware's own version (HELLO_REPLY); the host's minimum is below",
    "FW_MINOR": "as FW_MAJOR",
    "FW_PATCH": "as FW_MAJOR",
    "RING_BODY_MAX": "a buffer: holds the largest sequenced board body (below)",
    "FRAME_MIN_RAW": "the codec's 'short' rule (below)",
    "FRAME_MAX_RAW": "the codec's 'long' rule (below)",
    "FRAME_MAX_ENC": "a buffer: holds the largest encoded frame (below)",
    "FRAME_MAX_WIRE": "a buffer: holds the largest frame with its delimiter (below)",
}
C_ONLY_PREFIXES = {
    "FERR_": "the board's reject counters by kind; the wire carries only their sum "
             "(STATUS.rx_errors), the codec counts rejects by name",
}


# ------------------------------------------------------------------ reading the C source
def _strip_comments(text: str) -> str:
    return re.sub(r"/\*.*?\*/|//[^\n]*", " ", text, flags=re.S)


def _c_int(expr: str, known: dict[str, int]) -> int | None:
    """The value of a C integer constant expression (literals with U/L suffixes, names
    already defined, + - * << | and parentheses), or None for anything else."""
    expr = re.sub(r"\b(0[xX][0-9a-fA-F]+|\d+)[uUlL]*\b", r"\1", expr.strip())
    try:
        tree = ast.parse(expr, mode="eval")
    except SyntaxError:
        return None
    ops = {ast.Add: int.__add__, ast.Sub: int.__sub__, ast.Mult: int.__mul__,
           ast.LShift: int.__lshift__, ast.BitOr: int.__or__}

    def ev(node):
        if isinstance(node, ast.Constant) and type(node.value) is int:
            return node.value
        if isinstance(node, ast.Name) and node.id in known:
            return known[node.id]
        if isinstance(node, ast.BinOp) and type(node.op) in ops:
            a, b = ev(node.left), ev(node.right)
            return None if a is None or b is None else ops[type(node.op)](a, b)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            v = ev(node.operand)
            return None if v is None else -v
        return None

    return ev(tree.body)


def c_constants(text: str, known: dict[str, int] | None = None) -> dict[str, int]:
    """Integer ``#define``s and enum members of a C header, in order (an enum member
    without ``=`` is the previous one + 1, the first 0). Function-like macros and
    defines without an integer value (include guards, register names) are left out."""
    out = dict(known or {})
    text = _strip_comments(text)
    pattern = re.compile(r"^[ \t]*#[ \t]*define[ \t]+(\w+)\b(?!\()[ \t]*([^\n]*)$"
                         r"|\benum\b\s*\w*\s*\{([^}]*)\}", re.M)
    for match in pattern.finditer(text):
        name, value, body = match.groups()
        if name is not None:
            v = _c_int(value, out) if value.strip() else None
            if v is not None:
                out[name] = v
            continue
        nxt = 0
        for item in body.split(","):
            if not item.strip():
                continue
            member, _, expr = item.partition("=")
            v = _c_int(expr, out) if expr.strip() else nxt
            if v is None:
                raise ValueError(f"enum member {item.strip()!r}: not an integer constant")
            out[member.strip()] = v
            nxt = v + 1
    return out


def header_constants(name: str = "proto.h") -> dict[str, int]:
    """The constants of a firmware header and of the local headers it includes."""
    text = (SRC / name).read_text()
    known: dict[str, int] = {}
    for inc in re.findall(r'^\s*#\s*include\s+"([^"]+)"', text, re.M):
        known |= header_constants(inc)
    return c_constants(text, known)


def payload_lengths() -> dict[int, int]:
    """proto.c's ``payload_len`` tables: type code -> payload bytes (-1 entries left out)."""
    text = _strip_comments((SRC / "proto.c").read_text())
    fn = re.search(r"payload_len\s*\(\s*uint8_t\s+type\s*\)\s*\{(.*?)\n\}", text, re.S)
    assert fn, "proto.c: no payload_len(uint8_t type) function; update this test's reader"
    body = fn.group(1)
    tables = dict(re.findall(r"\b(host|board)\s*\[\s*\]\s*=\s*\{([^}]*)\}", body))
    assert set(tables) == {"host", "board"} and "host[type]" in body \
        and "board[type - 0x80]" in body, \
        "proto.c: payload_len no longer indexes host[type] / board[type - 0x80]; " \
        "update this test's reader"
    out = {}
    for base, key in ((0, "host"), (0x80, "board")):
        for i, v in enumerate(int(x) for x in tables[key].split(",") if x.strip()):
            if v >= 0:
                out[base + i] = v
    return out


# ------------------------------------------------------------------ the Python side
def _snake(name: str) -> str:
    return re.sub(r"(?<=[a-z0-9])(?=[A-Z])", "_", name).upper()


def python_constants() -> dict[str, tuple[str, int]]:
    """C name -> (where in Python, value) for every protocol constant of the codec."""
    out: dict[str, tuple[str, int]] = {}
    for mod in PY_MODULES:
        short = mod.__name__.rsplit(".", 1)[-1]
        for name, value in vars(mod).items():
            if name.isupper() and type(value) is int and name not in PY_ONLY:
                # setdefault: codec re-exports framing's MAX_BODY
                out.setdefault(C_NAMES.get(name, name), (f"{short}.{name}", value))
            if (isinstance(value, type) and issubclass(value, IntEnum)
                    and value.__module__ == mod.__name__):
                assert value in ENUM_PREFIXES, \
                    f"{short}.{name}: a protocol enum with no C prefix in ENUM_PREFIXES"
                for member in value:
                    out[ENUM_PREFIXES[value] + member.name] = (f"{short}.{name}.{member.name}",
                                                               int(member))
    for cls in m.HOST_MESSAGES + m.BOARD_MESSAGES:
        out[MESSAGE_PREFIX + _snake(cls.__name__)] = (f"messages.{cls.__name__}.TYPE", cls.TYPE)
    for c_name, (where, value) in DEFAULTS.items():
        out[c_name] = (where, value)
    return out


def _payload_size(cls) -> int:
    return struct.calcsize("<" + cls.FORMAT)


def _c_only(name: str) -> bool:
    return name in C_ONLY or any(name.startswith(p) for p in C_ONLY_PREFIXES)


# ------------------------------------------------------------------ the tests
def test_reader_reads_defines_and_enums():
    got = c_constants("""
        #ifndef GUARD_H
        #define GUARD_H
        #define A 0x10          /* a comment = 7 */
        #define B (A + 2UL)
        #define F(x) ((x) + 1)
        #define REG PORTB
        enum { X = 1, Y, Z = B << 1, W };
        enum named { P, Q = -1, R };
        #endif
    """)
    assert got == {"A": 16, "B": 18, "X": 1, "Y": 2, "Z": 36, "W": 37, "P": 0, "Q": -1, "R": 0}


def test_proto_h_constants_equal_the_codecs():
    c = header_constants()
    py = python_constants()
    problems = []
    for name, value in c.items():
        if name in py:
            where, want = py[name]
            if value != want:
                problems.append(f"{name} = {value} in proto.h, {where} = {want}")
        elif not _c_only(name):
            problems.append(f"{name} = {value} in proto.h has no Python counterpart")
    for name, (where, value) in py.items():
        if name not in c:
            problems.append(f"{where} = {value} has no counterpart {name} in proto.h")
    assert not problems, "\n".join(problems)
    assert {"T_HELLO", "NACK_BAD_TYPE", "PROTOCOL_VERSION", "FRAME_MAX_BODY"} <= c.keys()


def test_c_only_and_python_only_lists_name_real_constants():
    """The exception lists cannot hide a constant that has gone or gained a counterpart."""
    c = header_constants()
    assert set(C_ONLY) <= c.keys(), set(C_ONLY) - c.keys()
    assert all(any(n.startswith(p) for n in c) for p in C_ONLY_PREFIXES)
    py = python_constants()
    assert not set(C_ONLY) & py.keys()
    assert all(any(name in vars(mod) for mod in PY_MODULES) for name in PY_ONLY)
    assert not {C_NAMES.get(n, n) for n in PY_ONLY} & c.keys()


def test_payload_lengths_equal_the_message_formats():
    c = payload_lengths()
    problems = []
    for code, cls in m.BY_TYPE.items():
        size = _payload_size(cls)
        if code not in c:
            problems.append(f"{cls.__name__} (0x{code:02X}, {size} bytes) is not in proto.c's "
                            "payload_len")
        elif c[code] != size:
            problems.append(f"0x{code:02X}: {c[code]} bytes in proto.c, {cls.__name__} {size}")
    problems += [f"0x{code:02X} ({n} bytes) in proto.c has no Python message"
                 for code, n in c.items() if code not in m.BY_TYPE]
    assert not problems, "\n".join(problems)


def test_board_bounds_hold_the_codecs_frames():
    """The C constants with no Python twin: the relations they must keep with the codec."""
    c = header_constants()
    header = len(framing.unframe(codec.encode(0, m.CancelOnset())[:-1])[0])  # type, seq
    sequenced = [cls for cls in m.BOARD_MESSAGES if cls.SEQUENCED]
    assert c["RING_BODY_MAX"] >= max(header + _payload_size(cls) for cls in sequenced)
    fw = (c["FW_MAJOR"], c["FW_MINOR"], c["FW_PATCH"])
    assert fw >= client.MIN_FIRMWARE, f"firmware {fw} is older than the host accepts"
    lo, hi = c["FRAME_MIN_RAW"], c["FRAME_MAX_RAW"]
    assert framing.unframe(framing.cobs_encode(b"\x01" * (lo - 1)))[1] == "short"
    assert framing.unframe(framing.cobs_encode(b"\x01" * lo))[1] != "short"
    assert framing.unframe(framing.cobs_encode(b"\x01" * hi))[1] != "long"
    assert framing.unframe(framing.cobs_encode(b"\x01" * (hi + 1)))[1] == "long"
    biggest = bytes(range(1, framing.MAX_BODY + 1))
    wire = framing.frame_bytes(biggest)
    assert c["FRAME_MAX_ENC"] >= len(wire) - 1 and c["FRAME_MAX_WIRE"] >= len(wire)
