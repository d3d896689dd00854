"""The report's figures (matplotlib, Agg): each function draws one figure and saves PNG + SVG.

One colour per mapping everywhere: the human section is grey, robot mappings take the palette
in mapping-code order, so a mapping keeps its colour when the study is unblinded (only its
label changes). Every function takes tidy tables and returns the files it wrote, or [] when
it has nothing to draw.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from batak.analysis.load import HUMAN_MAPPING, StudyData
from batak.analysis.tables import usable_trials, windows
from batak.analysis.trajectories import VIEWS, ndl_columns

PALETTE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2")
HUMAN_COLOUR = "#555555"
TESTS = ("Seq", "RxnS", "RxnM")


def mapping_colours(data: StudyData) -> dict[str, str]:
    """Label -> colour, assigned by code order (stable across unblinding)."""
    colours = {HUMAN_MAPPING: HUMAN_COLOUR}
    for i, label in enumerate(data.labels()):
        colours[label] = PALETTE[i % len(PALETTE)]
    return colours


def legend_label(mapping: str) -> str:
    return "human section" if mapping == HUMAN_MAPPING else f"robot, mapping {mapping}"


def mapping_names(data: StudyData) -> dict[str, str]:
    """Label -> how figures name it: the code while blinded, "code (name)" once unblinded."""
    out = {HUMAN_MAPPING: "human section"}
    for code in data.codes:
        label = data.label("robot", code)
        out[label] = f"robot {code}" if data.blinded else f"robot {code} ({label})"
    return out


def _title(fig, text: str) -> None:
    fig.tight_layout()
    fig.suptitle(text, y=1.02)


def save(fig, stem: Path) -> list[Path]:
    """PNG and SVG of the figure, cropped to what it draws (the tight box is found once
    for both, so each file costs one draw)."""
    stem.parent.mkdir(parents=True, exist_ok=True)
    paths = [stem.with_suffix(".png"), stem.with_suffix(".svg")]
    fig.set_dpi(120)
    box = fig.get_tightbbox(fig.canvas.get_renderer()).padded(
        matplotlib.rcParams["savefig.pad_inches"])
    for p in paths:
        fig.savefig(p, dpi=120, bbox_inches=box)
    plt.close(fig)
    return paths


STABLE_CAPTION = (
    "Stable mean reaction time per subject (points: the mean of the subject's last ten usable "
    "per-trial means; thin lines join one subject's conditions), and the group mean over the "
    "n subjects in each condition (black diamond; error bar: 95 % t confidence interval of "
    "that mean, t(0.975, n - 1) SD / sqrt(n)). Marker: the mapping the subject used first in "
    "the robot section. Each panel has its own y range."
)


def _ci(values: np.ndarray) -> float:
    """Half-width of the 95 % t interval of the mean (NaN under two values)."""
    from scipy import stats

    values = values[np.isfinite(values)]
    if len(values) < 2:
        return np.nan
    return float(stats.t.ppf(0.975, len(values) - 1) * np.std(values, ddof=1)
                 / np.sqrt(len(values)))


FIRST_MARKERS = ("o", "^", "s", "v", "D", "P")


def stable_means(stable: pd.DataFrame, colours: dict[str, str], stem: Path,
                 first: dict[str, str] | None = None,
                 names: dict[str, str] | None = None) -> list[Path]:
    """Per test: each subject's stable means across conditions, joined, and the group mean.

    ``first``: subject -> the mapping label it used first (the marker); ``names``: label ->
    x tick text (code and name after unblinding).
    """
    if not len(stable):
        return []
    first, names = first or {}, names or {}
    labels = [m for m in colours if m in set(stable["mapping"])]
    orders = sorted(set(first.values()))
    marker = {m: FIRST_MARKERS[i % len(FIRST_MARKERS)] for i, m in enumerate(orders)}
    fig, axes = plt.subplots(1, len(TESTS), figsize=(3.8 * len(TESTS), 3.8))
    for ax, test in zip(axes, TESTS, strict=True):
        wide = stable[stable["test"] == test].pivot_table(
            index="subject", columns="mapping", values="stable_mean_ms").reindex(columns=labels)
        x = np.arange(len(labels))
        for subject, row in wide.iterrows():
            y = row.to_numpy(float)
            ax.plot(x, y, color="#999999", lw=0.7, zorder=1)
            ax.scatter(x, y, c=[colours[m] for m in labels], s=16, zorder=2,
                       marker=marker.get(first.get(subject), "o"))
        n = wide.notna().sum().to_numpy()
        means = wide.mean().to_numpy(float)
        half = [_ci(wide[m].to_numpy(float)) for m in labels]
        ax.errorbar(x + 0.18, means, yerr=half, fmt="D", color="k", ms=5, capsize=3, zorder=3)
        ax.set_xticks(x, [f"{names.get(m, legend_label(m))}\nn = {k}"
                          for m, k in zip(labels, n, strict=True)], fontsize=7)
        ax.set_xlim(-0.5, len(labels) - 0.3)
        ax.set_title(test)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("stable mean reaction time (ms)")
    handles = [plt.Line2D([], [], ls="", marker=marker[m], color="#555555",
                          label=f"{names.get(m, m)} first") for m in orders]
    handles.append(plt.Line2D([], [], ls="", marker="D", color="k", label="mean, 95 % CI"))
    axes[-1].legend(handles=handles, fontsize=7, loc="best")
    _title(fig, "Stable mean reaction times (last ten usable trials)")
    return save(fig, stem)


SEQ_CAPTION = (
    "Sequential striking, robot section: per-trial mean reaction time of the first, second "
    "and last ten usable trials of each mapping, on the trial's rank within the mapping "
    "(gaps between windows are the trials not shown). Error bars: that trial's SD of its "
    "five inter-hit times (n - 1). Panels: one row per subject, mappings left to right in the "
    "order used, each row its own y range. Dashed line: the subject's stable mean in the "
    "human section's Seq (no human line: none recorded)."
)


def seq_windows(trials: pd.DataFrame, colours: dict[str, str], stem: Path,
                names: dict[str, str] | None = None) -> list[Path]:
    """Per subject and mapping (in the order used): the window trials on their trial ranks,
    with the subject's human Seq stable mean as a baseline."""
    names = names or {}
    ok = usable_trials(trials)
    seq = ok[ok["test"] == "Seq"]
    robot = seq[seq["section"] == "robot"]
    if not len(robot):
        return []
    human = seq[seq["section"] == "human"].groupby("subject")["mean_ms"].apply(
        lambda x: x.tail(10).mean())
    subjects = sorted(robot["subject"].unique())
    n_cols = int(robot.groupby("subject")["mapping"].nunique().max())
    fig, axes = plt.subplots(len(subjects), n_cols, figsize=(4.6 * n_cols, 1.9 * len(subjects)),
                             squeeze=False, sharey="row")
    for row, subject in zip(axes, subjects, strict=True):
        g = robot[robot["subject"] == subject]
        order = g.sort_values("part")["mapping"].drop_duplicates().tolist()
        for period, (ax, m) in enumerate(zip(row, order, strict=False), start=1):
            mine = g[g["mapping"] == m]
            for w in windows(mine).values():
                ax.errorbar(w["rank"], w["mean_ms"], yerr=w["sd_ms"].fillna(0), fmt="o-",
                            ms=2.5, color=colours.get(m, "k"), capsize=1.5, lw=0.8)
            if subject in human.index:
                ax.axhline(human[subject], color=HUMAN_COLOUR, ls="--", lw=0.8)
            ax.set_xlim(0, max(len(mine), 30) + 1)
            ax.set_title(f"{subject}, period {period}: {names.get(m, legend_label(m))}",
                         fontsize=8)
            ax.grid(alpha=0.3)
        for ax in row[len(order):]:
            ax.set_visible(False)
        row[0].set_ylabel("RT (ms)")
    for ax in axes[-1]:
        ax.set_xlabel("Seq trial (rank within the mapping)")
    _title(fig, "Per-trial mean reaction time +- SD, sequential striking (robot section)")
    return save(fig, stem)


