"""The paper's findings (issue 14, part 3) measured on a simulated study's database.

Each finding is one number or comparison, computed with the analysis package's own tables
(stable means, per-trial means, trajectory metrics); the definitions are in
batak/sim/ASSUMPTIONS.md. ``python -m tests.simdriver.findings DB`` prints them.
"""

from __future__ import annotations

import sqlite3
import sys

import numpy as np
from scipy import stats

from batak.analysis import report as R
from batak.analysis import trajectories as TJ
from batak.analysis.export import StudyTables
from batak.analysis.load import load_samples
from batak.analysis.samples_table import samples_table
from batak.store import open_store
from batak.teleop.rig import load_rig


def _key(db: str) -> dict[str, str]:
    with sqlite3.connect(db) as c:  # the test reads the key: it is the unblinded analyst
        return dict(c.execute("select code, mapping from blinding_key"))


def measure(db: str) -> dict:
    key = _key(db)
    store = open_store(db)
    try:
        tables = StudyTables(store)
        trials, stable = tables["trials"], tables["stable"]
        trials = trials.assign(mapping=trials["mapping"].map(key).fillna("none"))
        stable = stable.assign(mapping=stable["mapping"].map(key).fillna("none"))
        out: dict = {}
        robot = stable[stable["section"] == "robot"].pivot_table(
            index=["subject"], columns=["test", "mapping"], values="stable_mean_ms")
        human = stable[stable["section"] == "human"].pivot_table(
            index="subject", columns="test", values="stable_mean_ms")
        for test in ("Seq", "RxnS", "RxnM"):
            j, t = robot[(test, "joint")], robot[(test, "task")]
            out[f"paired_p_{test}"] = float(stats.ttest_rel(j, t).pvalue)
            out[f"joint_over_task_{test}"] = float((j / t).mean())
        for mapping in ("joint", "task"):
            out[f"robot_over_human_RxnS_{mapping}"] = float(
                (robot[("RxnS", mapping)] / human["RxnS"]).mean())
        seq = trials[(trials["section"] == "robot") & (trials["test"] == "Seq")
                     & trials["complete"].astype(bool)].sort_values(["subject", "part", "trial"])
        gap, first_sd, order = {}, {}, {}
        for (subject, part, mapping), g in seq.groupby(["subject", "part", "mapping"]):
            means = g["mean_ms"].to_numpy(float)
            gap[(subject, mapping)] = means[:10].mean() / means[-10:].mean() - 1.0
            first_sd[(subject, part)] = np.std(means[:10] / means[-10:].mean())
            if part == 1:
                order[subject] = mapping
        subjects = sorted(order)
        out["first10_gap_joint"] = float(np.mean([gap[(s, "joint")] for s in subjects]))
        out["first10_gap_task"] = float(np.mean([gap[(s, "task")] for s in subjects]))
        out["task_learnt_faster_in"] = sum(gap[(s, "task")] < gap[(s, "joint")] for s in subjects)
        second = {s: "task" if order[s] == "joint" else "joint" for s in subjects}
        for first in ("joint", "task"):
            group = [s for s in subjects if order[s] == first]
            out[f"second_gap_{first}_first"] = float(np.mean([gap[(s, second[s])] for s in group]))
            out[f"second_sd_{first}_first"] = float(np.mean([first_sd[(s, 2)] for s in group]))
        out.update(_paths(store, tables, key, trials))
        return out
    finally:
        store.close()


def _paths(store, tables, key, trials) -> dict:
    """Straightness (path / chord) and peak height (ndl) of the subject's and the robot's
    end-effector in the last five trials of each robot combination, as the report has them."""
    data = tables.data
    strikes, _ = R._strikes_and_onsets(tables["hits"], data)
    raw = tables["trials"]
    windows = R.report_windows(data, raw, strikes.iloc[:0].assign(onset_s=[], hit_s=[]))
    samples = samples_table(load_samples(store, data, windows), data, load_rig().robot.length)
    m = TJ.trajectory_metrics(samples, strikes, trials=raw)
    m = m[m["section"] == "robot"].assign(mapping=lambda d: d["mapping"].map(key))
    out = {}
    for mapping, g in m.groupby("mapping"):
        for col in ("straightness", "peak_height_ndl"):
            out[f"{mapping}_human_{col}"] = float(g[f"human_{col}"].mean())
            out[f"{mapping}_robot_{col}"] = float(g[f"robot_{col}"].mean())
    for (mapping, test), g in m.groupby(["mapping", "test"]):  # the report's table's rows
        for system in ("human", "robot"):
            out[f"{mapping}_{test}_{system}_straightness"] = float(
                g[f"{system}_straightness"].mean())
    return out


if __name__ == "__main__":
    for k, v in measure(sys.argv[1]).items():
        print(f"{k:34s} {v:.6g}" if isinstance(v, float) else f"{k:34s} {v}")
