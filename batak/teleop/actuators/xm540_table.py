"""The XM540-W270 control table entries batak uses, and its units (one copy for host and emulator).

From ROBOTIS' XM540-W270 e-manual (the XM540 series share the layout): the EEPROM area (0-63)
is writable only with torque off; every multi-byte value is little-endian; present current,
velocity and position, goal current and velocity, homing offset and bus watchdog are signed.
Units: position 4096 per revolution (0.088 deg), 2048 = the horn's centre = angle 0 here;
velocity 0.229 rpm; current 2.69 mA; bus watchdog 20 ms; return delay 2 us.
"""

from __future__ import annotations

import math

MODEL_XM540_W270 = 1120

# (address, size, signed)
MODEL_NUMBER = (0, 2, False)
FIRMWARE_VERSION = (6, 1, False)
ID = (7, 1, False)
BAUD_RATE = (8, 1, False)
RETURN_DELAY_TIME = (9, 1, False)
DRIVE_MODE = (10, 1, False)
OPERATING_MODE = (11, 1, False)
HOMING_OFFSET = (20, 4, True)
TEMPERATURE_LIMIT = (31, 1, False)
CURRENT_LIMIT = (38, 2, False)
VELOCITY_LIMIT = (44, 4, False)
MAX_POSITION_LIMIT = (48, 4, False)
MIN_POSITION_LIMIT = (52, 4, False)
SHUTDOWN = (63, 1, False)
TORQUE_ENABLE = (64, 1, False)
STATUS_RETURN_LEVEL = (68, 1, False)
HARDWARE_ERROR_STATUS = (70, 1, False)
POSITION_D_GAIN = (80, 2, False)
POSITION_I_GAIN = (82, 2, False)
POSITION_P_GAIN = (84, 2, False)
FEEDFORWARD_2ND_GAIN = (88, 2, False)
FEEDFORWARD_1ST_GAIN = (90, 2, False)
BUS_WATCHDOG = (98, 1, True)
GOAL_CURRENT = (102, 2, True)
GOAL_VELOCITY = (104, 4, True)
PROFILE_ACCELERATION = (108, 4, False)
PROFILE_VELOCITY = (112, 4, False)
GOAL_POSITION = (116, 4, False)
REALTIME_TICK = (120, 2, False)
MOVING = (122, 1, False)
PRESENT_CURRENT = (126, 2, True)
PRESENT_VELOCITY = (128, 4, True)
PRESENT_POSITION = (132, 4, True)
PRESENT_INPUT_VOLTAGE = (144, 2, False)
PRESENT_TEMPERATURE = (146, 1, False)
INDIRECT_ADDRESS_1 = 168   # 28 entries of 2 bytes: the address each indirect data byte mirrors
INDIRECT_DATA_1 = 224      # 28 bytes
INDIRECT_COUNT = 28
EEPROM_END = 64            # addresses below are EEPROM (torque must be off to write)
TABLE_SIZE = 256

OPERATING_MODES = {"current": 0, "velocity": 1, "position": 3, "extended_position": 4,
                   "current_based_position": 5, "pwm": 16}

# Hardware Error Status bits (address 70) and what they mean
HW_INPUT_VOLTAGE, HW_OVERHEATING, HW_ENCODER, HW_ELECTRICAL_SHOCK, HW_OVERLOAD = 1, 4, 8, 16, 32
HW_ERROR_NAMES = {HW_INPUT_VOLTAGE: "input voltage error", HW_OVERHEATING: "overheating error",
                  HW_ENCODER: "motor encoder error", HW_ELECTRICAL_SHOCK: "electrical shock error",
                  HW_OVERLOAD: "overload error"}

# The per-tick read, mirrored into indirect data so one sync read carries all of it
FEEDBACK_ORDER = (HARDWARE_ERROR_STATUS, BUS_WATCHDOG, PRESENT_CURRENT, PRESENT_VELOCITY,
                  PRESENT_POSITION)

COUNTS_PER_REV = 4096
CENTRE = 2048
RAD_PER_COUNT = 2.0 * math.pi / COUNTS_PER_REV
RAD_S_PER_VELOCITY = 0.229 * 2.0 * math.pi / 60.0
AMPS_PER_CURRENT = 0.00269
WATCHDOG_S = 0.020


def hardware_error_text(bits: int) -> str:
    names = [n for b, n in HW_ERROR_NAMES.items() if bits & b]
    return ", ".join(names) if names else f"hardware error status 0x{bits:02x}"


def to_counts(angle: float) -> int:
    return CENTRE + round(angle / RAD_PER_COUNT)


def from_counts(counts: int) -> float:
    return (counts - CENTRE) * RAD_PER_COUNT


def signed(value: int, size: int) -> int:
    bit = 1 << (8 * size - 1)
    return (value & (bit - 1)) - (value & bit)
