"""DYNAMIXEL X-series servos (XM540-W270) on one Protocol 2.0 bus, through ``dynamixel-sdk``.

Per tick: ONE group sync write of the goal positions (operating mode "position": the servo runs
its own position PID with feed-forward on the goal stream at 1 kHz, so the velocity feed-forward
is not sent; profile velocity 0 = no profile) and ONE group sync read of 12 bytes of indirect
data that mirror Hardware Error Status, Bus Watchdog, Present Current, Velocity and Position, so
a hardware error or a watchdog trip is seen within the tick that has it. The status packets are
received one by one with the packet handler's ``rxPacket`` (the group's ``rxPacket`` stops at the
first bad reply and drops the error byte), so one corrupt or missing reply costs only its own
servo's sample, counted.

At ``start``, with torque off: ping each ID (model must be an XM540-W270), write return delay,
operating mode, position and current limits, gains, profile and the indirect addresses, clear the
bus watchdog, and read every one back (a mismatch is an error naming the ID and entry). A
latched hardware error refuses the start: a servo that shut itself down needs a look first.
``enable`` arms the bus watchdog just before torque on.
"""

from __future__ import annotations

import math
import select
from dataclasses import dataclass, field

from batak.errors import InvalidValue, TeleopError
from batak.teleop.actuators import xm540_table as X
from batak.teleop.actuators.bus import BusCounters, actuator_fault

CONFIG_TIMEOUT_MS = 50.0
"""Reply timeout of the transactions outside the tick (configuration, torque on and off): they
are not time-critical, and a slow reply there must not fail a start."""

MAX_MISSED = 50
"""Consecutive ticks without a good reply from one servo before the link gives up on it."""


def _r(lo, hi):
    return {"range": (lo, hi)}


@dataclass(frozen=True)
class BusSettings:
    operating_mode: str = field(default="position", metadata={
        "choices": ("position", "extended_position", "current_based_position")})
    position_p_gain: int = field(default=800, metadata=_r(0, 16383))
    position_i_gain: int = field(default=0, metadata=_r(0, 16383))
    position_d_gain: int = field(default=0, metadata=_r(0, 16383))
    feedforward_1st_gain: int = field(default=0, metadata=_r(0, 16383))
    feedforward_2nd_gain: int = field(default=0, metadata=_r(0, 16383))
    profile_velocity: int = field(default=0, metadata=_r(0, 32767))
    profile_acceleration: int = field(default=0, metadata=_r(0, 32767))
    bus_watchdog_ms: int = field(default=100, metadata=_r(20, 2540))
    reply_timeout_ms: float = field(default=3.0, metadata=_r(0.2, 100.0))
    return_delay_us: int = field(default=0, metadata=_r(0, 508))


@dataclass(frozen=True)
class ActuatorSettings:
    min_angle_deg: float = field(default=-180.0, metadata=_r(-180.0, 180.0))
    max_angle_deg: float = field(default=180.0, metadata=_r(-180.0, 180.0))
    current_limit_a: float = field(default=5.5, metadata=_r(0.0, 5.5))


def _min_below_max(v: dict) -> None:
    if v["min_angle_deg"] >= v["max_angle_deg"]:
        raise InvalidValue(f"must be below max_angle_deg ({v['max_angle_deg']:g}), got "
                           f"{v['min_angle_deg']:g}", "min_angle_deg")


ACTUATOR_CHECKS = (_min_below_max,)
"""The rules between an actuator table's keys (``actuators/config.py`` reads the tables)."""


def open_bus(cfg, rig) -> DynamixelBus:
    return DynamixelBus(cfg)


