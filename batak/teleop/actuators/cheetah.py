"""MIT-Cheetah-type proprioceptive actuators over CAN, through python-can (issue 19).

The paper's shoulder pitch and elbow are such actuators. Their motor controllers (the Mini
Cheetah's and the many firmwares that copied its CAN interface) run the actuator-space PD of eq. 9
themselves, tau = kp (p_des - p) + kd (v_des - v) + t_ff, with kp and kd sent in every command, so
batak sends the rig's ``[robot.control]`` gains as kp/kd and no feed-forward torque.

The frames (standard 11-bit ids; every multi-bit field big-endian, packed across byte edges):

* host -> actuator ``id``, 8 bytes: position 16 bits | velocity 12 | kp 12 | kd 12 | torque 12.
* actuator -> host ``host_id``, 6 bytes: id 8 | position 16 | velocity 12 | torque 12 (the original
  firmware reports torque over the torque range; firmwares that report current scale it alike).
* special frames: ``FF FF FF FF FF FF FF FC`` enters motor mode (torque on), ``...FD`` exits it,
  ``...FE`` makes the present position zero. The actuator answers every frame with a reply.

Each field is an unsigned integer spanning a range that differs between firmwares (``Ranges``):
position in [-p_max, p_max], velocity [-v_max, v_max], kp [0, kp_max], kd [0, kd_max], torque
[-t_max, t_max]. Values outside are clipped (and counted by the bus); the codec rounds to the
nearest step, so a round trip is exact to half a step. A command is never packed into a special
frame's bytes (all fields at their maximum): its torque is lowered by one step instead.

The codec (``pack_command`` ... ``unpack_reply``) is pure; ``CheetahBus`` is the thin adapter
that implements ``batak.teleop.actuators.bus.ActuatorBus`` over a ``can.BusABC``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

from batak.errors import ConfigError, InvalidValue, TeleopError
from batak.teleop.actuators.bus import BusCounters, actuator_fault
from batak.tomlread import fault

ENTER_MOTOR_MODE = bytes([0xFF] * 7 + [0xFC])
EXIT_MOTOR_MODE = bytes([0xFF] * 7 + [0xFD])
ZERO_POSITION = bytes([0xFF] * 7 + [0xFE])
SPECIAL_FRAMES = {ENTER_MOTOR_MODE: "enter", EXIT_MOTOR_MODE: "exit", ZERO_POSITION: "zero"}

COMMAND_LEN = 8
REPLY_LEN = 6
START_REPLY_S = 0.5
"""How long ``start`` waits for every actuator's first answer (not in the loop: no hurry)."""


# ------------------------------------------------------------------------------------ settings
@dataclass(frozen=True)
class ActuatorSettings:
    """One actuator's field ranges (the rig file's per-actuator keys; defaults: the original
    Mini Cheetah firmware). Check them against the controller's firmware before powering on."""

    p_max: float = field(default=12.5, metadata={"range": (0.1, 1000.0)})
    v_max: float = field(default=65.0, metadata={"range": (0.1, 10000.0)})
    kp_max: float = field(default=500.0, metadata={"range": (0.1, 100000.0)})
    kd_max: float = field(default=5.0, metadata={"range": (0.01, 10000.0)})
    t_max: float = field(default=18.0, metadata={"range": (0.1, 10000.0)})


Ranges = ActuatorSettings
"""The codec's name for them."""


@dataclass(frozen=True)
class BusSettings:
    """A Cheetah bus's own rig-file keys. ``command_timeout_ms`` is what the controllers' CAN
    timeout is set to (the original firmware takes it over its serial menu, not over CAN), so it
    is required: the emulator models it and the report can say how long a dead host drives."""

    command_timeout_ms: float = field(metadata={"range": (1.0, 1000.0)})
    reply_timeout_ms: float = field(default=0.8, metadata={"range": (0.05, 1000.0)})
    host_id: int = field(default=0, metadata={"range": (0, 0x7FF)})
    udp_port: int = field(default=0, metadata={"range": (0, 65535)})
    """python-can's udp_multicast interface only (an emulated rig's line between processes):
    its UDP port, 0 for python-can's default; rigs emulated side by side need their own."""


