"""The paper's Fig. 9 for a rig: why subjects reach higher under the joint mapping, and why the
nondimensional paths of subject and robot are rotated against each other (batak/teleop/OFFSETS.md).

Three figures, all kinematic (the rig's arms and linkage, no study data but the subjects' mean
arm): ``mean_arm_heights`` (left image: the mean arm's pose for the robot's targets under each
mapping), ``offset_sweeps`` (middle: the frontal sweeps at theta_H2 = 45 and 0 deg) and
``offset_angles`` (right: how theta_H1 and theta_H3 change along them). Each sweep is read
through the rig's linkage with both shoulder gimbals, the ideal one and the twisting one.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from batak.analysis.figures import HUMAN_COLOUR, mapping_colours, save
from batak.teleop import arm
from batak.teleop.arm import ArmGeometry
from batak.teleop.linkage import GIMBALS
from batak.teleop.offset import orientation_offsets, sweep
from batak.teleop.rig import Rig

ROLLS_DEG = (45.0, 0.0)
MAPPINGS = ("joint", "task")
COLOURS = {"joint": "#1f77b4", "task": "#ff7f0e"}
"""Mapping colours when no study gives them (a report passes its own, so colours agree)."""
ROBOT_COLOUR = "k"
GIMBAL_TITLES = {"yaw_roll": "yaw-roll gimbal (eq. 1 exact)",
                 "roll_yaw": "roll-yaw gimbal (D frame twists)"}


def mean_arm(rig: Rig, subjects: pd.DataFrame | None) -> ArmGeometry:
    """The subjects' mean arm (mean L1, upper arm and forearm), else the rig's human arm."""
    if subjects is None or not len(subjects):
        return rig.human
    return ArmGeometry(float(subjects["l1_m"].mean()), float(subjects["upper_arm_m"].mean()),
                       float(subjects["forearm_m"].mean()), rig.human.elbow_max)


def human_pose_for(mapping: str, human: ArmGeometry, robot: ArmGeometry, theta_r) -> tuple:
    """The human pose that commands the robot pose ``theta_r`` under ``mapping`` (the inverse of
    eq. 4, or of eqs. 5-6 on the human's elbow branch)."""
    if mapping == "joint":
        return tuple(theta_r)
    X, Y = arm.workplane_point(robot, theta_r[2], theta_r[3])
    s = human.length / robot.length
    return (theta_r[0], theta_r[1], *arm.planar_ik(human, s * X, s * Y, theta_r[3]))


def arm_heights(rig: Rig, human: ArmGeometry) -> pd.DataFrame:
    """Per robot target: the robot's nondimensional fist height and the human's under each
    mapping when the robot reaches the target centre with its roll at 0."""
    rows = []
    for name, centre in rig.robot_targets.centres().items():
        th_r = arm.ik_fixed_roll(rig.robot, centre, 0.0)
        row = {"target": name,
               "robot_height_ndl": arm.end_effector(rig.robot, th_r)[2] / rig.robot.length}
        for m in MAPPINGS:
            W = arm.end_effector(human, human_pose_for(m, human, rig.robot, th_r))
            row[f"human_height_{m}_ndl"] = W[2] / human.length
        rows.append(row)
    return pd.DataFrame(rows).round(4)


def _chain(geom: ArmGeometry, theta) -> np.ndarray:
    return np.array([(0.0, 0.0, 0.0), *arm.forward(geom, theta)]) / geom.length


def draw_mean_arm_heights(rig: Rig, human: ArmGeometry, stem: Path,
                          colours: dict[str, str] = COLOURS) -> list[Path]:
    """Sagittal view: the robot reaching its top and bottom middle targets and the mean human
    arm that commands it under each mapping, all divided by their arm lengths."""
    centres = rig.robot_targets.centres()
    fig, axes = plt.subplots(1, 2, figsize=(8, 4.2), sharey=True)
    for ax, name in zip(axes, ("TM", "BM"), strict=True):
        th_r = arm.ik_fixed_roll(rig.robot, centres[name], 0.0)
        p = _chain(rig.robot, th_r)
        ax.plot(p[:, 0], p[:, 2], "o-", color=ROBOT_COLOUR, lw=2.2, label="robot")
        seen = [p]
        for m in MAPPINGS:
            p = _chain(human, human_pose_for(m, human, rig.robot, th_r))
            seen.append(p)
            ax.plot(p[:, 0], p[:, 2], "o--", color=colours[m], lw=1.2, ms=3,
                    label=f"mean subject, {m} mapping (fist z/L = {p[-1, 2]:.3f})")
        ax.plot([0.0], [0.0], "k+", ms=8)  # the shoulder O
        ax.set_title(f"robot at target {name}", fontsize=9)
        pts = np.concatenate(seen)
        lo, hi = pts.min(axis=0) - 0.05, pts.max(axis=0) + 0.05
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(min(lo[2], -0.5), max(hi[2], 0.2))
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("x/L (forward)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6, loc="lower left")
    axes[0].set_ylabel("z/L (up)")
    fig.tight_layout()
    fig.suptitle("Height of the mean arm under each mapping (sagittal view, from the right)",
                 y=1.03, fontsize=10)
    return save(fig, stem)


def draw_offset_sweeps(rig: Rig, human: ArmGeometry, stem: Path,
                       colours: dict[str, str] = COLOURS) -> tuple[list[Path], list]:
    """Frontal view of the horizontal sweeps, each path centred on its mean: rows = linkage
    gimbal, columns = theta_H2. Returns the files and the sweeps drawn."""
    fig, axes = plt.subplots(len(GIMBALS), len(ROLLS_DEG), figsize=(9, 6.4), squeeze=False)
    sweeps = []
    for i, gimbal in enumerate(GIMBALS):
        for j, roll in enumerate(ROLLS_DEG):
            sw = sweep(human, rig.robot, rig.linkage, roll, gimbal, MAPPINGS)
            sweeps.append(sw)
            ax = axes[i, j]
            H = sw.human_ndl - sw.human_ndl.mean(axis=0)
            ax.plot(H[:, 1], H[:, 2], color=HUMAN_COLOUR, lw=2.4, label="subject's fist")
            for m in MAPPINGS:
                R = sw.robot_ndl[m] - sw.robot_ndl[m].mean(axis=0)
                ax.plot(R[:, 1], R[:, 2], color=colours[m], lw=1.2, label=f"robot, {m}")
            ax.set_aspect("equal", adjustable="datalim")
            ax.invert_xaxis()  # y is left: seen from behind the subject, left is on the left
            ax.grid(alpha=0.3)
            ax.set_title(f"theta_H2 = {roll:.0f} deg, {GIMBAL_TITLES[gimbal]}", fontsize=8)
            ax.set_xlabel("y/L, centred (left <- -> right)")
            ax.set_ylabel("z/L, centred")
            ax.legend(fontsize=6, loc="upper left")
    fig.tight_layout()
    fig.suptitle("Orientational offset: horizontal frontal-plane sweeps (frontal view)",
                 y=1.02, fontsize=10)
    return save(fig, stem), sweeps


def draw_offset_angles(human: ArmGeometry, sweeps: list, stem: Path) -> list[Path]:
    """theta_H1 and theta_H3 as the linkage reports them, relative to the sweep's centre,
    against the fist's sideways position: one panel per gimbal."""
    fig, axes = plt.subplots(1, len(GIMBALS), figsize=(9, 3.4), sharey=True, squeeze=False)
    styles = {45.0: "-", 0.0: ":"}
    for ax, gimbal in zip(axes[0], GIMBALS, strict=True):
        for sw in (s for s in sweeps if s.gimbal == gimbal):
            y = sw.human_ndl[:, 1] - sw.human_ndl[len(sw.human_ndl) // 2, 1]
            mid = sw.theta_h[len(sw.theta_h) // 2]
            for k, colour in ((0, "#9467bd"), (2, "#8c564b")):
                d = np.degrees(sw.theta_h[:, k] - mid[k])
                ax.plot(y, d, styles[sw.roll_deg], color=colour,
                        label=f"theta_H{k + 1}, theta_H2 = {sw.roll_deg:.0f} deg "
                              f"(span {np.ptp(d):.1f} deg)")
        ax.set_title(GIMBAL_TITLES[gimbal], fontsize=9)
        ax.set_xlabel("fist y/L from the sweep's centre")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
    axes[0, 0].set_ylabel("change from the centre (deg)")
    fig.tight_layout()
    fig.suptitle("Joint angles along the sweeps, as the linkage reports them", y=1.03,
                 fontsize=10)
    return save(fig, stem)


BLINDED = ("## Why paths differ between subject and robot (the paper's Fig. 9)\n\n"
           "_Drawn after a recorded unblinding: these figures name the mappings, and beside the "
           "trajectory figures they would tell which code is which. `batak teleop offsets` "
           "gives the rig's numbers._\n")


def report_part(rig: Rig, data, fig_dir: Path,
                table_dir: Path) -> tuple[list[Path], dict[str, pd.DataFrame], str]:
    """``write_fig9`` for the report of ``data`` (a StudyData), or only a note while blinded."""
    if data.blinded:
        return [], {}, BLINDED
    colours = {**COLOURS, **mapping_colours(data)}
    return write_fig9(rig, data.subjects, fig_dir, table_dir, colours)


def write_fig9(rig: Rig, subjects: pd.DataFrame | None, fig_dir: Path, table_dir: Path,
               colours: dict[str, str] = COLOURS
               ) -> tuple[list[Path], dict[str, pd.DataFrame], str]:
    """The three figures and their tables (CSV), and the page's section."""
    human = mean_arm(rig, subjects)
    heights = arm_heights(rig, human)
    offsets = pd.DataFrame(orientation_offsets(human, rig.robot, rig.linkage, ROLLS_DEG,
                                               MAPPINGS))
    tables = {"fig9_arm_heights": heights, "fig9_offsets": offsets}
    for name, df in tables.items():
        df.to_csv(table_dir / f"{name}.csv", index=False)
    paths = draw_mean_arm_heights(rig, human, fig_dir / "fig9_arm_heights", colours)
    sweep_paths, sweeps = draw_offset_sweeps(rig, human, fig_dir / "fig9_offset_sweeps",
                                             colours)
    paths += sweep_paths + draw_offset_angles(human, sweeps, fig_dir / "fig9_offset_angles")
    return paths, tables, _section(human, heights, offsets)


def _section(human: ArmGeometry, heights: pd.DataFrame, offsets: pd.DataFrame) -> str:
    from batak.analysis.report_sections import md_table  # the page's one table format

    arm_text = (f"mean subject arm: L1 {human.L1:.3f} m, upper arm {human.upper:.3f} m, "
                f"forearm {human.forearm:.3f} m")
    keep = ["linkage", "theta_h2_deg", "mapping", "offset_frontal_deg", "offset_top_deg",
            "d_theta_h1_deg", "d_theta_h3_deg"]
    return "\n".join([
        "## Why paths differ between subject and robot (the paper's Fig. 9, rig kinematics)\n",
        f"Kinematic, not measured: the rig's robot and linkage with the {arm_text}. "
        "Lengths divided by each arm's length L; the subject's fist path is its true path, the "
        "robot follows theta_H as the linkage's encoders and eq. 1 report it. Explained in "
        "batak/teleop/OFFSETS.md.\n",
        "![Mean arm heights](figures/fig9_arm_heights.png)\n",
        "*Left: the robot (black) at its top and bottom middle targets and the mean subject arm "
        "that commands it under each mapping, sagittal view from the right, x forward, z up. "
        "Under the joint mapping the subject's fist sits higher, because the subject's forearm "
        "is longer than the upper arm and the robot's shorter.* "
        "([SVG](figures/fig9_arm_heights.svg))\n",
        md_table(heights),
        "![Offset sweeps](figures/fig9_offset_sweeps.png)\n",
        "*Middle: the fist swept horizontally in the frontal plane (x, z fixed) with theta_H2 "
        "held at 45 and at 0 deg; frontal view as the subject sees the board, each path centred "
        "on its mean, equal axes. Top row: a linkage whose shoulder gimbal has the topological "
        "arm's yaw-then-roll order (eq. 1 exact); bottom row: roll-then-yaw, whose D frame "
        "twists about the pitch axis, read by q6 as theta_H3.* "
        "([SVG](figures/fig9_offset_sweeps.svg))\n",
        "![Offset angles](figures/fig9_offset_angles.png)\n",
        "*Right: theta_H1 and theta_H3 along the sweeps as the linkage reports them, relative "
        "to the sweep's centre (solid 45 deg, dotted 0 deg).* "
        "([SVG](figures/fig9_offset_angles.svg))\n",
        md_table(offsets[keep]),
    ])


