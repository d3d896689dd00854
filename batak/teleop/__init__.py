"""Teleoperation: arm kinematics, the mappings, the robot model and a safe 1 kHz loop (issue 3).

Frames: x forward toward the target plane, y left, z up, origin at the shoulder, right arm (see
``arm``). Public entry points for the engine and for simulated subjects are re-exported here.
"""

from batak.teleop.arm import (
    ArmGeometry,
    end_effector,
    end_effector_batch,
    forward,
    forward_batch,
    ik_fixed_roll,
    ik_position,
    ik_position_batch,
    jacobian,
    swivel_angle,
    swivel_angle_batch,
)
from batak.teleop.chain import ChainResult, build_loop, build_robot, simulate_chain
from batak.teleop.ipc import LoopSpec, TeleopProcess
from batak.teleop.loop import SAMPLE_DTYPE, Sample, TeleopLoop, samples_to_array
from batak.teleop.mappings import MAPPINGS, JointMapping, Task3DMapping, TaskMapping, make_mapping
from batak.teleop.offset import format_offsets, orientation_offsets
from batak.teleop.rig import DEFAULT_RIG, Rig, load_rig
from batak.teleop.safety import SafetyEvent, SafetyFlag, SafetyLayer
from batak.teleop.sources import ReplaySource, SerialLinkageSource, SerialRobotLink, SimulatedPilot

__all__ = [
    "DEFAULT_RIG", "MAPPINGS", "SAMPLE_DTYPE", "ArmGeometry", "ChainResult", "JointMapping",
    "LoopSpec", "ReplaySource", "Rig", "SafetyEvent", "SafetyFlag", "SafetyLayer", "Sample",
    "SerialLinkageSource", "SerialRobotLink", "SimulatedPilot", "Task3DMapping", "TaskMapping",
    "TeleopLoop", "TeleopProcess", "build_loop", "build_robot", "end_effector",
    "end_effector_batch", "format_offsets", "forward", "forward_batch", "ik_fixed_roll",
    "ik_position", "ik_position_batch", "jacobian", "load_rig", "make_mapping",
    "orientation_offsets", "samples_to_array", "simulate_chain", "swivel_angle",
    "swivel_angle_batch",
]
