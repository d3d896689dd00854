"""What goes into the engine and what comes out: plain frozen dataclasses.

Inputs are board events (board times in unwrapped microseconds), end-effector
positions, operator decisions and clock ticks (host seconds). Outputs are actions
for the edges to carry out in order: board commands, records for the store,
prompts for the operator, and mapping switches for the teleop loop (by code only).
"""

from __future__ import annotations

from dataclasses import dataclass

from batak.board import messages as m

# ------------------------------------------------------------------------ inputs


@dataclass(frozen=True, slots=True)
class Onset:
    target: str
    board_us: int


@dataclass(frozen=True, slots=True)
class Hit:
    target: str
    source: str  # 'button' | 'proximity'
    board_us: int


@dataclass(frozen=True, slots=True)
class Fault:
    code: str
    target: str | None
    board_us: int | None


@dataclass(frozen=True, slots=True)
class BoardReset:
    """The board rebooted and the client restored it (LEDs, arming, proximity distances);
    ``detected_by`` says how the reset showed, ``offset_us`` where its new clock starts."""

    boot_count: int
    detected_by: str
    offset_us: int


@dataclass(frozen=True, slots=True)
class Effector:
    """The striking end-effector (fist or robot) at ``host_t``, metres in the shoulder frame."""

    position: tuple[float, float, float]
    host_t: float


@dataclass(frozen=True, slots=True)
class Tick:
    host_t: float


@dataclass(frozen=True, slots=True)
class Operator:
    """An operator decision: 'ack' (instructions given), 'confirm' (mapping switched,
    with its code), 'pause', 'resume', 'estop', 'abort'."""

    kind: str
    code: str | None = None


Input = Onset | Hit | Fault | BoardReset | Effector | Tick | Operator

# ----------------------------------------------------------------------- outputs


@dataclass(frozen=True, slots=True)
class Board:
    """Send this command to the board (and wait for its ACK) before the next action."""

    msg: m.Message


@dataclass(frozen=True, slots=True)
class Prompt:
    """Show the operator a line; ``wait`` names the Operator kind the engine now awaits."""

    text: str
    wait: str | None = None
    code: str | None = None


@dataclass(frozen=True, slots=True)
class SwitchMapping:
    """Put the teleop loop on the mapping this code stands for (resolved at the edge)."""

    code: str


@dataclass(frozen=True, slots=True)
class RobotStop:
    """Engage (True) or release (False) the teleop loop's e-stop."""

    engaged: bool


@dataclass(frozen=True, slots=True)
class RecordInstruction:
    key: str
    text: str


@dataclass(frozen=True, slots=True)
class RecordCalibration:
    target: str
    position: tuple[float, float, float]
    proximity_mm: int


@dataclass(frozen=True, slots=True)
class StartPart:
    index: int
    mapping_code: str | None


@dataclass(frozen=True, slots=True)
class StartTest:
    name: str
    index: int


@dataclass(frozen=True, slots=True)
class StartTrial:
    number: int


@dataclass(frozen=True, slots=True)
class RecordStimulus:
    index: int
    target: str
    planned_delay_us: int | None
    onset_board_us: int | None


@dataclass(frozen=True, slots=True)
class RecordHit:
    index: int
    target: str
    source: str | None
    board_us: int | None
    rt_us: int | None
    flag: str | None
    stimulus_index: int | None


@dataclass(frozen=True, slots=True)
class EndTrial:
    complete: bool
    reason: str | None
    mean_ms: float | None


@dataclass(frozen=True, slots=True)
class RecordEvent:
    kind: str
    detail: dict


@dataclass(frozen=True, slots=True)
class Finished:
    status: str  # 'complete' | 'aborted'


Action = (Board | Prompt | SwitchMapping | RobotStop | RecordInstruction | RecordCalibration
          | StartPart | StartTest | StartTrial | RecordStimulus | RecordHit | EndTrial
          | RecordEvent | Finished)
