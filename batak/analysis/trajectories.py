"""Nondimensional end-effector paths and their shape (paper Fig. 8); step responses are in
``step_responses``.

Frame (``batak/teleop/arm.py``): x forward toward the target plane, y left, z up, origin at the
shoulder. Views: frontal = the y-z plane (as the subject sees the board), sagittal = the x-z plane
(from the side). Lengths are divided by the arm length L = upper arm + forearm of the subject
(human end-effector) or of the robot (robot end-effector), as in the paper.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pandas as pd

from batak.teleop.rig import load_rig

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


REST_MIN_S = 0.02
"""The shortest stretch of slowness that counts as a rest: a reversal (an overshoot's apex)
passes through zero speed in an instant, a rest lasts (a Seq dwell is ~45 ms)."""


def rest_cuts(t: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Row indices where a path comes to rest between two movements: in each stretch slower
    than ONSET_FRACTION of the path's peak speed (the motor-control threshold of movement onset
    that the step responses use) for at least REST_MIN_S, its slowest sample; stretches at the
    path's ends are not between movements. A stroke then counts from rest to rest, whatever it
    overshoots or turns inside a target's sphere, and a return home is a stroke of its own."""
    from batak.analysis.step_responses import ONSET_FRACTION  # one threshold (its figures
    # import this module)

    p = np.asarray(points, dtype=float)
    t = np.asarray(t, dtype=float)
    dt = np.diff(t)
    with np.errstate(invalid="ignore", divide="ignore"):
        speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / dt
    finite = np.isfinite(speed)
    if not finite.any() or not np.nanmax(speed[finite]) > 0:
        return np.zeros(0, dtype=int)
    slow = np.where(finite, speed < ONSET_FRACTION * np.max(speed[finite]), False)
    edges = np.diff(np.concatenate(([0], slow.astype(np.int8), [0])))
    starts, ends = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]
    return np.array([a + int(np.argmin(speed[a:b])) for a, b in zip(starts, ends, strict=True)
                     if a > 0 and b < len(speed) and t[b] - t[a] >= REST_MIN_S], dtype=int)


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

    Straightness is that of the trial's strokes: each path is cut at the strikes and where it
    comes to rest (``rest_cuts``). ``strikes_s``: columns session_id, t_s of the valid strikes.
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
            mine = rest_cuts(t, p) if cuts is None else np.union1d(cuts, rest_cuts(t, p))
            row[f"{system}_straightness"] = straightness(p, mine)
            row[f"{system}_peak_height_ndl"] = float(np.nanmax(p[:, 2]))
        for view, (h, v) in VIEWS.items():
            cols = ["xyz".index(h), "xyz".index(v)]
            row[f"offset_{view}_deg"] = (orientation_offset_deg(paths["human"][:, cols],
                                                                paths["robot"][:, cols])
                                         if len(paths) == 2 else math.nan)
        rows.append(row)
    return pd.DataFrame(rows)


# -- mean paths ------------------------------------------------------------------------------

MEAN_PATH_POINTS = 50


def movements(hits: pd.DataFrame, to_host_s) -> pd.DataFrame:
    """One row per valid timed hit: the movement toward its target, [hit - rt, hit] in host
    seconds (reaction tests: from the onset; Seq: from the previous strike).

    ``to_host_s(session_ids, board_us)``: the board-to-host conversion (``tables.to_host_s``
    with the study's clock syncs).
    """
    ok = hits[hits["valid"].fillna(False).astype(bool) & hits["rt_ms"].notna()
              & hits["board_us"].notna()]
    board = ok["board_us"].astype(float)
    end = to_host_s(ok["session_id"], board)
    start = to_host_s(ok["session_id"], board - 1000 * ok["rt_ms"].astype(float))
    out = ok[[*COMBO_KEYS, "part", "trial", "session_id", "target"]].copy()
    out["start_s"], out["end_s"] = start.to_numpy(float), end.to_numpy(float)
    return out.reset_index(drop=True)


def mean_paths(last: pd.DataFrame, moves: pd.DataFrame,
               n_points: int = MEAN_PATH_POINTS) -> pd.DataFrame:
    """Per subject x section x mapping x test x target: the mean path toward that target.

    Each movement of the ``last`` trials (``last_trials``) is resampled at ``n_points``
    equal steps of its own duration (linear interpolation of each ndl coordinate), and
    the movements toward one target averaged point by point. Columns: the keys, target,
    n_moves, point (0 .. n_points - 1) and the human and robot ndl coordinates.
    """
    keys = [*COMBO_KEYS, "part", "trial"]
    coords = [*ndl_columns("human"), *ndl_columns("robot")]
    if not len(last) or not len(moves):
        return pd.DataFrame(columns=[*COMBO_KEYS, "target", "n_moves", "point", *coords])
    moves = moves.merge(last[keys].drop_duplicates().astype(
        {"part": "Int64", "trial": "Int64"}), on=keys)
    u = np.linspace(0.0, 1.0, n_points)
    by_trial = {key: g for key, g in moves.groupby(keys, sort=False)}
    paths: dict[tuple, list[np.ndarray]] = {}
    for key, g in last.groupby(keys, sort=False):
        mine = by_trial.get(key)
        if mine is None:
            continue
        g = g.sort_values("t_s")
        t = g["t_s"].to_numpy(float)
        values = g[coords].to_numpy(float)
        starts, ends = mine["start_s"].to_numpy(float), mine["end_s"].to_numpy(float)
        lo, hi = np.searchsorted(t, starts, "left"), np.searchsorted(t, ends, "right")
        for target, a, b, t0, t1 in zip(mine["target"], lo, hi, starts, ends, strict=True):
            if b - a < 2:
                continue
            tt = (t[a:b] - t0) / (t1 - t0)
            path = np.column_stack([np.interp(u, tt, values[a:b, c])
                                    for c in range(len(coords))])
            paths.setdefault((*key[:4], target), []).append(path)
    rows = []
    for key, group in paths.items():
        mean = np.stack(group).mean(axis=0)
        frame = pd.DataFrame(mean, columns=coords)
        frame.insert(0, "point", np.arange(n_points))
        frame.insert(0, "n_moves", len(group))
        for name, value in zip([*COMBO_KEYS, "target"][::-1], key[::-1], strict=True):
            frame.insert(0, name, value)
        rows.append(frame)
    return pd.concat(rows, ignore_index=True) if rows else mean_paths(last.iloc[:0], moves)
