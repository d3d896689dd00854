"""Every legal move of the session engine, in one table (as h11's ``_state.py``).

A row says: in this phase, this input is handled by this engine method, and afterwards
the engine is in one of these phases. The engine looks the row up before it does
anything: an input without a row raises ``EngineError`` naming the phase and the input,
and changes nothing. A handler that ends in a phase its row does not name is an engine
bug and raises too. A row names several phases where the handler decides on data: a hit
may complete the trial, the test, the part or the session. ``tests/engine/test_transitions.py``
walks the table (every phase reached, every row and every phase it names seen) and keeps
``ENGINE.md``, which shows it, equal to ``markdown()``.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from batak.engine import events as ev


class Phase(Enum):
    INSTRUCT = "instruct"  # waiting for the operator to confirm the instructions were read
    CALIBRATE = "calibrate"  # waiting for the touch of one target centre
    SWITCH = "switch"  # waiting for the operator to confirm the (blinded) mapping switch
    REST = "rest"  # between trials
    HOME = "home"  # waiting for the end-effector to be back home
    SCHEDULED = "scheduled"  # an onset is scheduled on the board
    LIT = "lit"  # a reaction stimulus is on
    SEQ = "seq"  # a Seq trial is running
    PAUSED = "paused"
    DONE = "done"


WORLD = ("tick", "effector", "onset", "hit", "fault", "board_reset")
"""The world's inputs: the clock, the end-effector, the board."""
OPERATOR = ("ack", "confirm", "pause", "resume", "estop", "abort")
"""The operator's decisions (``ev.Operator.kind``)."""
START = "start"
"""The session's first input (``SessionEngine.start``)."""
_NAMES = {ev.Tick: "tick", ev.Effector: "effector", ev.Onset: "onset", ev.Hit: "hit",
          ev.Fault: "fault", ev.BoardReset: "board_reset"}


def input_name(inp: ev.Input) -> str:
    """The table's name for an engine input."""
    if isinstance(inp, ev.Operator):
        return inp.kind
    return _NAMES.get(type(inp), type(inp).__name__)


@dataclass(frozen=True, slots=True)
class Step:
    """The engine method that handles the input, and the phases it may end in."""

    handler: str
    to: frozenset[Phase]


P = Phase
IN_TRIAL = frozenset({P.HOME, P.SCHEDULED, P.LIT, P.SEQ})
"""A trial is in progress: a fault that loses the time base or a board reset ends it."""
TRIAL = frozenset({P.HOME, P.SCHEDULED, P.SEQ})
"""A trial has begun: waiting for home, or its first stimulus presented."""
NEXT = TRIAL | {P.SWITCH, P.DONE}
"""The next test's first trial, the next part's mapping switch, or the end."""


def _step(handler: str, *to: Phase | frozenset[Phase]) -> Step:
    phases: set[Phase] = set()
    for p in to:
        phases |= {p} if isinstance(p, Phase) else p
    return Step(handler, frozenset(phases))


def _world(phase: Phase, **handlers: Step) -> dict[str, Step]:
    """A phase's world inputs: kept (a hit as a stray, a fault recorded), the phase
    unchanged, but for those named."""
    stay = {"tick": _step("_idle", phase), "effector": _step("_idle", phase),
            "onset": _step("_late_onset", phase), "hit": _step("_stray_hit", phase),
            "fault": _step("_fault", phase), "board_reset": _step("_reset", phase)}
    if phase in IN_TRIAL:
        stay |= {"fault": _step("_fault_in_trial", phase, P.REST),
                 "board_reset": _step("_reset_in_trial", P.REST)}
    return stay | handlers


def _safety(phase: Phase, pause: bool = True) -> dict[str, Step]:
    """The operator's e-stop and abort (taken everywhere), and the pause where it is."""
    rows = {"estop": _step("_op_estop", P.PAUSED), "abort": _step("_op_abort", P.DONE)}
    return ({"pause": _step("_op_pause", P.PAUSED)} if pause else {}) | rows


TABLE: dict[Phase, dict[str, Step]] = {
    P.INSTRUCT: {
        START: _step("_start", P.INSTRUCT, P.CALIBRATE, NEXT),
        "ack": _step("_op_ack", P.CALIBRATE, NEXT),
        **_world(P.INSTRUCT), **_safety(P.INSTRUCT, pause=False)},
    P.CALIBRATE: {
        **_world(P.CALIBRATE, tick=_step("_calibration_tick", P.CALIBRATE),
                 hit=_step("_calibration_hit", P.CALIBRATE, NEXT)),
        **_safety(P.CALIBRATE, pause=False)},
    P.SWITCH: {
        "confirm": _step("_op_confirm", NEXT),
        **_world(P.SWITCH), **_safety(P.SWITCH, pause=False)},
    P.REST: {
        **_world(P.REST, tick=_step("_rest_tick", P.REST, TRIAL)),
        **_safety(P.REST)},
    P.HOME: {
        **_world(P.HOME, effector=_step("_home_check", P.HOME, P.SCHEDULED, P.SEQ),
                 hit=_step("_stray_in_trial", P.HOME)),
        **_safety(P.HOME)},
    P.SCHEDULED: {
        **_world(P.SCHEDULED, onset=_step("_onset", P.LIT, P.SCHEDULED),
                 hit=_step("_early_hit", P.HOME, P.SCHEDULED)),
        **_safety(P.SCHEDULED)},
    P.LIT: {
        **_world(P.LIT, tick=_step("_lit_tick", P.LIT, P.HOME, P.SCHEDULED),
                 hit=_step("_reaction_hit", P.HOME, P.SCHEDULED, P.REST, NEXT)),
        **_safety(P.LIT)},
    P.SEQ: {
        **_world(P.SEQ, tick=_step("_seq_tick", P.SEQ, P.REST),
                 hit=_step("_seq_hit", P.SEQ, P.REST, NEXT)),
        **_safety(P.SEQ)},
    P.PAUSED: {
        "resume": _step("_op_resume", P.INSTRUCT, P.CALIBRATE, P.SWITCH, TRIAL),
        **_world(P.PAUSED), **_safety(P.PAUSED, pause=False)},
    P.DONE: {},
}
"""(phase, input) -> Step. DONE takes nothing."""

ACCEPTS: dict[Phase, frozenset[str]] = {
    phase: frozenset(name for name in rows if name in OPERATOR) for phase, rows in TABLE.items()}
"""The operator decisions each phase takes (the console's live keys)."""


def markdown() -> str:
    """The table as ENGINE.md shows it: a row per (phase, input)."""
    order = list(Phase)
    lines = ["| phase | input | handler | next phase |", "| --- | --- | --- | --- |"]
    for phase, rows in TABLE.items():
        for name, step in rows.items():
            to = ", ".join(p.value for p in sorted(step.to, key=order.index))
            lines.append(f"| {phase.value} | {name} | `{step.handler}` | {to} |")
    return "\n".join(lines) + "\n"