def _not_the_host(v: dict) -> None:
    for k, a in enumerate(v["actuator"]):
        if a.id == v["host_id"]:
            raise InvalidValue(f"id {a.id} is the host's (host_id)", ("actuator", k, "id"))


BUS_CHECKS = (_not_the_host,)
LINE_SETTINGS = ("udp_port",)
"""The bus settings that are part of its line (``config.one_line_each``): two emulated buses
on udp_multicast share the interface and channel, each on a UDP port of its own."""
"""The rules between a bus table's keys (``actuators/config.py`` reads the tables)."""


@dataclass(frozen=True)
class CheetahMotor:
    joint: int          # actuator index 0..3 (ACTUATOR_NAMES order)
    can_id: int
    ranges: Ranges = field(default_factory=Ranges)
    kp: float = 0.0     # eq. 9's actuator-space gains for this actuator (N m/rad, N m s/rad)
    kd: float = 0.0


@dataclass(frozen=True)
class CheetahConfig:
    """One CAN line of Cheetah-type actuators. ``options`` go to ``can.Bus`` as they are (e.g. a
    ``port`` for python-can's udp_multicast interface)."""

    interface: str
    channel: str
    motors: tuple[CheetahMotor, ...]
    command_timeout_s: float
    bitrate: int = 1_000_000
    reply_timeout_s: float = 0.0008
    host_id: int = 0
    options: tuple[tuple[str, object], ...] = ()

    def __post_init__(self) -> None:
        ids = [m.can_id for m in self.motors]
        if not self.motors or len(set(ids)) != len(ids) or self.host_id in ids:
            raise ConfigError(f"cheetah bus {self.where}: actuator ids {ids} must be distinct, "
                              f"at least one, and none the host's id {self.host_id}")
        for m in self.motors:
            if not 0 <= m.kp <= m.ranges.kp_max or not 0 <= m.kd <= m.ranges.kd_max:
                raise ConfigError(f"cheetah bus {self.where}: actuator id {m.can_id}: gains kp "
                                  f"{m.kp}, kd {m.kd} outside [0, {m.ranges.kp_max}], "
                                  f"[0, {m.ranges.kd_max}]")

    @property
    def where(self) -> str:
        return f"{self.interface}:{self.channel}"

    @property
    def joints(self) -> tuple[int, ...]:
        return tuple(m.joint for m in self.motors)


# --------------------------------------------------------------------------------------- codec
def to_uint(x: float, lo: float, hi: float, bits: int) -> int:
    """x in [lo, hi] (clipped) -> the nearest of 2**bits steps."""
    if not math.isfinite(x):
        raise TeleopError(f"cheetah codec: cannot pack a non-finite value {x!r}")
    top = (1 << bits) - 1
    u = round((min(max(x, lo), hi) - lo) * top / (hi - lo))
    return min(max(u, 0), top)


def from_uint(u: int, lo: float, hi: float, bits: int) -> float:
    return lo + u * (hi - lo) / ((1 << bits) - 1)


def pack_command(r: Ranges, p: float, v: float, kp: float, kd: float, t: float) -> bytes:
    """The 8-byte command frame's data (see the module docstring)."""
    pi = to_uint(p, -r.p_max, r.p_max, 16)
    vi = to_uint(v, -r.v_max, r.v_max, 12)
    kpi = to_uint(kp, 0.0, r.kp_max, 12)
    kdi = to_uint(kd, 0.0, r.kd_max, 12)
    ti = to_uint(t, -r.t_max, r.t_max, 12)
    if pi == 0xFFFF and vi == kpi == kdi == 0xFFF and ti >= 0xFFC:
        ti = 0xFFB  # never a special frame
    return bytes((pi >> 8, pi & 0xFF, vi >> 4, ((vi & 0xF) << 4) | (kpi >> 8), kpi & 0xFF,
                  kdi >> 4, ((kdi & 0xF) << 4) | (ti >> 8), ti & 0xFF))


