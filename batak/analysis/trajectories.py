"""Nondimensional end-effector paths, their shape, and step responses (paper Figs. 5 and 8).

Frame (``batak/teleop/arm.py``): x forward toward the target plane, y left, z up, origin at the
shoulder. Views: frontal = the y-z plane (as the subject sees the board), sagittal = the x-z plane
(from the side). Lengths are divided by the arm length L = upper arm + forearm of the subject
(human end-effector) or of the robot (robot end-effector), as in the paper.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from batak.teleop.rig import Rig, load_rig
from batak.teleop.robot_sim import SimulatedRobot
from batak.teleop.step_response import DOF_NAMES, StepMetrics, compare_with_human, step_metrics

VIEWS = {"frontal": ("y", "z"), "sagittal": ("x", "z")}
SYSTEMS = ("human", "robot")
COMBO_KEYS = ["subject", "section", "mapping", "test"]


def default_robot_length() -> float:
    """The robot's arm length L_R (upper arm + forearm) from the default rig file."""
    return load_rig().robot.length


def ndl_columns(system: str, axes: str = "xyz") -> list[str]:
    return [f"{system}_ee_{a}_ndl" for a in axes]


def path_length(points: np.ndarray) -> float:
    steps = np.diff(np.asarray(points, dtype=float), axis=0)
    return float(np.sum(np.linalg.norm(steps, axis=1)))


def straightness(points: np.ndarray, cuts: np.ndarray | None = None) -> float:
    """Path length over chord length (1 = straight), summed over segments split at ``cuts``.

    ``cuts`` are row indices where one movement ends and the next begins (the trial's strikes),
    so a Seq trial's corners do not count as curvature.
    """
    p = np.asarray(points, dtype=float)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) < 2:
        return math.nan
    bounds = [0, *sorted(int(c) for c in (cuts if cuts is not None else []) if 0 < c < len(p) - 1),
              len(p) - 1]
    length = chord = 0.0
    for a, b in itertools.pairwise(bounds):
        length += path_length(p[a:b + 1])
        chord += float(np.linalg.norm(p[b] - p[a]))
    return length / chord if chord > 1e-12 else math.nan


def principal_direction(points: np.ndarray) -> np.ndarray:
    """Unit vector of the largest spread of the points (first principal component)."""
    p = np.asarray(points, dtype=float)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) < 2:
        return np.full(p.shape[1] if p.ndim == 2 else 2, np.nan)
    _, sv, vt = np.linalg.svd(p - p.mean(axis=0), full_matrices=False)
    return vt[0] if sv[0] > 1e-9 else np.full(p.shape[1], np.nan)  # a point has no direction


def orientation_offset_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle (0-90 degrees) between the principal directions of two paths in one plane."""
    u, v = principal_direction(a), principal_direction(b)
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(v))):
        return math.nan
    return math.degrees(math.acos(min(1.0, abs(float(np.dot(u, v))))))


def last_trials(samples: pd.DataFrame, n_last: int = 5,
                trials: pd.DataFrame | None = None) -> pd.DataFrame:
    """Samples of the last ``n_last`` trials (in run order) of each testing combination.

    With ``trials`` (the trials table) the last trials are the last complete ones whether or
    not they have samples; without it, the last ones that have samples.
    """
    s = samples[samples["trial"].notna() & samples["test"].notna()]
    if not len(s):
        return s
    keep = last_trial_keys(trials if trials is not None else s, n_last,
                           complete_only=trials is not None)
    return s.merge(keep, on=[*COMBO_KEYS, "part", "trial"])


def last_trial_keys(trials: pd.DataFrame, n_last: int = 5,
                    complete_only: bool = True) -> pd.DataFrame:
    """(subject, section, mapping, test, part, trial) of the last ``n_last`` trials of each
    testing combination, in run order; of the complete ones when ``complete_only``."""
    if complete_only:
        trials = trials[trials["complete"].fillna(False).astype(bool)]
    keys = trials[[*COMBO_KEYS, "part", "trial"]].drop_duplicates()
    keys = keys.astype({"part": "Int64", "trial": "Int64"}).sort_values([*COMBO_KEYS, "part",
                                                                          "trial"])
    return keys.groupby(COMBO_KEYS).tail(n_last)


def trajectory_metrics(samples: pd.DataFrame, strikes_s: pd.DataFrame | None = None,
                       n_last: int = 5, trials: pd.DataFrame | None = None,
                       last: pd.DataFrame | None = None) -> pd.DataFrame:
    """Per trial of the last five: straightness and peak height (ndl) of each system's path,
    and the frontal and sagittal orientation offset between the human's and the robot's path.

    ``strikes_s``: columns session_id, t_s of the valid strikes, used to cut movements.
    ``last``: ``last_trials(samples, n_last, trials)`` when the caller has it already.
    """
    keys = [*COMBO_KEYS, "part", "trial"]
    last = last_trials(samples, n_last, trials) if last is None else last
    if not len(last):
        return pd.DataFrame()
    last = last[[*keys, "session_id", "t_s", *ndl_columns("human"), *ndl_columns("robot")]]
    strikes: dict[str, np.ndarray] = {}
    if strikes_s is not None and len(strikes_s):
        for sid, g in strikes_s.groupby("session_id", sort=False):
            strikes[sid] = g["t_s"].to_numpy(dtype=float)
    rows = []
    for key, g in last.groupby(keys):
        g = g.sort_values("t_s")
        t = g["t_s"].to_numpy()
        cuts = None
        if strikes_s is not None and len(strikes_s):
            mine = strikes.get(g["session_id"].iloc[0], np.zeros(0))
            cuts = np.searchsorted(t, mine[(mine > t[0]) & (mine < t[-1])])
        row = dict(zip(keys, key, strict=True))
        paths = {}
        for system in SYSTEMS:
            p = g[ndl_columns(system)].to_numpy(float)
            if np.isfinite(p).all(axis=1).sum() < 2:
                continue
            paths[system] = p
            row[f"{system}_straightness"] = straightness(p, cuts)
            row[f"{system}_peak_height_ndl"] = float(np.nanmax(p[:, 2]))
        for view, (h, v) in VIEWS.items():
            cols = ["xyz".index(h), "xyz".index(v)]
            row[f"offset_{view}_deg"] = (orientation_offset_deg(paths["human"][:, cols],
                                                                paths["robot"][:, cols])
                                         if len(paths) == 2 else math.nan)
        rows.append(row)
    return pd.DataFrame(rows)


# -- step responses -------------------------------------------------------------------------

@dataclass(frozen=True)
class StepCurve:
    """One step response, normalised: z = (theta - theta0) / step, t from the step (s)."""

    dof: str
    t: np.ndarray
    z: np.ndarray
    metrics: StepMetrics


def robot_step_curves(rig: Rig | None = None, amplitudes=(0.3, 0.3, 0.5, 0.5),
                      duration_s: float = 0.6, theta0=(0.0, 0.3, 0.8, 1.0)) -> list[StepCurve]:
    """Step each robot DoF alone through transmission, PD control and the simulated arm.

    Same set-up as ``teleop.step_response.robot_step_responses`` but keeps the curves to plot.
    """
    rig = rig or load_rig()
    tr = rig.transmission
    n = round(duration_s * rig.loop.rate_hz)
    t = np.arange(0, n + 1) * rig.loop.period_s
    out = []
    for dof in range(4):
        robot = SimulatedRobot(rig.controller(), tr, rig.loop.rate_hz, rig.sim_substeps, 1e9,
                               theta0)
        target = list(theta0)
        target[dof] += amplitudes[dof]
        phi, _ = robot.simulate(np.tile(tr.phi_from_theta(target), (n, 1)), np.zeros((n, 4)))
        theta = np.concatenate([[theta0[dof]], tr.theta_from_phi_batch(phi)[:, dof]])
        out.append(StepCurve(DOF_NAMES[dof], t, (theta - theta0[dof]) / amplitudes[dof],
                             step_metrics(t, theta, theta0[dof], target[dof])))
    return out


STEP_WINDOW_S = 0.6
"""How long after a reaction-test onset the human's joints are read as a step response."""


