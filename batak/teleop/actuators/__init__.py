"""Real actuators on the robot link: DYNAMIXEL (Protocol 2.0) and Cheetah-type (CAN) buses.

``bus.py`` holds the interface a bus implements and ``ActuatorRobot``, the robot link over buses;
``config.py`` declares the rig file's ``[[robot.bus]]`` tables; a module per kind implements a bus;
the emulators behind a pty / python-can's virtual bus let all of it run here.
"""

from __future__ import annotations


def open_robot(rig):
    """The ``ActuatorRobot`` for ``rig.buses`` (not started: ``start`` opens the lines)."""
    from batak.errors import TeleopError
    from batak.teleop.actuators.bus import ActuatorRobot
    from batak.teleop.actuators.config import kind_module

    if not rig.buses:
        raise TeleopError(f"{rig.source}: the rig file has no [[robot.bus]] tables")
    buses = [kind_module(cfg.kind).open_bus(cfg, rig) for cfg in rig.buses]
    directions, offsets = [1.0] * 4, [0.0] * 4
    for cfg in rig.buses:
        for a in cfg.actuators:
            directions[a.joint], offsets[a.joint] = a.direction, a.offset
    s = rig.safety
    return ActuatorRobot(buses, rig.transmission, directions, offsets, s.joint_min, s.joint_max,
                         s.velocity)