def unpack_command(r: Ranges, d: bytes) -> tuple[float, float, float, float, float]:
    """(p, v, kp, kd, t) from an 8-byte command (the actuator's side)."""
    pi = (d[0] << 8) | d[1]
    vi = (d[2] << 4) | (d[3] >> 4)
    kpi = ((d[3] & 0xF) << 8) | d[4]
    kdi = (d[5] << 4) | (d[6] >> 4)
    ti = ((d[6] & 0xF) << 8) | d[7]
    return (from_uint(pi, -r.p_max, r.p_max, 16), from_uint(vi, -r.v_max, r.v_max, 12),
            from_uint(kpi, 0.0, r.kp_max, 12), from_uint(kdi, 0.0, r.kd_max, 12),
            from_uint(ti, -r.t_max, r.t_max, 12))


def pack_reply(r: Ranges, motor_id: int, p: float, v: float, t: float) -> bytes:
    """The 6-byte reply frame's data (the actuator's side)."""
    pi = to_uint(p, -r.p_max, r.p_max, 16)
    vi = to_uint(v, -r.v_max, r.v_max, 12)
    ti = to_uint(t, -r.t_max, r.t_max, 12)
    return bytes((motor_id & 0xFF, pi >> 8, pi & 0xFF, vi >> 4, ((vi & 0xF) << 4) | (ti >> 8),
                  ti & 0xFF))


def reply_id(d: bytes) -> int:
    return d[0]


def unpack_reply(r: Ranges, d: bytes) -> tuple[float, float, float]:
    """(p, v, t) from a 6-byte reply whose id byte the caller has checked."""
    pi = (d[1] << 8) | d[2]
    vi = (d[3] << 4) | (d[4] >> 4)
    ti = ((d[4] & 0xF) << 8) | d[5]
    return (from_uint(pi, -r.p_max, r.p_max, 16), from_uint(vi, -r.v_max, r.v_max, 12),
            from_uint(ti, -r.t_max, r.t_max, 12))


def clips(r: Ranges, p: float, v: float) -> bool:
    """Whether a command's position or velocity lies outside what the frame can carry."""
    return not (-r.p_max <= p <= r.p_max and -r.v_max <= v <= r.v_max)


# ----------------------------------------------------------------------------------------- bus
def open_can(config: CheetahConfig):
    """A python-can bus for ``config``; python-can's errors become one TeleopError line."""
    import can

    try:
        return can.Bus(interface=config.interface, channel=config.channel,
                       bitrate=config.bitrate, **dict(config.options))
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise TeleopError(f"cheetah bus {config.where}: cannot open the CAN interface: "
                          f"{exc}") from exc


