"""Rig files for the DYNAMIXEL tests: the default rig with its four actuators on DYNAMIXEL buses.

Written from ``protocols/rig_default.toml`` plus ``[[robot.bus]]`` tables, so the geometry,
gains and limits are the built-in rig's and only the buses differ.
"""

from __future__ import annotations

from pathlib import Path

from batak.teleop.rig import DEFAULT_RIG

JOINTS = ("differential A", "differential B", "shoulder pitch", "elbow")


def dynamixel_bus(port: str, ids=(1, 2, 3, 4), joints=JOINTS, directions=(1, -1, 1, -1),
                  offsets_deg=(10.0, -20.0, 5.0, 30.0), watchdog_ms: int = 100,
                  extra: str = "") -> str:
    out = [f'[[robot.bus]]\nkind = "dynamixel"\nport = "{port}"\nbaud = 4000000\n'
           f"bus_watchdog_ms = {watchdog_ms}\n{extra}"]
    for i, j, d, o in zip(ids, joints, directions, offsets_deg, strict=False):
        out.append(f'[[robot.bus.actuator]]\njoint = "{j}"\nid = {i}\ndirection = {d}\n'
                   f"offset_deg = {o}\n")
    return "".join(out)


def cheetah_bus(channel: str, ids=(1, 2), joints=JOINTS[2:], interface: str = "socketcan",
                extra: str = "") -> str:
    out = [f'[[robot.bus]]\nkind = "cheetah"\ninterface = "{interface}"\n'
           f'channel = "{channel}"\nbitrate = 1000000\ncommand_timeout_ms = 50\n{extra}']
    for i, j in zip(ids, joints, strict=True):
        out.append(f'[[robot.bus.actuator]]\njoint = "{j}"\nid = {i}\n')
    return "".join(out)


def write_rig(path: Path, *buses: str) -> Path:
    path.write_text(DEFAULT_RIG.read_text() + "\n" + "\n".join(buses))
    return path
