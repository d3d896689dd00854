"""Load and validate the rig file (``protocols/rig_default.toml``) into frozen dataclasses.

Every error is a ConfigError naming the file, the key and what is allowed, so a typo in a rig file
stops a session before the loop starts instead of inside it.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from batak.builtin import PROTOCOLS_DIR
from batak.errors import ConfigError
from batak.teleop.actuators.config import parse_buses
from batak.teleop.arm import ArmGeometry
from batak.teleop.control import ACTUATOR_KINDS, ActuatorSpec, PDController, PDGains
from batak.teleop.linkage import Linkage
from batak.teleop.safety import SafetyLimits
from batak.teleop.transmission import Transmission
from batak.textfile import config_text

DEFAULT_RIG = PROTOCOLS_DIR / "rig_default.toml"
"""The built-in rig file (``batak.protocols``, edited in the checkout's ``protocols/``)."""


@dataclass(frozen=True)
class LoopConfig:
    rate_hz: float
    publish_hz: float
    velocity_cutoff_hz: float
    blend_time_s: float
    blend_rate_rad_s: float

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def publish_every(self) -> int:
        return max(1, round(self.rate_hz / self.publish_hz))


@dataclass(frozen=True)
class TargetBoard:
    plane_x: float
    cols_y: tuple[float, float, float]
    rows_z: tuple[float, float]

    def centres(self) -> dict[str, tuple[float, float, float]]:
        """Target name -> centre (x, y, z): TL TM TR over BL BM BR."""
        out = {}
        for row, rname in zip(self.rows_z, "TB", strict=True):
            for col, cname in zip(self.cols_y, "LMR", strict=True):
                out[rname + cname] = (self.plane_x, col, row)
        return out


@dataclass(frozen=True)
class Rig:
    source: str
    loop: LoopConfig
    human: ArmGeometry
    robot: ArmGeometry
    transmission: Transmission
    actuators: tuple[ActuatorSpec, ...]
    gains: PDGains
    sim_substeps: int
    safety: SafetyLimits
    linkage: Linkage
    robot_targets: TargetBoard
    human_targets: TargetBoard
    buses: tuple = ()  # actuators.config.BusConfig per [[robot.bus]]: none = the C/S link

    def controller(self) -> PDController:
        return PDController(self.gains, self.actuators)


class _Reader:
    """Typed access to a TOML table that reports file and dotted key on any error."""

    def __init__(self, path: str, data: dict, prefix: str = "") -> None:
        self.path, self.data, self.prefix = path, data, prefix
        self.used: set[str] = set()
        self.children: list[_Reader] = []

    def _fail(self, key: str, expected: str, got) -> ConfigError:
        return ConfigError(f"{self.path}: key {self.prefix}{key}: expected {expected}, got {got!r}")

    def table(self, key: str) -> _Reader:
        self.used.add(key)
        v = self.data.get(key)
        if not isinstance(v, dict):
            raise self._fail(key, "a table", v)
        child = _Reader(self.path, v, f"{self.prefix}{key}.")
        self.children.append(child)
        return child

    def done(self) -> None:
        """Refuse keys nothing read (a typo would otherwise be silently ignored), depth first."""
        extra = sorted(set(self.data) - self.used)
        if extra:
            raise ConfigError(f"{self.path}: key {self.prefix}{extra[0]}: not a known key; "
                              f"allowed: {', '.join(sorted(self.used))}")
        for child in self.children:
            child.done()

    def num(self, key: str, lo: float = -math.inf, hi: float = math.inf, default=None) -> float:
        self.used.add(key)
        v = self.data.get(key, default)
        if (isinstance(v, bool) or not isinstance(v, (int, float)) or not lo <= v <= hi
                or not math.isfinite(v)):
            raise self._fail(key, f"a number in [{lo}, {hi}]", v)
        return float(v)

    def nums(self, key: str, n: int, lo: float = -math.inf,
             hi: float = math.inf) -> tuple[float, ...]:
        self.used.add(key)
        v = self.data.get(key)
        if (
            not isinstance(v, list)
            or len(v) != n
            or any(isinstance(x, bool) or not isinstance(x, (int, float)) or not lo <= x <= hi
                   for x in v)
        ):
            raise self._fail(key, f"a list of {n} numbers in [{lo}, {hi}]", v)
        return tuple(float(x) for x in v)

    def choices(self, key: str, n: int, allowed) -> tuple[str, ...]:
        self.used.add(key)
        v = self.data.get(key)
        if not isinstance(v, list) or len(v) != n or any(x not in allowed for x in v):
            raise self._fail(key, f"a list of {n} names from {sorted(allowed)}", v)
        return tuple(v)


def _arm(r: _Reader) -> ArmGeometry:
    geom = ArmGeometry(
        r.num("deltoid_offset_m", 0.0, 0.3),
        r.num("upper_arm_m", 0.05, 0.6),
        r.num("forearm_m", 0.05, 0.7),
        math.radians(r.num("elbow_max_deg", 30.0, 180.0, default=180.0)),
    )
    return geom


def _board(r: _Reader) -> TargetBoard:
    return TargetBoard(r.num("plane_x_m", 0.05, 2.0), r.nums("cols_y_m", 3, -2, 2),
                       r.nums("rows_z_m", 2, -2, 2))


def load_rig(path: str | Path | None = None) -> Rig:
    """The rig at ``path`` (default: protocols/rig_default.toml), validated."""
    p = Path(path) if path is not None else DEFAULT_RIG
    name = str(p)
    try:
        data = tomllib.loads(config_text(p.read_bytes(), name))
    except OSError as exc:
        raise ConfigError(f"{name}: cannot read rig file ({exc.strerror})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{name}: not valid TOML ({exc})") from exc
    top = _Reader(name, data)

    lp = top.table("loop")
    loop = LoopConfig(
        lp.num("rate_hz", 100, 10000),
        lp.num("publish_hz", 1, 10000),
        lp.num("velocity_cutoff_hz", 0.1, 100),
        lp.num("blend_time_s", 0.0, 10.0),
        lp.num("blend_rate_rad_s", 0.01, 100.0),
    )
    if loop.publish_hz > loop.rate_hz:
        raise ConfigError(
            f"{name}: key loop.publish_hz: must not exceed loop.rate_hz ({loop.rate_hz})")

    human = _arm(top.table("human"))
    rob = top.table("robot")
    robot = _arm(rob)

    tr = rob.table("transmission")
    signs = tr.nums("signs", 4, -1, 1)
    if any(s not in (-1.0, 1.0) for s in signs):
        raise ConfigError(f"{name}: key robot.transmission.signs: allowed values are 1 and -1,"
                          f" got {list(signs)}")
    transmission = Transmission(
        tr.num("differential_ratio", 0.05, 20),
        tr.num("pitch_ratio", 0.05, 20),
        tr.num("elbow_ratio", 0.05, 20),
        tr.num("elbow_coupling", -2, 2),
        signs,
        tuple(math.radians(v) for v in tr.nums("offsets_deg", 4, -360, 360)),
    )

    ac = rob.table("actuators")
    kinds = ac.choices("kind", 4, ACTUATOR_KINDS)
    inertias = ac.nums("link_inertia_kgm2", 4, 0.0, 10.0)
    actuators = tuple(ACTUATOR_KINDS[k](j) for k, j in zip(kinds, inertias, strict=True))

    ct = rob.table("control")
    gains = PDGains(ct.nums("kp", 4, 0, 1e4), ct.nums("kd", 4, 0, 1e3))
    substeps = int(ct.num("sim_substeps", 1, 64))
    rob.used.add("bus")  # [[robot.bus]]: validated by the actuators' own reader
    buses = parse_buses(rob.data.get("bus"), name)

    tg = top.table("targets")
    robot_targets = _board(tg.table("robot"))
    human_targets = _board(tg.table("human"))

    sf = top.table("safety")
    jmin = tuple(math.radians(v) for v in sf.nums("joint_min_deg", 4, -180, 180))
    jmax = tuple(math.radians(v) for v in sf.nums("joint_max_deg", 4, -180, 180))
    for i in range(4):
        if jmin[i] >= jmax[i]:
            raise ConfigError(
                f"{name}: keys safety.joint_min_deg / joint_max_deg: joint {i + 1} needs min < max"
            )
    safety = SafetyLimits(
        jmin,
        jmax,
        sf.nums("velocity_limit_rad_s", 4, 1e-3, 1e3),
        sf.nums("acceleration_limit_rad_s2", 4, 1e-3, 1e5),
        robot_targets.plane_x,
        sf.num("wall_margin_m", 0.0, 0.5),
        sf.num("watchdog_s", 1e-4, 1.0),
    )

    lk = top.table("linkage")
    lk.used.add("joint")
    joints = lk.data.get("joint")
    if (not isinstance(joints, list) or len(joints) != 7
            or not all(isinstance(j, dict) for j in joints)):
        raise ConfigError(
            f"{name}: key linkage.joint: expected 7 [[linkage.joint]] tables, got {joints!r}")
    axes, jsigns, zeros, nominal = [], [], [], []
    for k, j in enumerate(joints):
        jr = _Reader(name, j, f"linkage.joint[{k + 1}].")
        lk.children.append(jr)
        ax = jr.nums("axis", 3, -1, 1)
        norm = math.sqrt(sum(a * a for a in ax))
        if norm < 1e-6:
            raise ConfigError(f"{name}: key linkage.joint[{k + 1}].axis: must be a non-zero vector")
        axes.append(tuple(a / norm for a in ax))
        s = jr.num("sign", -1, 1)
        if s not in (-1.0, 1.0):
            raise ConfigError(f"{name}: key linkage.joint[{k + 1}].sign: allowed values are 1"
                              f" and -1, got {s}")
        jsigns.append(s)
        zeros.append(math.radians(jr.num("zero_deg", -360, 360)))
        nominal.append(math.radians(jr.num("nominal_deg", -180, 180)))
    linkage = Linkage(
        tuple(axes[:5]),
        tuple(jsigns),
        tuple(zeros),
        tuple(nominal),
        tuple(math.radians(v) for v in lk.nums("base_rpy_deg", 3, -360, 360)),
        tuple(math.radians(v) for v in lk.nums("cuff_rpy_deg", 3, -360, 360)),
        int(lk.num("counts_per_rev", 16, 1 << 24)),
    )
    top.done()
    return Rig(name, loop, human, robot, transmission, actuators, gains, substeps, safety, linkage,
               robot_targets, human_targets, buses)
