"""Teleoperation mappings from the human's joint angles theta_H to robot commands theta_cmd.

* ``joint``  (paper eq. 4): theta_cmd = theta_H.
* ``task``   (paper eqs. 5-6, hybrid): theta_cmd1,2 = theta_H1,2; theta_cmd3,4 = IK_thetaD of
  (L_R / L_H) p_HDW, the human's end-effector in its workplane (origin at D) scaled to the robot.
* ``task3d`` (ours, the paper's future work 1): the human end-effector position in the human frame
  scaled by L_R / L_H; all four robot joints solved, the redundancy resolved by the human's swivel
  angle. The robot's nondimensional end-effector path then equals the human's.

Every mapping has ``command(theta_h) -> tuple`` (scalar, pure ``math``, for the 1 kHz loop) and
``command_batch(theta_h (N, 4)) -> (N, 4)``. Unreachable targets are clamped to the robot's
workspace boundary (direction kept); the elbow branch follows the sign of the human's theta_H4.
"""

from __future__ import annotations

import math

import numpy as np

from batak.errors import ConfigError
from batak.teleop import arm
from batak.teleop.arm import ArmGeometry


class JointMapping:
    """theta_cmd = theta_H (paper eq. 4)."""

    name = "joint"

    def __init__(self, human: ArmGeometry, robot: ArmGeometry) -> None:
        self.human, self.robot = human, robot

    def command(self, theta_h):
        t = theta_h
        return (float(t[0]), float(t[1]), float(t[2]), float(t[3]))

    def command_batch(self, theta_h):
        return np.array(theta_h, dtype=float, copy=True)


class TaskMapping:
    """The paper's hybrid task-space mapping (eqs. 5-6)."""

    name = "task"

    def __init__(self, human: ArmGeometry, robot: ArmGeometry) -> None:
        self.human, self.robot = human, robot
        self.scale = robot.length / human.length

    def command(self, theta_h):
        t1, t2, t3, t4 = theta_h
        h = self.human
        s = self.scale
        X = s * (h.upper * math.cos(t3) + h.forearm * math.cos(t3 + t4))
        Y = s * (h.upper * math.sin(t3) + h.forearm * math.sin(t3 + t4))
        r3, r4 = arm.planar_ik(self.robot, X, Y, t4)
        return (float(t1), float(t2), r3, r4)

    def command_batch(self, theta_h):
        th = np.asarray(theta_h, dtype=float)
        h, s = self.human, self.scale
        t3, t4 = th[:, 2], th[:, 3]
        X = s * (h.upper * np.cos(t3) + h.forearm * np.cos(t3 + t4))
        Y = s * (h.upper * np.sin(t3) + h.forearm * np.sin(t3 + t4))
        r3, r4 = arm.planar_ik_batch(self.robot, X, Y, t4)
        out = np.empty_like(th)
        out[:, 0:2] = th[:, 0:2]
        out[:, 2] = r3
        out[:, 3] = r4
        return out


class Task3DMapping:
    """Full 3-D task-space mapping keeping the human's swivel angle (ours)."""

    name = "task3d"

    def __init__(self, human: ArmGeometry, robot: ArmGeometry) -> None:
        self.human, self.robot = human, robot
        self.scale = robot.length / human.length

    def command(self, theta_h):
        _, E, W = arm.forward(self.human, theta_h)
        swivel = arm.swivel_of(E, W)
        s = self.scale
        return arm.ik_position(
            self.robot, (s * W[0], s * W[1], s * W[2]), swivel, theta_h[3], theta_h[0]
        )

    def command_batch(self, theta_h):
        th = np.asarray(theta_h, dtype=float)
        _, E, W = arm.forward_batch(self.human, th)
        _, e1, e2, _ = arm.swivel_basis_batch(W)
        swivel = np.arctan2(np.sum(E * e2, axis=-1), np.sum(E * e1, axis=-1))
        return arm.ik_position_batch(self.robot, self.scale * W, swivel, th[:, 3], th[:, 0])


MAPPINGS = {"joint": JointMapping, "task": TaskMapping, "task3d": Task3DMapping}
"""Mapping name (as used across batak) -> class taking (human, robot) geometries."""


def make_mapping(name: str, human: ArmGeometry, robot: ArmGeometry):
    """The mapping called ``name``; a ConfigError names the allowed values."""
    try:
        cls = MAPPINGS[name]
    except KeyError:
        raise ConfigError(f"unknown mapping {name!r}; allowed: {sorted(MAPPINGS)}") from None
    return cls(human, robot)
