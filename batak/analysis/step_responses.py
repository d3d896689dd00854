"""Step responses per DoF, the robot's against the benchmark subject's (the paper's Fig. 7).

The paper tuned the robot until each DoF responded to a step as fast as or faster than the 16 step
responses of the subject fastest at RxnM in the human section. A human "step" is a reaching
movement, so each response is cut on the movement itself, not on a fixed window after the light:

* motion onset: the last sample before the arm's peak joint speed (the largest |d theta/dt| over
  the four DoFs) at which that speed is below ``ONSET_FRACTION`` (5 %) of the peak, the usual
  threshold of movement onset in motor control;
* end: the first sample after both the peak and the hit at which the speed is below
  ``END_FRACTION`` (1 %) of the peak (the fist has come to rest on the target; a real or
  simulated subject then dwells and returns), within ``AFTER_HIT_S`` of the hit; a movement
  still going then is left out (incomplete).

Each DoF's step runs from its value at motion onset to its value at the end; responses are aligned
at motion onset (t = 0) and normalised, z = (theta - theta_onset) / step. DoFs that move less than
``MIN_STEP_RAD`` in a response are not a step of that DoF and are skipped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from batak.analysis.figures import HUMAN_COLOUR, save
from batak.teleop.rig import Rig, load_rig
from batak.teleop.step_response import (
    DEFAULT_AMPLITUDES,
    DOF_NAMES,
    StepMetrics,
    compare_with_human,
    robot_step_traces,
    step_metrics,
)

ONSET_FRACTION = 0.05
"""Motion onset: the arm's joint speed below this fraction of its peak."""
END_FRACTION = 0.01
"""At rest: the speed below this fraction of the peak (a 5 % cut would end an exponential
approach at 95 % of its step)."""
AFTER_HIT_S = 0.5
"""How long after the hit a movement may take to come to rest (and the samples read for it)."""
MIN_STEP_RAD = 0.05
MAX_RESPONSES = 16
"""Responses per DoF, the latest first: the paper benchmarked 16."""
JOINTS = [f"theta_h{i + 1}" for i in range(len(DOF_NAMES))]


@dataclass(frozen=True)
class StepCurve:
    """One step response, normalised: z = (theta - theta0) / step, t from the step's start (s);
    for a human, samples before motion onset (t < 0) are kept for the figure, not the metrics."""

    dof: str
    t: np.ndarray
    z: np.ndarray
    metrics: StepMetrics


def robot_step_curves(rig: Rig | None = None, like: list[StepCurve] | None = None
                      ) -> list[StepCurve]:
    """``robot_step_traces`` (transmission, PD control, simulated arm), normalised to plot.

    ``like``: human responses whose median step size (per DoF, in the same direction as the
    default step) the robot's steps take, so that a speed-limited actuator is compared at the
    same amplitude; DoFs without one keep the default amplitude.
    """
    amplitudes = list(DEFAULT_AMPLITUDES)
    for i, dof in enumerate(DOF_NAMES):
        steps = [abs(c.metrics.amplitude) for c in like or [] if c.dof == dof]
        if steps:
            amplitudes[i] = float(np.median(steps))
    out = []
    for dof, (t, y, y0, yf) in robot_step_traces(rig or load_rig(), amplitudes).items():
        out.append(StepCurve(dof, t, (y - y0) / (yf - y0), step_metrics(t, y, y0, yf)))
    return out


def movement_span(t: np.ndarray, joints: np.ndarray, hit_t: float) -> tuple[int, int] | None:
    """Row indices (onset, end) of the movement that made the hit at ``hit_t`` in joint samples
    (n, k) at times t (from the light to at least the rest after the hit), or None when the arm
    did not move, or had not come to rest in the samples given."""
    if len(t) < 3:
        return None
    speed = np.max(np.abs(np.gradient(joints, t, axis=0)), axis=1)
    before = np.nonzero(t <= hit_t)[0]
    if not len(before) or not np.isfinite(speed).all():
        return None
    peak = int(np.argmax(speed[:before[-1] + 1]))
    slow = speed < ONSET_FRACTION * speed[peak]
    if speed[peak] <= 0 or not slow[:peak].any():
        return None
    onset = int(np.nonzero(slow[:peak])[0][-1])
    rest = speed < END_FRACTION * speed[peak]
    after = np.nonzero(rest & (np.arange(len(t)) > peak) & (t >= hit_t))[0]
    return None if not len(after) else (onset, int(after[0]))


