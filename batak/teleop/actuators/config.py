"""The rig file's ``[[robot.bus]]`` tables (which actuator is where): ``BUS``, read by tomlread.

One table per bus::

    [[robot.bus]]
    kind = "dynamixel"            # a key of KINDS: picks the table's shape
    port = "/dev/ttyUSB0"         # serial kinds: device path and baud rate
    baud = 4000000
    # interface = "socketcan"     # CAN kinds: python-can interface (default socketcan),
    # channel = "can0"            # channel and bitrate (default 1000000)
    # ... any other key is the kind's own (its module's ``BusSettings`` fields)
    [[robot.bus.actuator]]
    joint = "differential A"      # or 1..4: ACTUATOR_NAMES order
    id = 1                        # DYNAMIXEL ID / CAN id
    direction = 1                 # phi = direction * actuator angle + offset
    offset_deg = 0.0
    # ... any other key is the kind's own (its module's ``ActuatorSettings`` fields)

A kind is a module (``KINDS``) with two frozen dataclasses, ``BusSettings`` and
``ActuatorSettings``, whose fields (int, float, str, bool; a default makes a key optional;
``metadata={"range": (lo, hi)}`` or ``{"choices": (...)}`` bounds it, a name ending in ``_ms``,
``_us``, ``_deg`` or ``_a`` gives its unit) are its tables' own keys, its rules between them
(``BUS_CHECKS``, ``ACTUATOR_CHECKS``, tomlread checks), the ``BusSettings`` fields that are
part of the bus's line besides port or interface and channel (``LINE_SETTINGS``), and
``open_bus(cfg: BusConfig, rig) -> ActuatorBus``. ``BUS`` is a ``Tagged`` on ``kind`` placed in
the rig's ``robot`` table, so a fault reads as every other (``key 'robot.bus[2].baud': expected
...``); ``one_bus_each`` is that table's check that the four actuators are each on exactly one
bus, ``one_line_each`` that no two buses share a serial port or a CAN channel.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from batak.errors import InvalidValue
from batak.teleop.actuators import cheetah, dynamixel
from batak.teleop.actuators.bus import ACTUATOR_NAMES
from batak.tomlread import DEG, REQUIRED, Field, List, Number, OneOf, Table, Tagged, Text

SERIAL = {"port": Text(), "baud": Number(9600, 10_000_000, "baud", integer=True)}
CAN = {"interface": Text(default="socketcan", hint="a python-can interface"),
       "channel": Text(),
       "bitrate": Number(10_000, 8_000_000, "bit/s", integer=True, default=1_000_000)}

KINDS = {"dynamixel": (dynamixel, SERIAL), "cheetah": (cheetah, CAN)}
"""Bus kind -> the module implementing it and the keys of its line."""

UNITS = {"_ms": "ms", "_us": "us", "_deg": "deg", "_a": "A"}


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
    return KINDS[kind][0]


def settings_keys(cls) -> dict[str, Field]:
    """The fields of a kind's frozen dataclass ``cls`` as tomlread kinds, by key."""
    out: dict[str, Field] = {}
    for f in dataclasses.fields(cls):
        default = REQUIRED if f.default is dataclasses.MISSING else f.default
        kind = f.type if isinstance(f.type, str) else f.type.__name__
        unit = next((u for end, u in UNITS.items() if f.name.endswith(end)), "")
        if "choices" in f.metadata:
            out[f.name] = OneOf(tuple(f.metadata["choices"]), default=default)
        elif kind in ("int", "float"):
            lo, hi = f.metadata.get("range", (-math.inf, math.inf))
            out[f.name] = Number(lo, hi, unit, integer=kind == "int", default=default)
        elif kind == "bool":
            out[f.name] = OneOf((True, False), default=default)
        elif kind == "str":
            out[f.name] = Text(default=default)
        else:
            raise TypeError(f"{cls.__qualname__}.{f.name}: a setting of type {kind}")
    return out


@dataclass(frozen=True)
class Joint(Field):
    """An actuator by its name in ACTUATOR_NAMES (any case) or its place 1..4; held as 0..3."""

    def kind(self) -> str:
        return "one of " + ", ".join(map(repr, ACTUATOR_NAMES)) + " or an integer in [1, 4]"

    def check(self, value):
        names = [n.lower() for n in ACTUATOR_NAMES]
        if isinstance(value, str) and value.lower() in names:
            return names.index(value.lower())
        if type(value) is int and 1 <= value <= 4:
            return value - 1
        raise self._wrong(value)


ACTUATOR = {
    "joint": Joint(),
    "id": Number(0, 0x7FF, integer=True, hint="DYNAMIXEL ID / CAN id"),
    "direction": OneOf((1.0, -1.0), default=1.0),
    "offset_deg": Number(-3600, 3600, "deg", scale=DEG, default=0.0, to="offset"),
}