SUBJECT_COLOURS = ("#1b9e77", "#d95f02", "#7570b3", "#e7298a", "#66a61e", "#e6ab02",
                   "#a6761d", "#666666")
VIEW_TEXT = {
    "frontal": "frontal view: the y-z plane seen from behind the subject, looking forward at "
               "the targets (y to the subject's left, drawn leftward)",
    "sagittal": "sagittal view: the x-z plane seen from the subject's right (x forward, "
                "toward the targets)",
}


def trajectory_caption(view: str) -> str:
    return (f"Mean nondimensional end-effector paths, {VIEW_TEXT[view]}; lengths over the arm "
            "length L of whoever strikes (the subject in the human section, the robot in the "
            "robot section). Each line: one subject's mean path toward one target over the "
            "last five trials of the combination (movements from the onset to the strike in "
            "RxnS and RxnM, from the previous strike in Seq; each resampled at 50 equal time "
            "steps, then averaged; returns home not drawn). One colour per subject; solid: the "
            "subject's hand; dashed: the robot's end-effector. Squares: target centres; cross: "
            "the home position. Equal scales on both axes.")


def trajectories(paths: pd.DataFrame, colours: dict[str, str], view: str,
                 stem: Path, layout: dict[str, tuple] | None = None,
                 names: dict[str, str] | None = None) -> list[Path]:
    """Mean paths (``trajectories.mean_paths``): rows = tests, columns = mappings, one colour
    per subject; ``layout``: name -> (x, y, z) of the targets and "home" (ndl)."""
    if not len(paths):
        return []
    names, layout = names or {}, layout or {}
    h, v = VIEWS[view]
    hi, vi = "xyz".index(h), "xyz".index(v)
    used = set(paths["mapping"].unique())
    labels = [m for m in colours if m in used]
    subjects = sorted(paths["subject"].unique())
    tint = {s: SUBJECT_COLOURS[i % len(SUBJECT_COLOURS)] for i, s in enumerate(subjects)}
    fig, axes = plt.subplots(len(TESTS), len(labels), figsize=(3.2 * len(labels), 8.5),
                             squeeze=False, sharex=True, sharey=True)
    hand, arm = ndl_columns("human", h + v), ndl_columns("robot", h + v)
    panels = dict(iter(paths.groupby(["test", "mapping"], sort=False)))
    for i, test in enumerate(TESTS):
        for j, m in enumerate(labels):
            ax = axes[i, j]
            g = panels.get((test, m), paths.iloc[:0])
            for (subject, _), p in g.groupby(["subject", "target"], sort=True):
                p = p.sort_values("point")
                ax.plot(p[hand[0]], p[hand[1]], lw=0.9, color=tint[subject])
                if m != HUMAN_MAPPING:
                    ax.plot(p[arm[0]], p[arm[1]], lw=0.9, color=tint[subject], ls="--")
            for name, p in layout.items():
                home = name == "home"
                ax.plot(p[hi], p[vi], marker="x" if home else "s", ms=6 if home else 5,
                        mfc="none", color="k", ls="", zorder=4)
            ax.set_aspect("equal", adjustable="box")
            ax.grid(alpha=0.3)
            if i == 0:
                ax.set_title(names.get(m, legend_label(m)), fontsize=9)
            if j == 0:
                ax.set_ylabel(f"{test}\n{v}/L (-)")
            if i == len(TESTS) - 1:
                ax.set_xlabel(f"{h}/L (-)")
    if view == "frontal":
        axes[0, 0].invert_xaxis()  # shared: seen from behind the subject, +y (left) leftward
    handles = [plt.Line2D([], [], color=tint[s], label=s) for s in subjects]
    handles += [plt.Line2D([], [], color="k", label="subject's hand"),
                plt.Line2D([], [], color="k", ls="--", label="robot end-effector"),
                plt.Line2D([], [], color="k", marker="s", mfc="none", ls="", label="target"),
                plt.Line2D([], [], color="k", marker="x", ls="", label="home")]
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 6), fontsize=7,
               bbox_to_anchor=(0.5, -0.04))
    _title(fig, f"Mean nondimensional end-effector paths, last five trials ({view} view)")
    return save(fig, stem)