def human_step_curves(samples: pd.DataFrame, onsets: pd.DataFrame, max_n: int = MAX_RESPONSES,
                      min_step_rad: float = MIN_STEP_RAD,
                      after_hit_s: float = AFTER_HIT_S) -> list[StepCurve]:
    """The human's joint movements in reaction-test hits, read as step responses.

    ``onsets``: session_id, onset_s (the light), hit_s of valid hits (host seconds), latest last.
    ``samples``: session_id, t_s and theta_h1..4 covering each light to ``after_hit_s`` past
    its hit. At most ``max_n`` responses per DoF, the latest first.
    """
    out: list[StepCurve] = []
    counts = dict.fromkeys(DOF_NAMES, 0)
    by_session = {}
    if len(onsets):
        wanted = samples["session_id"].isin(set(onsets["session_id"]))
        for sid, g in samples[wanted].groupby("session_id", sort=False):
            g = g.sort_values("t_s", kind="stable")
            by_session[sid] = (g["t_s"].to_numpy(float), g[JOINTS].to_numpy(float))
    for _, o in onsets.iloc[::-1].iterrows():
        if o["session_id"] not in by_session or min(counts.values()) >= max_n:
            continue
        t_all, y_all = by_session[o["session_id"]]
        lo, hi = np.searchsorted(t_all, [o["onset_s"], o["hit_s"] + after_hit_s])
        span = movement_span(t_all[lo:hi], y_all[lo:hi], o["hit_s"])
        if span is None:
            continue
        on, end = span
        t = t_all[lo:lo + end + 1] - t_all[lo + on]
        for i, dof in enumerate(DOF_NAMES):
            y = y_all[lo:lo + end + 1, i]
            step = y[end] - y[on]
            if counts[dof] >= max_n or not abs(step) >= min_step_rad:
                continue
            counts[dof] += 1
            out.append(StepCurve(dof, t, (y - y[on]) / step,
                                 step_metrics(t[on:], y[on:], y[on], y[end])))
    return out


def median_curve(curves: list[StepCurve], grid: np.ndarray) -> np.ndarray:
    """Quantiles 25, 50, 75 % (3, len(grid)) of the curves on ``grid``, each held at 0 before
    its first sample and at its final value (1) after its end."""
    z = np.array([np.interp(grid, c.t, c.z, left=0.0, right=c.z[-1]) for c in curves])
    return np.quantile(z, [0.25, 0.5, 0.75], axis=0)


def compare_steps(robot: list[StepCurve], human: list[StepCurve]) -> pd.DataFrame:
    """Per DoF: the robot's rise, overshoot, settling and steady-state error; the human's n,
    fastest and median rise (with its quartiles), median overshoot and settling; the verdicts."""
    table = compare_with_human({c.dof: c.metrics for c in robot},
                               {d: [c.metrics for c in human if c.dof == d] for d in DOF_NAMES})
    rows = []
    for dof, r in table.items():
        fastest = r["human_fastest"] or {}
        steps = [abs(c.metrics.amplitude) for c in human if c.dof == dof]
        rows.append({"dof": dof, "robot_step_rad": abs(r["robot"]["amplitude"]),
                     "human_median_step_rad": float(np.median(steps)) if steps else math.nan,
                     "robot_rise_s": r["robot"]["rise_time"],
                     "robot_overshoot": r["robot"]["overshoot"],
                     "robot_settling_s": r["robot"]["settling_time"],
                     "robot_steady_state_error": r["robot"]["steady_state_error"],
                     "human_n": sum(c.dof == dof for c in human),
                     "human_fastest_rise_s": fastest.get("rise_time", math.nan),
                     "human_median_rise_s": r.get("human_median_rise_time", math.nan),
                     "human_rise_q25_s": r.get("human_rise_q25", math.nan),
                     "human_rise_q75_s": r.get("human_rise_q75", math.nan),
                     "human_median_overshoot": r.get("human_median_overshoot", math.nan),
                     "human_median_settling_s": r.get("human_median_settling_time", math.nan),
                     "robot_matches_or_beats": r["matches_or_beats"],
                     "robot_beats_human_median": r["beats_median"]})
    return pd.DataFrame(rows)


