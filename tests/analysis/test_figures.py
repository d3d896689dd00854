"""What the report's figures draw, read from the figure itself before it is saved."""

import numpy as np
import pandas as pd
import pytest

from batak.analysis import figures as F
from batak.analysis import trajectories as TJ
from batak.analysis.schema import conform


@pytest.fixture
def drawn(monkeypatch):
    """Figures as drawn: ``F.save`` keeps the figure instead of writing it."""
    figs = []

    def keep(fig, stem):
        figs.append(fig)
        return [stem]

    monkeypatch.setattr(F, "save", keep)
    return figs


COLOURS = {"none": F.HUMAN_COLOUR, "A": F.PALETTE[0], "B": F.PALETTE[1]}


def test_stable_means_join_each_subjects_conditions_and_show_the_group_mean(drawn, tmp_path):
    rows = []
    for i, s in enumerate(["S01", "S02", "S03"]):
        for m, base in (("none", 300), ("A", 400), ("B", 350)):
            for test, scale in (("Seq", 1), ("RxnS", 2), ("RxnM", 4)):
                rows.append({"subject": s, "section": "human" if m == "none" else "robot",
                             "mapping": m, "test": test,
                             "stable_mean_ms": scale * (base + 10 * i)})
    F.stable_means(pd.DataFrame(rows), COLOURS, tmp_path / "x", first={"S01": "A"},
                   names={"A": "robot A (joint)"})
    fig = drawn[0]
    seq, _, rxnm = fig.axes[:3]
    joins = [ln for ln in seq.get_lines() if len(ln.get_xdata()) == 3]
    assert len(joins) >= 3  # one line per subject across its three conditions
    assert seq.get_ylim()[1] < rxnm.get_ylim()[0]  # each panel its own y range
    ticks = [t.get_text() for t in seq.get_xticklabels()]
    assert ticks[1] == "robot A (joint)\nn = 3" and ticks[0].endswith("n = 3")


def seq_trials(n_a: int, n_b: int) -> pd.DataFrame:
    rows = []
    for part, (m, n) in enumerate((("B", n_b), ("A", n_a)), start=1):
        rows += [{"subject": "S01", "section": "robot", "part": part, "mapping": m,
                  "test": "Seq", "trial": k, "mean_ms": 400 - k, "sd_ms": 20.0,
                  "complete": True, "excluded": False} for k in range(1, n + 1)]
    rows += [{"subject": "S01", "section": "human", "part": 1, "mapping": "none",
              "test": "Seq", "trial": k, "mean_ms": 250.0, "sd_ms": 10.0, "complete": True,
              "excluded": False} for k in range(1, 21)]
    return conform(pd.DataFrame(rows), "trials")


def test_seq_windows_sit_on_their_trial_numbers_in_the_order_used(drawn, tmp_path):
    F.seq_windows(seq_trials(n_a=40, n_b=30), COLOURS, tmp_path / "x")
    first, second = drawn[0].axes[:2]
    assert first.get_title().startswith("S01, period 1") and "B" in first.get_title()
    data = [ln for ln in second.get_lines() if ln.get_linestyle() == "-"]  # not the caps
    xs = sorted(x for ln in data for x in ln.get_xdata())
    assert xs == [*range(1, 21), *range(31, 41)]  # trials 21-30 are a visible gap
    baseline = [ln for ln in second.get_lines() if ln.get_linestyle() == "--"]
    assert baseline and baseline[0].get_ydata()[0] == 250.0  # the human Seq stable mean


def test_trajectories_mark_targets_and_home_with_equal_axes(drawn, tmp_path):
    paths = pd.DataFrame({"subject": "S01", "section": "robot", "mapping": "A",
                          "test": "RxnM", "target": "TR", "n_moves": 3,
                          "point": range(5)})
    for c in [*TJ.ndl_columns("human"), *TJ.ndl_columns("robot")]:
        paths[c] = np.linspace(0, 0.5, 5)
    layout = {"TR": (0.75, -0.3, -0.05), "home": (0.35, 0.0, -0.45)}
    F.trajectories(paths, {"A": F.PALETTE[0]}, "frontal", tmp_path / "x", layout)
    ax = drawn[0].axes[2]  # RxnM row, the only mapping
    markers = {ln.get_marker() for ln in ax.get_lines()}
    assert {"s", "x"} <= markers
    assert ax.get_aspect() == 1.0 and ax.xaxis_inverted()  # frontal: seen from behind
    assert "seen from behind the subject" in F.trajectory_caption("frontal")
