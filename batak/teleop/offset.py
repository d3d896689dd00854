"""The orientational-offset experiment of the paper, for the three mappings.

The pilot sweeps the fist horizontally in the frontal plane (x and z fixed, y varying) with the
shoulder roll held at theta_H2 = 45 deg and then at 0 deg. Each mapping turns the sweep into robot
commands; both end-effector paths are made nondimensional (divided by the arm length L_i) and the
orientation of each path is its principal direction (SVD of the centred points). The offset is the
angle between the two directions: in 3-D, in the frontal view (y-z) and in the top view (x-y).
Robot paths are kinematic (FK of the commands), so the numbers isolate the mapping and the linkage.

The human's path is the fist's true path (the paper computes it with the linkage's forward
kinematics); the robot is driven by theta_H as the linkage reports it: the encoders' angles for
the pose (``Linkage.encoder_angles``), quantised to counts, through eq. 1. With the yaw-roll
gimbal that theta_H is the pose itself; with the roll-yaw gimbal the pitch reading picks up the D
frame's twist, which is what makes the offset grow with theta_H2 (batak/teleop/OFFSETS.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from batak.teleop import arm
from batak.teleop.arm import ArmGeometry
from batak.teleop.linkage import GIMBALS, Linkage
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


@dataclass(frozen=True)
class Sweep:
    """One sweep of the offset experiment: the pose, what the linkage made of it, both paths."""

    roll_deg: float
    gimbal: str
    theta: np.ndarray  # (n, 4) the arm's topological pose along the sweep (rad)
    theta_h: np.ndarray  # (n, 4) theta_H from the encoders through eq. 1 (rad)
    human_ndl: np.ndarray  # (n, 3) the fist's path / L_H
    robot_ndl: dict[str, np.ndarray]  # mapping -> (n, 3) robot end-effector path / L_R


def sweep(human: ArmGeometry, robot: ArmGeometry, linkage: Linkage, roll_deg: float,
          gimbal: str = "yaw_roll", mappings=("joint", "task", "task3d"), n: int = 201) -> Sweep:
    """The frontal sweep at ``roll_deg`` through a linkage with ``gimbal``, under each mapping."""
    th = frontal_sweep(human, math.radians(roll_deg), n=n)
    th_h = linkage.theta_h_from_counts(linkage.counts_from_q(linkage.encoder_angles(th, gimbal)))
    H = arm.end_effector_batch(human, th) / human.length
    R = {name: arm.end_effector_batch(robot, MAPPINGS[name](human, robot).command_batch(th_h))
         / robot.length for name in mappings}
    return Sweep(roll_deg, gimbal, th, th_h, H, R)


def _span_deg(x: np.ndarray) -> float:
    return round(math.degrees(float(np.max(x) - np.min(x))), 3)


def orientation_offsets(human: ArmGeometry, robot: ArmGeometry, linkage: Linkage,
                        rolls_deg=(45.0, 0.0), mappings=("joint", "task", "task3d"),
                        gimbals=GIMBALS, n: int = 201) -> list[dict]:
    """One row per (gimbal, roll, mapping): offsets in degrees, the largest nondimensional gap,
    and how much theta_H1, theta_H2, theta_H3 change over the sweep as the linkage reports them."""
    rows = []
    for gimbal in gimbals:
        for roll_deg in rolls_deg:
            sw = sweep(human, robot, linkage, roll_deg, gimbal, mappings, n)
            H = sw.human_ndl
            spans = {f"d_theta_h{i + 1}_deg": _span_deg(sw.theta_h[:, i]) for i in range(3)}
            for name in mappings:
                R = sw.robot_ndl[name]
                dh, dr = _direction(H), _direction(R)
                rows.append(
                    {
                        "linkage": gimbal,
                        "theta_h2_deg": roll_deg,
                        "mapping": name,
                        "offset_3d_deg": round(_angle_between(dh, dr), 3),
                        "offset_frontal_deg": round(
                            _signed_line_diff(_view_angle(R, 1, 2), _view_angle(H, 1, 2)), 3),
                        "offset_top_deg": round(
                            _signed_line_diff(_view_angle(R, 0, 1), _view_angle(H, 0, 1)), 3),
                        "max_gap_nd": round(float(np.max(np.linalg.norm(R - H, axis=1))), 4),
                        **spans,
                    }
                )
    return rows


def format_offsets(rows: list[dict]) -> str:
    head = (f"{'linkage':>8} {'theta_H2':>8} {'mapping':>8} {'3-D':>7} {'frontal':>7} {'top':>7} "
            f"{'max gap':>7} {'dH1':>6} {'dH2':>6} {'dH3':>6}")
    lines = [head]
    for r in rows:
        lines.append(
            f"{r['linkage']:>8} {r['theta_h2_deg']:>8.0f} {r['mapping']:>8} "
            f"{r['offset_3d_deg']:>7.2f} {r['offset_frontal_deg']:>7.2f} "
            f"{r['offset_top_deg']:>7.2f} {r['max_gap_nd']:>7.4f} {r['d_theta_h1_deg']:>6.2f} "
            f"{r['d_theta_h2_deg']:>6.2f} {r['d_theta_h3_deg']:>6.2f}"
        )
    return "\n".join(lines)
