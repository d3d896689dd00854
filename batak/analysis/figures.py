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


def stable_means(stable: pd.DataFrame, colours: dict[str, str], stem: Path) -> list[Path]:
    """Stable mean (+- SD of the last ten per-trial means) per subject, test and mapping."""
    if not len(stable):
        return []
    subjects = sorted(stable["subject"].unique())
    labels = [m for m in colours if m in set(stable["mapping"])]
    fig, axes = plt.subplots(1, len(TESTS), figsize=(4.2 * len(TESTS), 3.6), sharey=True)
    width = 0.8 / max(1, len(labels))
    for ax, test in zip(axes, TESTS, strict=True):
        g = stable[stable["test"] == test]
        for j, m in enumerate(labels):
            x = np.arange(len(subjects)) + (j - (len(labels) - 1) / 2) * width
            row = g[g["mapping"] == m].set_index("subject").reindex(subjects)
            ax.errorbar(x, row["stable_mean_ms"], yerr=row["stable_sd_ms"].fillna(0), fmt="o",
                        color=colours[m], label=legend_label(m), capsize=2, ms=4)
        ax.set_xticks(range(len(subjects)), subjects)
        ax.set_title(test)
        ax.set_xlabel("subject")
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("stable mean reaction time (ms)")
    axes[-1].legend(fontsize=8, loc="best")
    _title(fig, "Stable mean reaction times (last ten complete trials)")
    return save(fig, stem)


def seq_windows(trials: pd.DataFrame, colours: dict[str, str], stem: Path) -> list[Path]:
    """Per subject: per-trial means +- SD of the first, second and last ten Seq trials of
    each robot mapping, mappings in the order the subject used them."""
    ok = usable_trials(trials)
    ok = ok[(ok["test"] == "Seq") & (ok["section"] == "robot")]
    if not len(ok):
        return []
    subjects = sorted(ok["subject"].unique())
    fig, axes = plt.subplots(len(subjects), 1, figsize=(10, 2.2 * len(subjects)), squeeze=False)
    for ax, subject in zip(axes[:, 0], subjects, strict=True):
        g = ok[ok["subject"] == subject]
        x0, ticks, names = 0, [], []
        for m in g.sort_values("part")["mapping"].drop_duplicates():
            for name, w in windows(g[g["mapping"] == m]).items():
                x = x0 + np.arange(len(w))
                ax.errorbar(x, w["mean_ms"], yerr=w["sd_ms"].fillna(0), fmt="o-", ms=3,
                            color=colours.get(m, "k"), capsize=1.5, lw=0.8,
                            label=legend_label(m) if name == "first10" else None)
                ticks.append(x0 + (len(w) - 1) / 2)
                names.append(name)
                x0 += len(w) + 2
            x0 += 3
        ax.set_xticks(ticks, names, fontsize=7)
        ax.set_ylabel(f"{subject}\nRT (ms)")
        ax.legend(fontsize=7, loc="upper right")
        ax.grid(axis="y", alpha=0.3)
    axes[-1, 0].set_xlabel("Seq trials: first, second and last ten per mapping")
    _title(fig, "Per-trial mean reaction time +- SD, sequential striking")
    return save(fig, stem)


MAX_PATH_POINTS = 1000
"""Points drawn per path: every k-th sample (time order, last one kept), k the smallest step
that keeps a path under this; at 200 Hz that is k <= 3 for trials under 15 s."""


def plotted(t: np.ndarray, max_points: int = MAX_PATH_POINTS) -> np.ndarray:
    """Row indices of one path to draw: in time order, thinned to at most ``max_points``."""
    order = np.argsort(t, kind="stable")
    step = -(-len(order) // max_points) if len(order) > max_points else 1
    keep = order[::step]
    if len(order) and keep[-1] != order[-1]:
        keep = np.append(keep, order[-1])
    return keep


def trajectories(last5: pd.DataFrame, colours: dict[str, str], view: str,
                 stem: Path) -> list[Path]:
    """Nondimensional paths of the last five trials: rows = tests, columns = mappings."""
    if not len(last5):
        return []
    h, v = VIEWS[view]
    used = set(last5["mapping"].unique())
    labels = [m for m in colours if m in used]
    fig, axes = plt.subplots(len(TESTS), len(labels), figsize=(3.2 * len(labels), 8.5),
                             squeeze=False, sharex=True, sharey=True)
    cols = ["t_s", *ndl_columns("human", h + v), *ndl_columns("robot", h + v)]
    panels = dict(iter(last5.groupby(["test", "mapping"], sort=False)))
    for i, test in enumerate(TESTS):
        for j, m in enumerate(labels):
            ax = axes[i, j]
            g = panels.get((test, m), last5.iloc[:0])
            robot = m != HUMAN_MAPPING
            paths: list[list[np.ndarray]] = [[], [], [], []]  # hx, hz, rx, rz
            for _, tr in g.groupby(["subject", "part", "trial"]):
                t, *xy = (tr[c].to_numpy(float) for c in cols)
                keep = plotted(t)
                for path, values in zip(paths, xy, strict=True):
                    path += [values[keep], [np.nan]]  # NaN: one line per trial
            if len(g):  # one artist per system and panel, its trials split by NaN
                hx, hz, rx, rz = (np.concatenate(p) for p in paths)
                ax.plot(hx, hz, lw=0.6, color=HUMAN_COLOUR if robot else colours[m],
                        ls="--" if robot else "-", label="subject")
                if robot:
                    ax.plot(rx, rz, lw=0.9, color=colours[m], label="robot")
            ax.set_aspect("equal", adjustable="box")
            ax.grid(alpha=0.3)
            if i == 0:
                ax.set_title(legend_label(m), fontsize=9)
            if j == 0:
                ax.set_ylabel(f"{test}\n{v}/L (-)")
            if i == len(TESTS) - 1:
                ax.set_xlabel(f"{h}/L (-)")
            if len(g):
                ax.legend(fontsize=6, loc="best")
    _title(fig, f"Nondimensional end-effector paths, last five trials ({view} view)")
    return save(fig, stem)
