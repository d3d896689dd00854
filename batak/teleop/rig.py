"""Load and validate the rig file (``protocols/rig_default.toml``) into frozen dataclasses.

The file's schema is ``RIG`` (kinds, ranges and units, read by ``batak.tomlread``): every
error is one ConfigError line naming the file, the key and what is allowed, so a typo in a rig
file stops a session before the loop starts instead of inside it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from batak.builtin import PROTOCOLS_DIR
from batak.errors import InvalidValue
from batak.teleop.actuators.config import BUS, bus_configs, one_bus_each, one_line_each
from batak.teleop.arm import ArmGeometry
from batak.teleop.control import ACTUATOR_KINDS, ActuatorSpec, PDController, PDGains
from batak.teleop.linkage import Linkage
from batak.teleop.safety import SafetyLimits
from batak.teleop.transmission import Transmission
from batak.tomlread import DEG, List, Number, OneOf, Table, expected, load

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


def _publish_within_rate(v: dict) -> None:
    if v["publish_hz"] > v["rate_hz"]:
        raise InvalidValue(f"must not exceed loop.rate_hz ({v['rate_hz']:g}), "
                           f"got {v['publish_hz']:g}", "publish_hz")


def _min_below_max(v: dict) -> None:
    for i, (lo, hi) in enumerate(zip(v["joint_min_deg"], v["joint_max_deg"], strict=True)):
        if lo >= hi:
            raise InvalidValue(f"must be below joint_max_deg[{i + 1}] ({math.degrees(hi):g}), got "
                          f"{math.degrees(lo):g}", ("joint_min_deg", i))


def _nonzero_axis(v: dict) -> None:
    if math.hypot(*v["axis"]) < 1e-6:
        raise InvalidValue(expected("a non-zero vector", list(v["axis"])), "axis")


def _four(lo: float, hi: float, unit: str = "", scale: float = 1.0, **kw) -> List:
    """One number per robot joint or actuator."""
    return List(Number(lo, hi, unit, scale=scale), 4, **kw)


SIGN = OneOf((1.0, -1.0))
ARM = {
    "deltoid_offset_m": Number(0.0, 0.3, "m", to="L1"),
    "upper_arm_m": Number(0.05, 0.6, "m", to="upper"),
    "forearm_m": Number(0.05, 0.7, "m", to="forearm"),
    "elbow_max_deg": Number(30.0, 180.0, "deg", scale=DEG, default=math.pi, to="elbow_max"),
}
BOARD = Table({
    "plane_x_m": Number(0.05, 2.0, "m", to="plane_x"),
    "cols_y_m": List(Number(-2, 2, "m"), 3, to="cols_y"),
    "rows_z_m": List(Number(-2, 2, "m"), 2, to="rows_z"),
}, into=TargetBoard)
JOINT = Table({
    "axis": List(Number(-1, 1), 3),
    "sign": SIGN,
    "zero_deg": Number(-360, 360, "deg", scale=DEG),
    "nominal_deg": Number(-180, 180, "deg", scale=DEG),
}, checks=(_nonzero_axis,))
RIG = Table({
    "loop": Table({
        "rate_hz": Number(100, 10000, "Hz"),
        "publish_hz": Number(1, 10000, "Hz"),
        "velocity_cutoff_hz": Number(0.1, 100, "Hz"),
        "blend_time_s": Number(0.0, 10.0, "s"),
        "blend_rate_rad_s": Number(0.01, 100.0, "rad/s"),
    }, into=LoopConfig, checks=(_publish_within_rate,)),
    "human": Table(ARM, into=ArmGeometry),
    "robot": Table({
        **ARM,
        "transmission": Table({
            "differential_ratio": Number(0.05, 20),
            "pitch_ratio": Number(0.05, 20),
            "elbow_ratio": Number(0.05, 20),
            "elbow_coupling": Number(-2, 2),
            "signs": List(SIGN, 4),
            "offsets_deg": _four(-360, 360, "deg", DEG, to="offsets"),
        }, into=Transmission),
        "actuators": Table({
            "kind": List(OneOf(tuple(ACTUATOR_KINDS)), 4),
            "link_inertia_kgm2": _four(0.0, 10.0, "kg m^2"),
        }),
        "control": Table({
            "kp": _four(0, 1e4, "N m/rad"),
            "kd": _four(0, 1e3, "N m s/rad"),
            "sim_substeps": Number(1, 64, integer=True),
        }),
        "bus": List(BUS, default=(), hint="one [[robot.bus]] table per actuator bus"),
    }, checks=(one_bus_each, one_line_each)),
    "targets": Table({"robot": BOARD, "human": BOARD}),
    "safety": Table({
        "joint_min_deg": _four(-180, 180, "deg", DEG),
        "joint_max_deg": _four(-180, 180, "deg", DEG),
        "velocity_limit_rad_s": _four(1e-3, 1e3, "rad/s"),
        "acceleration_limit_rad_s2": _four(1e-3, 1e5, "rad/s^2"),
        "wall_margin_m": Number(0.0, 0.5, "m"),
        "watchdog_s": Number(1e-4, 1.0, "s"),
    }, checks=(_min_below_max,)),
    "linkage": Table({
        "counts_per_rev": Number(16, 1 << 24, integer=True),
        "base_rpy_deg": List(Number(-360, 360, "deg", scale=DEG), 3, to="base_rpy"),
        "cuff_rpy_deg": List(Number(-360, 360, "deg", scale=DEG), 3, to="cuff_rpy"),
        "joint": List(JOINT, 7, hint="one [[linkage.joint]] table per encoder"),
    }),
})
"""The rig file's schema: every key, its kind, range and unit."""


def load_rig(path: str | Path | None = None) -> Rig:
    """The rig at ``path`` (default: protocols/rig_default.toml), validated."""
    p = Path(path) if path is not None else DEFAULT_RIG
    v = load(p, RIG, "rig")
    robot, control, sf, lk = v["robot"], v["robot"]["control"], v["safety"], v["linkage"]
    targets = v["targets"]
    ac = robot["actuators"]
    joints = lk["joint"]
    return Rig(
        source=str(p),
        loop=v["loop"],
        human=v["human"],
        robot=Table(ARM, into=ArmGeometry).build({k: robot[k] for k in ARM}),
        transmission=robot["transmission"],
        actuators=tuple(ACTUATOR_KINDS[k](j)
                        for k, j in zip(ac["kind"], ac["link_inertia_kgm2"], strict=True)),
        gains=PDGains(control["kp"], control["kd"]),
        sim_substeps=control["sim_substeps"],
        safety=SafetyLimits(sf["joint_min_deg"], sf["joint_max_deg"], sf["velocity_limit_rad_s"],
                            sf["acceleration_limit_rad_s2"], targets["robot"].plane_x,
                            sf["wall_margin_m"], sf["watchdog_s"]),
        linkage=Linkage(
            axes=tuple(_unit(j["axis"]) for j in joints[:5]),
            signs=tuple(j["sign"] for j in joints),
            zeros=tuple(j["zero_deg"] for j in joints),
            nominal=tuple(j["nominal_deg"] for j in joints),
            base_rpy=lk["base_rpy_deg"], cuff_rpy=lk["cuff_rpy_deg"],
            counts_per_rev=lk["counts_per_rev"]),
        robot_targets=targets["robot"],
        human_targets=targets["human"],
        buses=bus_configs(robot["bus"], str(p)),
    )


def _unit(axis: tuple[float, ...]) -> tuple[float, ...]:
    norm = math.hypot(*axis)
    return tuple(a / norm for a in axis)