def _split(own, settings, build):
    """``into`` for a table whose ``own`` keys fill the kind's ``settings`` dataclass."""
    def into(**v):
        return build(**{k: x for k, x in v.items() if k not in own},
                     settings=settings(**{k: v[k] for k in own}))
    return into


def _ids_once(v: dict) -> None:
    ids = [a.id for a in v["actuator"]]
    for k, ident in enumerate(ids):
        if ident in ids[:k]:
            raise InvalidValue(f"id {ident} twice on one bus (also actuator"
                               f"[{ids.index(ident) + 1}])", ("actuator", k, "id"))


def _bus_table(kind: str) -> Table:
    mod, line = KINDS[kind]
    bus_own, act_own = settings_keys(mod.BusSettings), settings_keys(mod.ActuatorSettings)
    if set(bus_own) & {"kind", "actuator", *line} or set(act_own) & set(ACTUATOR):
        raise TypeError(f"{mod.__name__}: a setting shadows a common [[robot.bus]] key")
    actuator = Table({**ACTUATOR, **act_own}, checks=getattr(mod, "ACTUATOR_CHECKS", ()),
                     into=_split(act_own, mod.ActuatorSettings, ActuatorConfig))
    return Table({
        "kind": OneOf((kind,)),
        **line,
        **bus_own,
        "actuator": List(actuator, min_len=1, hint="one [[robot.bus.actuator]] per actuator"),
    }, checks=(_ids_once, *getattr(mod, "BUS_CHECKS", ())),
        into=_split(bus_own, mod.BusSettings, dict))


BUS = Tagged(tag="kind", tables={kind: _bus_table(kind) for kind in KINDS})
"""One ``[[robot.bus]]`` table: its shape is its kind's."""


def one_bus_each(v: dict) -> None:
    """The ``robot`` table's check: with buses, each actuator is on exactly one of them."""
    owner: dict[int, int] = {}
    for n, bus in enumerate(v["bus"]):
        for k, a in enumerate(bus["actuator"]):
            if a.joint in owner:
                raise InvalidValue(f"actuator {a.joint + 1} ({ACTUATOR_NAMES[a.joint]}) is "
                                   f"already on robot.bus[{owner[a.joint] + 1}]",
                                   ("bus", n, "actuator", k, "joint"))
            owner[a.joint] = n
    missing = [name for j, name in enumerate(ACTUATOR_NAMES) if j not in owner]
    if v["bus"] and missing:
        raise InvalidValue(f"no bus drives {', '.join(missing)}", "bus")


def one_line_each(v: dict) -> None:
    """The ``robot`` table's check: no two buses on one serial port or one CAN channel
    (interface and channel). Two masters on one port garble each other's packets; two
    buses on one CAN channel each read the other's replies, which it would count as
    corrupt and its actuators as silent."""
    seen: dict[tuple, int] = {}
    for n, bus in enumerate(v["bus"]):
        mod, keys = KINDS[bus["kind"]]
        key = "port" if "port" in keys else "channel"
        line = (bus["port"],) if key == "port" else (bus["interface"], bus["channel"])
        line += tuple(getattr(bus["settings"], k) for k in getattr(mod, "LINE_SETTINGS", ()))
        if line in seen:
            what = (f"serial port {line[0]!r}" if key == "port"
                    else f"CAN channel {line[1]!r} ({line[0]})")
            raise InvalidValue(f"{what} is already robot.bus[{seen[line] + 1}]'s; one bus "
                               "per port or channel", ("bus", n, key))
        seen[line] = n


def bus_configs(buses: tuple[dict, ...], path: str) -> tuple[BusConfig, ...]:
    """The checked ``robot.bus`` tables of rig file ``path`` as ``BusConfig``."""
    return tuple(BusConfig(kind=b["kind"], key=f"robot.bus[{n}]", path=path,
                           port=b.get("port"), baud=b.get("baud"),
                           interface=b.get("interface"), channel=b.get("channel"),
                           bitrate=b.get("bitrate"), actuators=b["actuator"],
                           settings=b["settings"])
                 for n, b in enumerate(buses, 1))


def rig_and_bus_from_argv(argv, description: str):
    """``--rig R --bus N`` of an emulator's command line: the rig and its N-th bus table
    (1-based), as each kind's emulator process is started (``emulate.EmulatedRig``)."""
    import argparse

    from batak.teleop.rig import load_rig

    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--rig", required=True)
    ap.add_argument("--bus", type=int, default=1, help="which [[robot.bus]] (1-based)")
    args = ap.parse_args(argv)
    rig = load_rig(args.rig)
    return rig, rig.buses[args.bus - 1]
