"""One error tree for batak.

Library exceptions (serial, database, TOML) are converted where they enter batak,
with ``raise ... from exc``; the CLI turns any ``BatakError`` into one line and a
non-zero exit code. Messages say what was expected and what arrived.
"""


class BatakError(Exception):
    """Base of every error batak raises on purpose."""

    exit_code = 1


class ConfigError(BatakError):
    """A protocol, rig or subject file is missing, malformed or out of range."""

    exit_code = 2


class BoardError(BatakError):
    """Talking to the target board failed."""

    exit_code = 3


class BoardNotFound(BoardError):
    """The serial port named for the board cannot be opened."""


class BoardTimeout(BoardError):
    """The board did not answer a command within its retry budget."""


class BoardProtocolError(BoardError):
    """The board answered, but not in a way this host understands."""


class BoardVersionError(BoardProtocolError):
    """The board speaks an incompatible protocol or runs firmware that is too old."""


class BoardNack(BoardError):
    """The board refused a command (a NACK with an error code)."""

    def __init__(self, message: str, code: int) -> None:
        super().__init__(message)
        self.code = code

    def __reduce__(self):  # picklable (a demo worker's error reaches the parent process)
        return (type(self), (str(self), self.code))


class TeleopError(BatakError):
    """The teleoperation loop cannot run as configured."""

    exit_code = 4


class StoreError(BatakError):
    """The study database is unreachable, locked, inconsistent or from another schema."""

    exit_code = 5


class EngineError(BatakError):
    """The protocol engine was asked for something its state does not allow."""

    exit_code = 6


class BlindingError(EngineError):
    """An action would reveal or change the blinded allocation without an unblinding."""
