"""Assembling the chain, and the fast batch path for simulated subjects.

``simulate_chain`` runs recorded or synthetic theta_H arrays through mapping -> velocity
approximator -> (safety) -> IK_phi_theta -> simulated robot -> robot end-effector, vectorised
wherever the stage is stateless. In-process simulations use ``build_loop`` with a VirtualClock.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from batak.teleop import arm
from batak.teleop.filters import VelocityApproximator
from batak.teleop.loop import TeleopLoop
from batak.teleop.mappings import make_mapping
from batak.teleop.rig import Rig, load_rig
from batak.teleop.robot_sim import SimulatedRobot
from batak.teleop.safety import SafetyLayer


def build_robot(rig: Rig, theta0=(0.0, 0.0, 0.0, 0.0),
                rate_hz: float | None = None) -> SimulatedRobot:
    return SimulatedRobot(
        rig.controller(), rig.transmission, rate_hz or rig.loop.rate_hz, rig.sim_substeps,
        rig.safety.watchdog_s, theta0,
    )


def build_loop(rig: Rig, mapping, source, clock, human: arm.ArmGeometry | None = None,
               robot=None, sink=None, theta0=(0.0, 0.0, 0.0, 0.0)) -> TeleopLoop:
    """A loop with ``mapping`` (name or object), the simulated robot unless ``robot`` is given."""
    human = human or rig.human
    if isinstance(mapping, str):
        mapping = make_mapping(mapping, human, rig.robot)
    robot = robot if robot is not None else build_robot(rig, theta0)
    return TeleopLoop(rig, mapping, source, robot, clock, sink=sink, human=human)


@dataclass(frozen=True)
class ChainResult:
    theta_cmd: np.ndarray  # (N, 4) after safety
    theta_dot_cmd: np.ndarray  # (N, 4)
    phi: np.ndarray  # (N, 4) actuator positions (commands if dynamics=False)
    theta_robot: np.ndarray  # (N, 4)
    robot_ee: np.ndarray  # (N, 3)
    human_ee: np.ndarray  # (N, 3)
    flags: np.ndarray  # (N,) safety flags (0 unless safety=True)


def simulate_chain(theta_h, mapping, dt: float = 0.001, rig: Rig | None = None,
                   dynamics: bool = True, safety: bool = False) -> ChainResult:
    """theta_H (N, 4) sampled every ``dt`` -> robot end-effector positions (N, 3) and more.

    ``mapping`` is a name ("joint", "task", "task3d") or a mapping object (its ``human`` geometry
    gives the human end-effector). ``dynamics=False`` takes the robot to follow its commands
    exactly (pure kinematics). ``safety=True`` runs the full sequential safety layer (slower);
    otherwise only joint limits are applied (vectorised). The robot starts at rest at the first
    command.
    """
    rig = rig or load_rig()
    if isinstance(mapping, str):
        mapping = make_mapping(mapping, rig.human, rig.robot)
    th = np.asarray(theta_h, dtype=float)
    cmd = mapping.command_batch(th)
    approx = VelocityApproximator(rig.loop.velocity_cutoff_hz, dt)
    approx.reset(cmd[0])
    tdot = approx.filter_batch(cmd)
    flags = np.zeros(len(th), dtype=np.uint32)
    if safety:
        layer = SafetyLayer(rig.safety, rig.robot, dt)
        layer.reset(np.clip(cmd[0], rig.safety.joint_min, rig.safety.joint_max), 0.0)
        cl, cdl = cmd.tolist(), tdot.tolist()
        for k in range(len(cl)):
            a, b, f = layer.filter(k * dt, cl[k], cdl[k], True)
            cl[k], cdl[k], flags[k] = a, b, f
        cmd, tdot = np.array(cl), np.array(cdl)
    else:
        cmd = np.clip(cmd, rig.safety.joint_min, rig.safety.joint_max)
    tr = rig.transmission
    phi_cmd = tr.phi_from_theta_batch(cmd)
    if dynamics:
        robot = build_robot(rig, tuple(cmd[0]), rate_hz=1.0 / dt)
        phi, _ = robot.simulate(phi_cmd, tr.phi_dot_from_theta_dot_batch(tdot))
    else:
        phi = phi_cmd
    theta_r = tr.theta_from_phi_batch(phi)
    return ChainResult(cmd, tdot, phi, theta_r, arm.end_effector_batch(rig.robot, theta_r),
                       arm.end_effector_batch(mapping.human, th), flags)