class CheetahBus:
    """``ActuatorBus`` over one CAN line of Cheetah-type actuators.

    Each ``command`` sends one frame per actuator; each frame is answered by one reply, which
    ``measure`` waits for (up to ``reply_timeout_s``, wall time: replies come from hardware).
    A reply that does not come is counted ``missing``; one of the wrong length, or for the host
    but naming an actuator not on this bus, ``corrupt``; frames for other nodes are not ours and
    are skipped. Either way the last good state stands.
    """

    kind = "cheetah"

    def __init__(self, config: CheetahConfig, can_bus=None) -> None:
        self.config = config
        self.joints = config.joints
        self.counters = BusCounters()
        self.can = can_bus
        self._own_can = can_bus is None
        n = len(config.motors)
        self._slot = {m.can_id: k for k, m in enumerate(config.motors)}
        self.angle = [math.nan] * n
        self.velocity = [math.nan] * n
        self.torque = [math.nan] * n
        self.replies = [0] * n
        self._waiting = [0] * n      # frames sent and not yet answered, per actuator
        self._last_cmd = None        # (angle, velocity) as last commanded
        self.motor_mode = False
        self.clipped = 0             # commands whose position or velocity the frame clipped
        self.send_errors = 0
        self.last_corrupt = ""       # counters.last_error is often the missing reply it caused
        self.notices: list[str] = []

    # ------------------------------------------------------------------ frames
    def _send(self, k: int, data: bytes) -> None:
        import can

        m = self.config.motors[k]
        msg = can.Message(arbitration_id=m.can_id, data=data, is_extended_id=False)
        try:
            self.can.send(msg, timeout=self.config.reply_timeout_s)
        except can.CanError as exc:  # a full transmit queue must not stall the loop
            self.send_errors += 1
            self.counters.last_error = f"actuator {m.joint + 1} (id {m.can_id}): send failed: {exc}"
            return
        self._waiting[k] += 1
        self.counters.transactions += 1

    def _take(self, msg) -> None:
        if msg.arbitration_id != self.config.host_id or msg.is_extended_id:
            return  # another node's frame (or our own, on a bus that echoes): not a reply
        d = bytes(msg.data)
        k = self._slot.get(d[0]) if len(d) == REPLY_LEN else None
        if k is None:
            what = (f"reply of {len(d)} bytes (expected {REPLY_LEN})" if len(d) != REPLY_LEN
                    else f"reply from id {d[0]}, not on this bus")
            self.last_corrupt = f"cheetah bus {self.config.where}: {what}"
            self.counters.count("corrupt", None, self.last_corrupt)
            return
        m = self.config.motors[k]
        p, v, t = unpack_reply(m.ranges, d)
        self.angle[k], self.velocity[k], self.torque[k] = p, v, t
        self.replies[k] += 1
        self._waiting[k] = max(0, self._waiting[k] - 1)

    def _collect(self, wait_s: float | None = None) -> None:
        """Take replies until every sent frame is answered or the reply timeout passes."""
        import can

        deadline = time.perf_counter() + (self.config.reply_timeout_s if wait_s is None
                                          else wait_s)
        try:
            while True:
                left = deadline - time.perf_counter() if any(self._waiting) else 0.0
                msg = self.can.recv(timeout=max(left, 0.0))
                if msg is None:
                    break
                self._take(msg)
        except can.CanError as exc:
            raise TeleopError(f"cheetah bus {self.config.where}: receive failed: {exc}") from exc
        for k, w in enumerate(self._waiting):
            if w:
                m = self.config.motors[k]
                self.counters.count("missing", m.joint, f"actuator {m.joint + 1} (id "
                                    f"{m.can_id}): {w} repl{'y' if w == 1 else 'ies'} missing")
                self._waiting[k] = 0

    def _special(self, data: bytes) -> None:
        for k in range(len(self.config.motors)):
            self._send(k, data)

    # ------------------------------------------------------------------ ActuatorBus
    def start(self) -> None:
        """Open the line and ask every actuator where it is with an exit-motor-mode frame
        (torque off, and answered with the state): no torque until ``enable``."""
        if self.can is None:
            self.can = open_can(self.config)
        self._special(EXIT_MOTOR_MODE)
        self._collect(max(self.config.reply_timeout_s, START_REPLY_S))
        silent = [m for k, m in enumerate(self.config.motors) if not self.replies[k]]
        if silent:
            raise TeleopError(f"cheetah bus {self.config.where}: no reply from "
                              + ", ".join(f"actuator {m.joint + 1} (id {m.can_id})"
                                          for m in silent)
                              + " (wiring, power, id, bitrate?)")

    def measure(self):
        self._collect()
        for k, m in enumerate(self.config.motors):
            if self.replies[k] and abs(self.angle[k]) >= m.ranges.p_max * (1 - 1e-9):
                raise actuator_fault(m.joint, f"position at the end of the frame's range "
                                    f"(+-{m.ranges.p_max} rad, id {m.can_id}): the actuator is "
                                    "beyond what it can report (zero it, or raise p_max)")
        return tuple(self.angle), tuple(self.velocity)

    def command(self, angle, velocity) -> None:
        self._collect()  # answers that came after the last wait: the newest state, not missing
        self._last_cmd = (tuple(angle), tuple(velocity))
        for k, m in enumerate(self.config.motors):
            r = m.ranges
            if clips(r, angle[k], velocity[k]):
                self.clipped += 1
            self._send(k, pack_command(r, angle[k], velocity[k], m.kp, m.kd, 0.0))

    def enable(self) -> None:
        """Enter motor mode, then repeat the last command so that each actuator holds it."""
        self._special(ENTER_MOTOR_MODE)
        self.motor_mode = True
        self.notices.append(f"cheetah bus {self.config.where}: motor mode entered")
        if self._last_cmd is not None:
            self.command(*self._last_cmd)

    def disable(self) -> None:
        """Exit motor mode on every actuator and wait for their answers (a missing one is
        counted); in any state, a no-op only on a line never opened."""
        if self.can is None:
            return
        self._special(EXIT_MOTOR_MODE)
        self._collect()
        if self.motor_mode:
            self.notices.append(f"cheetah bus {self.config.where}: motor mode exited")
        self.motor_mode = False

    def zero(self) -> None:
        """Make every actuator's present position its zero (setup only: torque must be off)."""
        if self.motor_mode:
            raise TeleopError(f"cheetah bus {self.config.where}: zeroing needs motor mode off")
        self._special(ZERO_POSITION)
        self._collect()

    def close(self) -> None:
        try:
            self.disable()
        finally:
            if self.can is not None and self._own_can:
                self.can.shutdown()
            self.can = None

    def health(self) -> dict:
        return {**self.counters.as_dict(), "clipped": self.clipped,
                "send_errors": self.send_errors, "motor_mode": self.motor_mode}