def draw(robot: list[StepCurve], human: list[StepCurve], subject: str | None,
         stem: Path) -> list[Path]:
    """Per DoF: the benchmark subject's responses (thin grey), their median and 25-75 % band,
    and the robot's response to a commanded step, on one time axis from the step's start."""
    if not robot:
        return []
    fig, axes = plt.subplots(1, len(robot), figsize=(3.4 * len(robot), 3.4), sharey=True)
    t_max = max([c.t[-1] for c in human] or [c.t[-1] for c in robot]) + 0.05
    grid = np.linspace(-0.1, t_max, 400)
    who = f"subject {subject}" if subject else "human"
    for ax, rc in zip(axes, robot, strict=True):
        mine = [c for c in human if c.dof == rc.dof]
        for c in mine:
            ax.plot(c.t, c.z, color=HUMAN_COLOUR, lw=0.5, alpha=0.35)
        if mine:
            q25, q50, q75 = median_curve(mine, grid)
            ax.fill_between(grid, q25, q75, color=HUMAN_COLOUR, alpha=0.25, lw=0,
                            label="human 25-75 %")
            ax.plot(grid, q50, color="k", lw=1.4, label=f"{who}, median of {len(mine)}")
        ax.plot(rc.t, rc.z, color="#1f77b4", lw=1.6,
                label=f"robot (rise {1000 * rc.metrics.rise_time:.0f} ms)")
        ax.axhline(1.0, color="k", lw=0.5, ls=":")
        ax.axvline(0.0, color="k", lw=0.5, ls=":")
        ax.set_xlim(grid[0], grid[-1])
        ax.set_title(rc.dof + ("" if mine else " (no human step)"))
        ax.set_xlabel("time from motion onset / command (s)")
        ax.legend(fontsize=6, loc="lower right")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("normalised response (-)")
    fig.tight_layout()
    fig.suptitle("Step responses per degree of freedom", y=1.02)
    return save(fig, stem)


def section(subject: str | None, table: pd.DataFrame, drawn: bool, md_table) -> str:
    """The report's step-response section: whose responses, how they are cut, the table."""
    n = int(table["human_n"].sum()) if len(table) else 0
    who = (f"subject {subject}, the fastest in RxnM of the human section (lowest stable mean), "
           f"as in the paper; their latest valid RxnM hits, up to {MAX_RESPONSES} per DoF "
           f"({n} responses)" if subject else "no human RxnM hits yet")
    fig = ("![Step responses per DoF](figures/step_responses.png)\n\n"
           "*Step responses per DoF. Thin grey: each human response, aligned at motion onset; "
           "black: their pointwise median, grey band: 25-75 %; blue: the robot's response to a "
           "commanded step (simulated arm, rig gains). z = 1 is the final value (human: where "
           "the angle came to rest after the hit; robot: the commanded target).* "
           "([SVG](figures/step_responses.svg))\n" if drawn else "_No step responses._\n")
    return "\n".join([
        "## Step responses\n",
        f"Human benchmark: {who}. Each response is cut on the movement: from motion onset "
        f"(the arm's angular speed above {ONSET_FRACTION:.0%} of its peak) to the rest after "
        f"the hit (speed below {END_FRACTION:.0%} of the peak, within {AFTER_HIT_S} s); a DoF "
        f"moving less than {MIN_STEP_RAD} rad is not counted. The robot steps each DoF by the "
        "human's median step (its actuators are speed-limited, so rise time depends on the "
        "size). Rise 10-90 %, "
        "overshoot beyond the final value, settling into +-2 % (empty: never inside it); the "
        "robot's steady-state error is the fraction of the step missing at the end (Coulomb "
        "friction inside the PD's deadband). robot_matches_or_beats: robot rise <= the fastest "
        "human rise; robot_beats_human_median: <= the median. Yaw and roll share the "
        "differential's two motors: in the simulated arm (no gravity, no coupling) they respond "
        "identically to steps of one size.\n",
        fig,
        md_table(table),
    ])