def human_step_curves(samples: pd.DataFrame, onsets: pd.DataFrame, max_n: int = 16,
                      window_s: float = STEP_WINDOW_S,
                      min_step_rad: float = 0.05) -> list[StepCurve]:
    """The human's joint movements after reaction-test onsets, read as step responses.

    ``onsets``: session_id, onset_s, hit_s of valid reaction-test hits (host seconds), latest
    last. The step is the joint's change from the onset to the strike; DoFs that moved less
    than ``min_step_rad`` are skipped. At most ``max_n`` responses per DoF (the paper used 16).
    """
    out: list[StepCurve] = []
    counts = dict.fromkeys(DOF_NAMES, 0)
    joints = [f"theta_h{i + 1}" for i in range(len(DOF_NAMES))]
    by_session = {}  # session -> (times in time order, their rows, the joint columns)
    if len(onsets):
        wanted = samples["session_id"].isin(set(onsets["session_id"]))
        for sid, g in samples[wanted].groupby("session_id", sort=False):
            t_all = g["t_s"].to_numpy(float)
            order = np.argsort(t_all, kind="stable")
            by_session[sid] = (t_all[order], order, t_all,
                               [g[c].to_numpy(float) for c in joints])
    for _, o in onsets.iloc[::-1].iterrows():
        if o["session_id"] not in by_session:
            continue
        t_sorted, order, t_all, ys = by_session[o["session_id"]]
        lo = np.searchsorted(t_sorted, o["onset_s"], side="left")
        hi = np.searchsorted(t_sorted, o["onset_s"] + window_s, side="right")
        rows = np.sort(order[lo:hi])  # in the samples' own order, as a mask keeps them
        if len(rows) < 3:
            continue
        t = t_all[rows] - o["onset_s"]
        at_hit = int(np.searchsorted(t, o["hit_s"] - o["onset_s"]).clip(0, len(t) - 1))
        for i, dof in enumerate(DOF_NAMES):
            y = ys[i][rows]
            step = y[at_hit] - y[0]
            if counts[dof] >= max_n or not np.isfinite(step) or abs(step) < min_step_rad:
                continue
            counts[dof] += 1
            out.append(StepCurve(dof, t, (y - y[0]) / step, step_metrics(t, y, y[0], y[at_hit])))
    return out


def compare_steps(robot: list[StepCurve], human: list[StepCurve]) -> pd.DataFrame:
    """Per DoF: robot rise time, overshoot and settling against the fastest human response."""
    table = compare_with_human({c.dof: c.metrics for c in robot},
                               {d: [c.metrics for c in human if c.dof == d] for d in DOF_NAMES})
    rows = []
    for dof, r in table.items():
        fastest = r["human_fastest"] or {}
        rows.append({"dof": dof, "robot_rise_s": r["robot"]["rise_time"],
                     "robot_overshoot": r["robot"]["overshoot"],
                     "robot_settling_s": r["robot"]["settling_time"],
                     "human_n": sum(c.dof == dof for c in human),
                     "human_fastest_rise_s": fastest.get("rise_time", math.nan),
                     "human_median_rise_s": r.get("human_median_rise_time", math.nan),
                     "robot_matches_or_beats": r["matches_or_beats"]})
    return pd.DataFrame(rows)
