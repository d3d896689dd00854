"""One error tree for batak: every exception class batak defines is here.

Library exceptions (serial, database, TOML) are converted where they enter batak,
with ``raise ... from exc``; the CLI turns any ``BatakError`` into one line and a
non-zero exit code (``exit_code``, inherited unless a class sets its own). Messages
say what was expected and what arrived. The tree (``tests/test_errors.py`` holds
it equal to the classes)::

    BatakError              exit 1: base of every error batak raises on purpose
        ConfigError         exit 2: a protocol, rig or subject file is wrong
            InvalidValue        a value's fault, until batak.tomlread names its file and key
        BoardError          exit 3: talking to the target board failed
            BoardNotFound       the board's serial port cannot be opened
            BoardTimeout        no answer within the retry budget
            BoardProtocolError  an answer this host does not understand
                BoardVersionError   incompatible protocol or firmware too old
            BoardNack           the board refused a command (with its error code)
        TeleopError         exit 4: the teleoperation loop cannot run as configured
            ActuatorFault       an actuator reported a hardware error or left its limits
        StoreError          exit 5: the study database is unreachable or inconsistent
            LeaseHeld           another live host holds the subject's lease
            LeaseLost           this host's lease was taken over
        EngineError         exit 6: the protocol engine's state does not allow it
            BlindingError       it would reveal or change the blinded allocation
        ExportError         exit 1: an export asked for something unknown or unwritable
        FitError            exit 1: a study holds too little to fit a population to
        SessionStopped      exit 128 + signal: a signal stopped the session (resumable)
        DemoInterrupted     exit 130: Ctrl-C during ``batak demo``
"""


class BatakError(Exception):
    """Base of every error batak raises on purpose."""

    exit_code = 1


class ConfigError(BatakError):
    """A protocol, rig or subject file is missing, malformed or out of range."""

    exit_code = 2


class InvalidValue(ConfigError):
    """A fault a config file's field or rule finds in a value (``batak.tomlread``): the reader
    adds the file and the key's dotted place (``key``, relative to where it was found)."""

    def __init__(self, message: str, key: str | int | tuple[str | int, ...] = ()) -> None:
        super().__init__(message)
        self.key = key if isinstance(key, tuple) else (key,)

    def __reduce__(self):  # picklable, as every error here is (see BoardNack)
        return (type(self), (str(self), self.key))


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


class ActuatorFault(TeleopError):
    """An actuator reported a hardware error (or left its limits): the section must stop.
    ``joint`` is the actuator's index (0..3), ``name`` its name in the arm (the bus module's
    ``ACTUATOR_NAMES``)."""

    def __init__(self, joint: int, what: str, name: str) -> None:
        self.joint, self.what, self.name = joint, what, name
        super().__init__(f"actuator {joint + 1} ({name}): {what}")

    def __reduce__(self):  # picklable: the loop process's fault reaches the session
        return (type(self), (self.joint, self.what, self.name))


class StoreError(BatakError):
    """The study database is unreachable, locked, inconsistent or from another schema."""

    exit_code = 5


class EngineError(BatakError):
    """The protocol engine was asked for something its state does not allow."""

    exit_code = 6


class BlindingError(EngineError):
    """An action would reveal or change the blinded allocation without an unblinding."""


class LeaseHeld(StoreError):
    """Another live host holds the subject's lease."""


class LeaseLost(StoreError):
    """This host's lease was taken over (it expired while this host did not renew it)."""


class ExportError(BatakError):
    """An export was asked for something unknown or could not be written."""


class FitError(BatakError):
    """``batak sim fit``: the study holds too little to fit a population (no study, too few
    subjects with both sections)."""


class SessionStopped(BatakError):
    """A signal stopped the session; it stays open and resumable."""

    def __init__(self, message: str, signum: int) -> None:
        super().__init__(message)
        self.signum = signum
        self.exit_code = 128 + signum

    def __reduce__(self):  # picklable, as every error here is (see BoardNack)
        return (type(self), (str(self), self.signum))


class DemoInterrupted(BatakError):
    """Ctrl-C during the demo: the usual exit status of a program stopped by SIGINT."""

    exit_code = 130