def _port_class():
    from dynamixel_sdk import PortHandler

    class Port(PortHandler):
        """A PortHandler whose reply timeout is the rig's, not 2 x 16 ms + 2 ms (a U2D2 set to a
        1 ms latency timer answers well within it, and a lost reply must not cost ticks), and
        whose reads wait on the descriptor instead of spinning, so that the wait for a reply
        leaves the CPU to everything else (the emulated servos too)."""

        reply_timeout_ms = 3.0

        def setPacketTimeout(self, packet_length):
            self.packet_start_time = self.getCurrentTime()
            self.packet_timeout = self.tx_time_per_byte * packet_length + self.reply_timeout_ms

        def readPort(self, length):
            if not self.ser.in_waiting:
                left = (self.packet_timeout - self.getTimeSinceStart()) / 1000.0
                if left > 0:
                    select.select([self.ser.fileno()], [], [], min(left, 0.002))
            return self.ser.read(length)

    return Port


class DynamixelBus:
    """The ``ActuatorBus`` for one U2D2 / RS-485 line of XM540-W270 servos."""

    kind = "dynamixel"

    def __init__(self, cfg) -> None:
        self.cfg = cfg
        self.settings: BusSettings = cfg.settings
        self.ids = tuple(a.id for a in cfg.actuators)
        self.joints = tuple(a.joint for a in cfg.actuators)
        self.counters = BusCounters()
        self.angle = [math.nan] * len(self.ids)
        self.velocity = [0.0] * len(self.ids)
        self.current = [0.0] * len(self.ids)
        self.missed = [0] * len(self.ids)
        self.limits = [(X.to_counts(math.radians(a.settings.min_angle_deg)),
                        X.to_counts(math.radians(a.settings.max_angle_deg)))
                       for a in cfg.actuators]
        self.port = self.ph = self.writer = self.reader = None
        self.torque = False

    # ------------------------------------------------------------------ helpers
    def _where(self, k: int) -> str:
        return f"DYNAMIXEL id {self.ids[k]} on {self.cfg.port}"

    def _write(self, k: int, entry, value: int) -> None:
        addr, size, _ = entry
        fn = {1: self.ph.write1ByteTxRx, 2: self.ph.write2ByteTxRx,
              4: self.ph.write4ByteTxRx}[size]
        self._retry(k, f"write of address {addr}",
                    lambda: (None, *fn(self.port, self.ids[k], addr,
                                       int(value) & ((1 << 8 * size) - 1))))

    def _read(self, k: int, entry) -> int:
        addr, size, sign = entry
        fn = {1: self.ph.read1ByteTxRx, 2: self.ph.read2ByteTxRx,
              4: self.ph.read4ByteTxRx}[size]
        value = self._retry(k, f"read of address {addr}",
                            lambda: fn(self.port, self.ids[k], addr))
        return X.signed(value, size) if sign else value

    def _retry(self, k: int, what: str, call, tries: int = 3):
        """A configuration transaction: a lost or garbled reply is retried (counted), twice, each
        waiting up to CONFIG_TIMEOUT_MS."""
        from dynamixel_sdk import COMM_SUCCESS

        tick = self.port.reply_timeout_ms
        self.port.reply_timeout_ms = max(tick, CONFIG_TIMEOUT_MS)
        try:
            for n in range(tries):
                value, res, err = call()
                if res == COMM_SUCCESS or n == tries - 1:
                    break
                self.counters.count("missing" if res == -3001 else "corrupt", self.joints[k],
                                    f"{self._where(k)}: {what}: {self.ph.getTxRxResult(res)}")
        finally:
            self.port.reply_timeout_ms = tick
        self._check(k, res, err, what)
        return value

    def _check(self, k: int, res: int, err: int, what: str) -> None:
        from dynamixel_sdk import COMM_SUCCESS

        if res != COMM_SUCCESS:
            raise TeleopError(f"{self._where(k)}: {what}: {self.ph.getTxRxResult(res)}")
        if err & 0x7F:
            raise TeleopError(f"{self._where(k)}: {what}: {self.ph.getRxPacketError(err)}")

    # ------------------------------------------------------------------ ActuatorBus
    def start(self) -> None:
        import dynamixel_sdk as sdk

        s = self.settings
        port = _port_class()(self.cfg.port)
        port.reply_timeout_ms = s.reply_timeout_ms
        try:
            ok = port.openPort() and port.setBaudRate(self.cfg.baud)
        except Exception as exc:  # pyserial's SerialException / OSError
            raise TeleopError(f"cannot open DYNAMIXEL port {self.cfg.port!r}: {exc}") from exc
        if not ok:
            raise TeleopError(f"cannot open DYNAMIXEL port {self.cfg.port!r} at "
                              f"{self.cfg.baud} baud")
        self.port, self.ph = port, sdk.PacketHandler(2.0)
        for k, ident in enumerate(self.ids):
            try:
                model = self._retry(k, "ping", lambda i=ident: self.ph.ping(port, i))
            except TeleopError as exc:
                raise TeleopError(f"{exc}; check ID, baud and power") from None
            if model != X.MODEL_XM540_W270:
                raise TeleopError(f"{self._where(k)}: model number {model}, not an "
                                  f"XM540-W270 ({X.MODEL_XM540_W270})")
            self._write(k, X.TORQUE_ENABLE, 0)
            hw = self._read(k, X.HARDWARE_ERROR_STATUS)
            if hw:
                raise actuator_fault(self.joints[k], f"{self._where(k)}: "
                                    f"{X.hardware_error_text(hw)} latched at start; find the "
                                    "cause, then power-cycle or reboot the servo")
            for entry, value in self._configuration(k):
                self._write(k, entry, value)
            for entry, value in dict(self._configuration(k)).items():  # the last write wins
                got = self._read(k, entry)
                if got != value:
                    raise TeleopError(f"{self._where(k)}: address {entry[0]} reads back {got}, "
                                      f"wrote {value}")
        self.writer = sdk.GroupSyncWrite(port, self.ph, X.GOAL_POSITION[0], 4)
        self.reader = sdk.GroupSyncRead(port, self.ph, X.INDIRECT_DATA_1, _FEEDBACK_SIZE)
        for ident in self.ids:
            self.writer.addParam(ident, [0, 0, 0, 0])
            self.reader.addParam(ident)
        for _ in range(3):  # the first pose; a reply lost here is retried, not guessed
            self.measure()
            if not any(math.isnan(a) for a in self.angle):
                return
        k = [math.isnan(a) for a in self.angle].index(True)
        raise TeleopError(f"{self._where(k)}: no present position after 3 sync reads")

    def _configuration(self, k: int):
        s, a = self.settings, self.cfg.actuators[k].settings
        lo, hi = self.limits[k]
        out = [(X.RETURN_DELAY_TIME, s.return_delay_us // 2),
               (X.OPERATING_MODE, X.OPERATING_MODES[s.operating_mode]),
               (X.HOMING_OFFSET, 0),
               (X.MIN_POSITION_LIMIT, lo), (X.MAX_POSITION_LIMIT, hi),
               (X.CURRENT_LIMIT, round(a.current_limit_a / X.AMPS_PER_CURRENT)),
               (X.POSITION_P_GAIN, s.position_p_gain), (X.POSITION_I_GAIN, s.position_i_gain),
               (X.POSITION_D_GAIN, s.position_d_gain),
               (X.FEEDFORWARD_1ST_GAIN, s.feedforward_1st_gain),
               (X.FEEDFORWARD_2ND_GAIN, s.feedforward_2nd_gain),
               (X.PROFILE_ACCELERATION, s.profile_acceleration),
               (X.PROFILE_VELOCITY, s.profile_velocity),
               (X.BUS_WATCHDOG, 0)]  # clears an old trip; armed by enable()
        n = 0
        for addr, size, _ in X.FEEDBACK_ORDER:
            for b in range(size):
                out.append(((X.INDIRECT_ADDRESS_1 + 2 * n, 2, False), addr + b))
                n += 1
        return out

    def measure(self):
        import dynamixel_sdk as sdk

        c = self.counters
        c.transactions += 1
        res = self.reader.txPacket()
        got = [False] * len(self.ids)
        bad: set[int] = set()
        if res == sdk.COMM_SUCCESS:
            for _ in self.ids:
                pkt, res = self.ph.rxPacket(self.port, False)
                if res == sdk.COMM_RX_TIMEOUT:
                    break
                ident = pkt[4] if len(pkt) > 4 else None
                k = self.ids.index(ident) if ident in self.ids else None
                if res != sdk.COMM_SUCCESS or k is None or len(pkt) < 11 + _FEEDBACK_SIZE:
                    who = f"id {ident}" if k is None else self._where(k)
                    if k is not None:
                        bad.add(k)
                    c.count("corrupt", None if k is None else self.joints[k],
                            f"{who}: corrupt status packet")
                    continue
                self._take(k, pkt[8], bytes(pkt[9:9 + _FEEDBACK_SIZE]))
                got[k] = True
        else:
            c.last_error = f"sync read failed: {self.ph.getTxRxResult(res)}"
        for k, ok in enumerate(got):
            if ok:
                self.missed[k] = 0
                continue
            self.missed[k] += 1
            if k not in bad:
                c.count("missing", self.joints[k], f"{self._where(k)}: no status packet")
            if self.missed[k] >= MAX_MISSED:
                raise actuator_fault(self.joints[k], f"{self._where(k)}: no good reply for "
                                    f"{MAX_MISSED} ticks")
        return tuple(self.angle), tuple(self.velocity)

    def _take(self, k: int, error: int, data: bytes) -> None:
        hw, wd = data[0], X.signed(data[1], 1)
        if hw or error & 0x80:
            self.counters.count("hardware_errors", self.joints[k],
                                f"{self._where(k)}: {X.hardware_error_text(hw)}")
            self.torque = False
            raise actuator_fault(self.joints[k], f"{self._where(k)}: "
                                f"{X.hardware_error_text(hw)} (the servo shut its torque off)")
        if wd < 0:
            raise actuator_fault(self.joints[k], f"{self._where(k)}: bus watchdog tripped: the "
                                "servo heard nothing for over "
                                f"{self.settings.bus_watchdog_ms} ms and holds its pose")
        cur = X.signed(int.from_bytes(data[2:4], "little"), 2)
        vel = X.signed(int.from_bytes(data[4:8], "little"), 4)
        pos = X.signed(int.from_bytes(data[8:12], "little"), 4)
        self.angle[k] = X.from_counts(pos)
        self.velocity[k] = vel * X.RAD_S_PER_VELOCITY
        self.current[k] = cur * X.AMPS_PER_CURRENT

    def command(self, angle, velocity) -> None:
        import dynamixel_sdk as sdk

        for k, ident in enumerate(self.ids):
            lo, hi = self.limits[k]
            counts = min(max(X.to_counts(angle[k]), lo), hi)
            self.writer.changeParam(ident, list((counts & 0xFFFFFFFF).to_bytes(4, "little")))
        res = self.writer.txPacket()
        if res != sdk.COMM_SUCCESS:
            self.counters.last_error = f"sync write failed: {self.ph.getTxRxResult(res)}"

    def enable(self) -> None:
        """Arm the bus watchdog, then torque on: from here the loop's ticks keep it fed (armed
        at start, a slow start of another bus could trip it before the first tick)."""
        wd = max(1, round(self.settings.bus_watchdog_ms / 20))
        for k in range(len(self.ids)):
            self._write(k, X.BUS_WATCHDOG, wd)
            if self._read(k, X.BUS_WATCHDOG) != wd:
                raise TeleopError(f"{self._where(k)}: the bus watchdog does not read back {wd}")
        for k in range(len(self.ids)):
            self._write(k, X.TORQUE_ENABLE, 1)
        self.torque = True

    def disable(self) -> None:
        if self.port is None:
            return
        errors = []
        for k in range(len(self.ids)):
            try:
                self._write(k, X.TORQUE_ENABLE, 0)
            except TeleopError as exc:  # try every servo before saying so
                errors.append(str(exc))
        self.torque = False
        if errors:
            raise TeleopError("; ".join(errors))

    def close(self) -> None:
        if self.port is None:
            return
        try:
            self.disable()
        finally:
            self.port.closePort()
            self.port = None


_FEEDBACK_SIZE = sum(size for _, size, _ in X.FEEDBACK_ORDER)
