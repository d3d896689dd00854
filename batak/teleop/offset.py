"""The orientational-offset experiment of the paper, for the three mappings.

The pilot sweeps the fist horizontally in the frontal plane (x and z fixed, y varying) with the
shoulder roll held at theta_H2 = 45 deg and then at 0 deg. Each mapping turns the sweep into robot
commands; both end-effector paths are made nondimensional (divided by the arm length L_i) and the
orientation of each path is its principal direction (SVD of the centred points). The offset is the
angle between the two directions: in 3-D, in the frontal view (y-z) and in the top view (x-y).
Robot paths are kinematic (FK of the commands), so the numbers isolate the mapping.
"""

from __future__ import annotations

import math

import numpy as np

from batak.teleop import arm
from batak.teleop.arm import ArmGeometry
from batak.teleop.mappings import MAPPINGS

SWEEP_PITCH = math.radians(50.0)
SWEEP_ELBOW = math.radians(70.0)


def frontal_sweep(human: ArmGeometry, roll: float, half_width: float = 0.2, n: int = 201,
                  pitch: float = SWEEP_PITCH, elbow: float = SWEEP_ELBOW) -> np.ndarray:
    """theta_H (n, 4) moving the fist along y through the pose (0, roll, pitch, elbow), roll fixed.

    ``half_width`` is in units of the human arm length.
    """
    W0 = arm.end_effector(human, (0.0, roll, pitch, elbow))
    ys = W0[1] + np.linspace(-half_width, half_width, n) * human.length
    out = np.empty((n, 4))
    # Walk outward from the centre so each solution picks the yaw nearest its neighbour.
    mid = n // 2
    for order in (range(mid, n), range(mid, -1, -1)):
        hint = 0.0
        for k in order:
            out[k] = arm.ik_fixed_roll(human, (W0[0], ys[k], W0[2]), roll, 1.0, hint)
            hint = out[k][0]
    return out


def _direction(P: np.ndarray) -> np.ndarray:
    c = P - P.mean(axis=0)
    return np.linalg.svd(c, full_matrices=False)[2][0]


def _angle_between(a: np.ndarray, b: np.ndarray) -> float:
    """Unsigned angle (deg) between two undirected lines."""
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    if na < 1e-12 or nb < 1e-12:
        return 0.0
    return math.degrees(math.acos(min(1.0, abs(float(a @ b)) / (na * nb))))


def _view_angle(P: np.ndarray, i: int, j: int) -> float:
    d = _direction(P[:, [i, j]])
    return math.degrees(math.atan2(d[1], d[0]))


def _signed_line_diff(a: float, b: float) -> float:
    return (a - b + 90.0) % 180.0 - 90.0


def orientation_offsets(human: ArmGeometry, robot: ArmGeometry, rolls_deg=(45.0, 0.0),
                        mappings=("joint", "task", "task3d"), n: int = 201) -> list[dict]:
    """One row per (roll, mapping): offsets in degrees and the largest nondimensional gap."""
    rows = []
    for roll_deg in rolls_deg:
        th = frontal_sweep(human, math.radians(roll_deg), n=n)
        H = arm.end_effector_batch(human, th) / human.length
        for name in mappings:
            m = MAPPINGS[name](human, robot)
            R = arm.end_effector_batch(robot, m.command_batch(th)) / robot.length
            dh, dr = _direction(H), _direction(R)
            rows.append(
                {
                    "theta_h2_deg": roll_deg,
                    "mapping": name,
                    "offset_3d_deg": round(_angle_between(dh, dr), 3),
                    "offset_frontal_deg": round(
                        _signed_line_diff(_view_angle(R, 1, 2), _view_angle(H, 1, 2)), 3),
                    "offset_top_deg": round(
                        _signed_line_diff(_view_angle(R, 0, 1), _view_angle(H, 0, 1)), 3),
                    "max_gap_nd": round(float(np.max(np.linalg.norm(R - H, axis=1))), 4),
                }
            )
    return rows


def format_offsets(rows: list[dict]) -> str:
    head = f"{'theta_H2':>8} {'mapping':>8} {'3-D':>8} {'frontal':>8} {'top':>8} {'max gap':>8}"
    lines = [head]
    for r in rows:
        lines.append(
            f"{r['theta_h2_deg']:>8.0f} {r['mapping']:>8} {r['offset_3d_deg']:>8.2f} "
            f"{r['offset_frontal_deg']:>8.2f} {r['offset_top_deg']:>8.2f} {r['max_gap_nd']:>8.4f}"
        )
    return "\n".join(lines)