# ------------------------------------------------------------------------------ from the rig
def config_from_bus(cfg, rig) -> CheetahConfig:
    """A ``CheetahConfig`` from the rig file's ``BusConfig`` (``actuators/config.py``) and the
    rig's gains; a gain or joint range the frames cannot carry is a ConfigError naming the key
    (tomlread's wording: it is a rule across the rig's tables, checked when the bus opens)."""
    s = cfg.settings
    motors = []
    for k, a in enumerate(cfg.actuators, 1):
        key = f"{cfg.key}.actuator[{k}]."
        r = a.settings
        kp, kd = rig.gains.kp[a.joint], rig.gains.kd[a.joint]
        for name, gain, top in (("kp_max", kp, r.kp_max), ("kd_max", kd, r.kd_max)):
            if gain > top:
                raise fault(cfg.path, key + name, f"the rig's gain {name[:2]} = {gain} for "
                            f"actuator {a.joint + 1} exceeds {name} = {top}")
        need = _angle_span(rig, a)
        if need >= r.p_max:
            raise fault(cfg.path, key + "p_max", f"the joint limits need positions up to "
                        f"{need:.3f} rad on actuator {a.joint + 1}, beyond p_max = {r.p_max}")
        motors.append(CheetahMotor(a.joint, a.id, r, kp, kd))
    options = (("port", s.udp_port),) if s.udp_port else ()
    return CheetahConfig(cfg.interface, cfg.channel, tuple(motors), s.command_timeout_ms / 1000.0,
                         cfg.bitrate, s.reply_timeout_ms / 1000.0, s.host_id, options)


def _angle_span(rig, a) -> float:
    """The largest |actuator angle| the rig's joint limits allow for actuator ``a``."""
    import itertools

    lo, hi = rig.safety.joint_min, rig.safety.joint_max
    tr = rig.transmission
    return max(abs(a.direction * (tr.phi_from_theta(c)[a.joint] - a.offset))
               for c in itertools.product(*zip(lo, hi, strict=True)))


def open_bus(cfg, rig) -> CheetahBus:
    """The ``config.py`` entry point: a CheetahBus for one ``[[robot.bus]]`` table."""
    return CheetahBus(config_from_bus(cfg, rig))
