"""Step-response metrics per DoF, for the robot and for a human (the paper's controller tuning).

The paper tuned the robot's controller until each of its four DoFs responded to a step as fast as
or faster than the fastest subject's 16 step responses. ``step_metrics`` measures one response
(10-90 % rise time, overshoot, 2 % settling time, steady-state error); ``robot_step_traces`` steps
each robot DoF through the transmission, the PD controller and the simulated arm
(``robot_step_responses``: their metrics); ``compare_with_human`` says, per DoF, whether the
robot matches or beats the human.

In the simulated arm yaw and roll respond identically: the differential drives both from the
same two XM540s (phi1,2 = N (theta1 +- theta2)), the rig gives both motors the same link
inertia, and the model has no gravity and no inertial coupling, so a yaw step and a roll step
load each motor alike. Coulomb friction stops a PD-held motor anywhere within tau_c / kp of its
command (0.25 / 40 = 6.25 mrad for the XM540s), so the differential's steps stop short of the
target by up to that: the steady-state error the metrics report.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from batak.teleop.robot_sim import SimulatedRobot

DOF_NAMES = ("yaw", "roll", "pitch", "elbow")
DEFAULT_AMPLITUDES = (0.3, 0.3, 0.5, 0.5)
"""Step sizes (rad) per DoF when no human response sets them."""


@dataclass(frozen=True)
class StepMetrics:
    rise_time: float  # s, 10 % -> 90 % of the step (nan if never reached)
    overshoot: float  # fraction of the step beyond the final value
    settling_time: float  # s, last entry into the +-band around the final value
    amplitude: float
    steady_state_error: float = 0.0  # fraction of the step still missing at the end (mean of
    # the last 5 % of the samples), so 0.01 = levels at 0.99


def step_metrics(t, y, y0: float | None = None, y_final: float | None = None,
                 band: float = 0.02) -> StepMetrics:
    """Metrics of one step response y(t); the step starts at t[0]."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    y0 = float(y[0]) if y0 is None else float(y0)
    tail = float(np.mean(y[-max(1, len(y) // 20):]))
    yf = tail if y_final is None else float(y_final)
    amp = yf - y0
    if abs(amp) < 1e-12:
        return StepMetrics(math.nan, 0.0, 0.0, 0.0, 0.0)
    z = (y - y0) / amp
    t0 = t[0]

    def first_cross(level):
        idx = np.nonzero(z >= level)[0]
        if len(idx) == 0:
            return math.nan
        i = int(idx[0])
        if i == 0:
            return float(t[0])
        # linear interpolation between samples for sub-sample accuracy
        f = (level - z[i - 1]) / (z[i] - z[i - 1])
        return float(t[i - 1] + f * (t[i] - t[i - 1]))

    rise = first_cross(0.9) - first_cross(0.1)
    overshoot = max(0.0, float(np.max(z)) - 1.0)
    outside = np.nonzero(np.abs(z - 1.0) > band)[0]
    if len(outside) == 0:
        settle = 0.0
    elif outside[-1] == len(z) - 1:
        settle = math.nan
    else:
        settle = float(t[outside[-1] + 1] - t0)
    return StepMetrics(rise, overshoot, settle, amp, 1.0 - (tail - y0) / amp)


def robot_step_traces(rig, amplitudes=DEFAULT_AMPLITUDES, duration_s: float = 0.6,
                      theta0=(0.0, 0.3, 0.8, 1.0)) -> dict[str, tuple]:
    """Step each robot DoF alone (others held) from ``theta0``: per DoF (t, theta, start,
    target), t from the step (s, 0 included) at the loop's rate."""
    tr = rig.transmission
    n = round(duration_s * rig.loop.rate_hz)
    t = np.arange(0, n + 1) * rig.loop.period_s
    out = {}
    for dof in range(4):
        robot = SimulatedRobot(rig.controller(), tr, rig.loop.rate_hz, rig.sim_substeps, 1e9,
                               theta0)
        target = list(theta0)
        target[dof] += amplitudes[dof]
        phi_cmd = np.tile(tr.phi_from_theta(target), (n, 1))
        phi, _ = robot.simulate(phi_cmd, np.zeros((n, 4)))
        theta = np.concatenate([[theta0[dof]], tr.theta_from_phi_batch(phi)[:, dof]])
        out[DOF_NAMES[dof]] = (t, theta, theta0[dof], target[dof])
    return out


def robot_step_responses(rig, **kw) -> dict[str, StepMetrics]:
    """``step_metrics`` of each ``robot_step_traces`` response, against its target."""
    return {dof: step_metrics(t, y, y0, yf)
            for dof, (t, y, y0, yf) in robot_step_traces(rig, **kw).items()}


def compare_with_human(robot: dict[str, StepMetrics], human: dict[str, list[StepMetrics]]) -> dict:
    """Per DoF: the robot's rise time against the human's responses (complete movements, see
    ``batak.analysis.step_responses``): ``matches_or_beats`` if the robot rises no slower than
    the fastest of them, ``beats_median`` if no slower than their median; None without any."""
    out = {}
    for dof, rm in robot.items():
        hs = [h for h in human.get(dof, []) if math.isfinite(h.rise_time)]
        if not hs or not math.isfinite(rm.rise_time):
            out[dof] = {"robot": asdict(rm), "human_fastest": None, "matches_or_beats": None,
                        "beats_median": None}
            continue
        fastest = min(hs, key=lambda m: m.rise_time)
        rises = np.array([h.rise_time for h in hs])
        out[dof] = {
            "robot": asdict(rm),
            "human_fastest": asdict(fastest),
            "human_median_rise_time": float(np.median(rises)),
            "human_rise_q25": float(np.quantile(rises, 0.25)),
            "human_rise_q75": float(np.quantile(rises, 0.75)),
            "human_median_overshoot": float(np.median([h.overshoot for h in hs])),
            "human_median_settling_time": float(np.median([h.settling_time for h in hs])),
            "matches_or_beats": bool(rm.rise_time <= fastest.rise_time),
            "beats_median": bool(rm.rise_time <= np.median(rises)),
        }
    return out
