"""``[[robot.bus]]`` tables of a rig file -> frozen ``BusConfig`` (which actuator is where).

One table per bus::

    [[robot.bus]]
    kind = "dynamixel"            # a key of KINDS
    port = "/dev/ttyUSB0"         # serial kinds: device path and baud rate
    baud = 4000000
    # interface = "socketcan"     # CAN kinds: python-can interface and channel (and bitrate)
    # channel = "can0"
    # ... any other key is the kind's own (its module's ``BusSettings`` fields)
    [[robot.bus.actuator]]
    joint = "differential A"      # or 1..4: ACTUATOR_NAMES order
    id = 1                        # DYNAMIXEL ID / CAN id
    direction = 1                 # phi = direction * actuator angle + offset
    offset_deg = 0.0
    # ... any other key is the kind's own (its module's ``ActuatorSettings`` fields)

A kind is a module (``KINDS``) with two frozen dataclasses, ``BusSettings`` and
``ActuatorSettings``, whose fields (int, float, str, bool; a default makes a key optional;
``metadata={"range": (lo, hi)}`` or ``{"choices": (...)}`` bounds it) say which extra keys its
tables take, and ``open_bus(cfg: BusConfig, rig) -> ActuatorBus``. Every error is a ConfigError
naming the file and the key; the four actuators must each be on exactly one bus.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
from dataclasses import dataclass

from batak.errors import ConfigError
from batak.teleop.actuators.bus import ACTUATOR_NAMES
from batak.tomlread import Field

KINDS = {
    "dynamixel": "batak.teleop.actuators.dynamixel",
    "cheetah": "batak.teleop.actuators.cheetah",
}
"""Bus kind -> module implementing it."""

@dataclass(frozen=True)
class _BusTables(Field):
    """The rig schema's ``robot.bus``: the raw tables, handed to ``parse_buses`` (which checks
    them with each kind's own dataclasses; moving that onto tomlread's kinds is to come)."""

    default: object = None

    def kind(self) -> str:
        return "[[robot.bus]] tables"

    def check(self, value):
        return value


BUS_TABLES = _BusTables()

BUS_KEYS = ("kind", "port", "baud", "interface", "channel", "bitrate", "actuator")
ACTUATOR_KEYS = ("joint", "id", "direction", "offset_deg")


@dataclass(frozen=True)
class ActuatorConfig:
    joint: int          # 0..3, ACTUATOR_NAMES order
    id: int
    direction: float    # +1 or -1
    offset: float       # rad
    settings: object    # the kind's ActuatorSettings


@dataclass(frozen=True)
class BusConfig:
    kind: str
    key: str            # "robot.bus[1]": for messages
    path: str           # the rig file: for messages
    port: str | None
    baud: int | None
    interface: str | None
    channel: str | None
    bitrate: int | None
    actuators: tuple[ActuatorConfig, ...]
    settings: object    # the kind's BusSettings

    @property
    def joints(self) -> tuple[int, ...]:
        return tuple(a.joint for a in self.actuators)

    @property
    def where(self) -> str:
        """Where the bus is, for a message: port or interface:channel."""
        return self.port if self.port is not None else f"{self.interface}:{self.channel}"


def kind_module(kind: str):
    return importlib.import_module(KINDS[kind])


def _fail(path: str, key: str, expected: str, got) -> ConfigError:
    return ConfigError(f"{path}: key {key}: expected {expected}, got {got!r}")


def _number(path, key, v, lo=-math.inf, hi=math.inf, integer=False):
    if (isinstance(v, bool) or not isinstance(v, int if integer else (int, float))
            or not math.isfinite(v) or not lo <= v <= hi):
        raise _fail(path, key, f"{'an integer' if integer else 'a number'} in [{lo}, {hi}]", v)
    return int(v) if integer else float(v)


def _string(path, key, v):
    if not isinstance(v, str) or not v:
        raise _fail(path, key, "a non-empty string", v)
    return v


def parse_settings(cls, table: dict, path: str, prefix: str, skip=()):
    """The keys of ``table`` not in ``skip`` as an instance of the frozen dataclass ``cls``."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    extra = sorted(set(table) - set(fields) - set(skip))
    if extra:
        raise ConfigError(f"{path}: key {prefix}{extra[0]}: not a known key; allowed: "
                          f"{', '.join(sorted(set(fields) | set(skip)))}")
    values = {}
    for name, f in fields.items():
        key = prefix + name
        if name not in table:
            if (f.default is dataclasses.MISSING
                    and f.default_factory is dataclasses.MISSING):
                raise ConfigError(f"{path}: key {key}: missing")
            continue
        v = table[name]
        kind = f.type if isinstance(f.type, str) else f.type.__name__
        if kind == "bool":
            if not isinstance(v, bool):
                raise _fail(path, key, "true or false", v)
        elif kind in ("int", "float"):
            lo, hi = f.metadata.get("range", (-math.inf, math.inf))
            v = _number(path, key, v, lo, hi, integer=kind == "int")
        elif kind == "str":
            v = _string(path, key, v)
        else:
            raise ConfigError(f"{path}: key {key}: a setting of type {kind} is not supported")
        choices = f.metadata.get("choices")
        if choices is not None and v not in choices:
            raise _fail(path, key, f"one of {list(choices)}", v)
        values[name] = v
    return cls(**values)


def _joint(path: str, key: str, v) -> int:
    if isinstance(v, str):
        names = [n.lower() for n in ACTUATOR_NAMES]
        if v.lower() in names:
            return names.index(v.lower())
        raise _fail(path, key, f"one of {list(ACTUATOR_NAMES)} or 1..4", v)
    return _number(path, key, v, 1, 4, integer=True) - 1


def parse_buses(tables, path: str) -> tuple[BusConfig, ...]:
    """The ``[[robot.bus]]`` tables (a list of dicts, or None: no buses) of rig file ``path``."""
    if tables is None:
        return ()
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise _fail(path, "robot.bus", "[[robot.bus]] tables", tables)
    out, owner = [], {}
    for n, t in enumerate(tables, 1):
        pre = f"robot.bus[{n}]."
        kind = t.get("kind")
        if kind not in KINDS:
            raise _fail(path, pre + "kind", f"one of {sorted(KINDS)}", kind)
        try:
            mod = kind_module(kind)
        except ImportError as exc:
            raise ConfigError(f"{path}: key {pre}kind: {kind!r} buses are not available in "
                              f"this installation ({exc})") from exc
        settings = parse_settings(mod.BusSettings, t, path, pre, skip=BUS_KEYS)
        port = _string(path, pre + "port", t["port"]) if "port" in t else None
        baud = _number(path, pre + "baud", t["baud"], 9600, 10_000_000, True) \
            if "baud" in t else None
        iface = _string(path, pre + "interface", t["interface"]) if "interface" in t else None
        chan = _string(path, pre + "channel", t["channel"]) if "channel" in t else None
        bitrate = _number(path, pre + "bitrate", t["bitrate"], 10_000, 8_000_000, True) \
            if "bitrate" in t else None
        if port is None and chan is None:
            raise ConfigError(f"{path}: key {pre}port: a bus needs a port (serial) or an "
                              "interface and channel (CAN)")
        acts = t.get("actuator")
        if not isinstance(acts, list) or not acts or not all(isinstance(a, dict) for a in acts):
            raise _fail(path, pre + "actuator", "one or more [[robot.bus.actuator]] tables",
                        acts)
        actuators, ids = [], set()
        for k, a in enumerate(acts, 1):
            ap = f"{pre}actuator[{k}]."
            for req in ("joint", "id"):
                if req not in a:
                    raise ConfigError(f"{path}: key {ap}{req}: missing")
            j = _joint(path, ap + "joint", a["joint"])
            if j in owner:
                raise ConfigError(f"{path}: key {ap}joint: actuator {j + 1} "
                                  f"({ACTUATOR_NAMES[j]}) is already on {owner[j]}")
            owner[j] = f"robot.bus[{n}]"
            ident = _number(path, ap + "id", a["id"], 0, 0x7FF, True)
            if ident in ids:
                raise ConfigError(f"{path}: key {ap}id: id {ident} twice on one bus")
            ids.add(ident)
            d = _number(path, ap + "direction", a.get("direction", 1), -1, 1)
            if d not in (-1.0, 1.0):
                raise _fail(path, ap + "direction", "1 or -1", a["direction"])
            off = math.radians(_number(path, ap + "offset_deg", a.get("offset_deg", 0.0),
                                       -3600, 3600))
            aset = parse_settings(mod.ActuatorSettings, a, path, ap, skip=ACTUATOR_KEYS)
            actuators.append(ActuatorConfig(j, ident, d, off, aset))
        out.append(BusConfig(kind, f"robot.bus[{n}]", path, port, baud, iface, chan, bitrate,
                             tuple(actuators), settings))
    if out and sorted(owner) != [0, 1, 2, 3]:
        missing = [ACTUATOR_NAMES[j] for j in range(4) if j not in owner]
        raise ConfigError(f"{path}: key robot.bus: no bus drives {', '.join(missing)}")
    return tuple(out)
