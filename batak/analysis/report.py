"""``write_report``: the paper's figures and statistics for one database, on one Markdown page.

Each section degrades on its own: no samples yet means the page says so where the trajectory
figures would be, instead of failing; the same for tests or sections not run yet.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

import batak
from batak.analysis import accuracy as A
from batak.analysis import crossover as C
from batak.analysis import fig_offsets as FO
from batak.analysis import figures as F
from batak.analysis import report_power as RP
from batak.analysis import report_sections as RS
from batak.analysis import stats as S
from batak.analysis import step_responses as SR
from batak.analysis import tables as T
from batak.analysis import trajectories as TJ
from batak.analysis.export import StudyTables
from batak.analysis.files import atomic_folder
from batak.analysis.load import StudyData, load_samples
from batak.analysis.samples_table import samples_table
from batak.engine.study import study_protocol
from batak.errors import ConfigError
from batak.store.bulk import store_sample_blocks
from batak.store.store import Store
from batak.teleop.rig import Rig, load_rig


@dataclass
class Report:
    page: Path
    figures: list[Path] = field(default_factory=list)
    tables: dict[str, pd.DataFrame] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


def _strikes_and_onsets(hits: pd.DataFrame, data: StudyData) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Valid strikes and reaction-test onsets on the host time axis of the samples."""
    valid = hits[hits["valid"].fillna(False).astype(bool) & hits["board_us"].notna()]
    strikes = pd.DataFrame(
        {
            "session_id": valid["session_id"],
            "t_s": T.to_host_s(valid["session_id"], valid["board_us"], data.clock_sync),
        }
    )
    timed = valid[valid["onset_board_us"].notna() & (valid["test"] != "Seq")]
    onsets = pd.DataFrame(
        {
            "session_id": timed["session_id"],
            "subject": timed["subject"],
            "section": timed["section"],
            "test": timed["test"],
            "onset_s": T.to_host_s(timed["session_id"], timed["onset_board_us"], data.clock_sync),
            "hit_s": T.to_host_s(timed["session_id"], timed["board_us"], data.clock_sync),
        }
    )
    return strikes, onsets


def _fastest_human(stable: pd.DataFrame) -> str | None:
    g = stable[(stable["section"] == "human") & (stable["test"] == "RxnM")]
    g = g.dropna(subset=["stable_mean_ms"])
    return None if not len(g) else str(g.sort_values("stable_mean_ms")["subject"].iloc[0])


def report_windows(data: StudyData, trials: pd.DataFrame, onsets: pd.DataFrame,
                   n_last: int = 5) -> pd.DataFrame:
    """The stretches of samples the report reads (session_id, t_from, t_to, host s): the
    last ``n_last`` complete trials of each testing combination (trajectories) and, for each
    human onset used, the light to ``SR.AFTER_HIT_S`` past its hit (step responses)."""
    keys = TJ.last_trial_keys(trials, n_last)
    win = T.trial_windows(data)
    on = [*TJ.COMBO_KEYS, "part", "trial"]
    if len(win) and len(keys):
        win = win.astype({"part": "Int64", "trial": "Int64"})
        keys = keys.astype({c: win[c].dtype for c in on})  # an empty frame's columns are float
        win = win.merge(keys, on=on)
    else:
        win = pd.DataFrame({"session_id": [], "start_s": [], "end_s": []})
    return pd.concat([
        pd.DataFrame({"session_id": win["session_id"], "t_from": win["start_s"],
                      "t_to": win["end_s"]}),
        pd.DataFrame({"session_id": onsets["session_id"], "t_from": onsets["onset_s"],
                      "t_to": onsets["hit_s"] + SR.AFTER_HIT_S}),
    ], ignore_index=True)


PAGE_TITLE = "# Study report"


def is_report(folder: Path) -> bool:
    """Whether ``folder`` is an earlier report (its report.md is one): only such a folder
    may be replaced."""
    try:
        with open(Path(folder) / "report.md", encoding="utf-8") as f:
            return f.readline().startswith(PAGE_TITLE)
    except (OSError, ValueError):
        return False


def write_report(
    store: Store, out_dir: str | Path, robot_length_m: float | None = None, rig: Rig | None = None,
    tables: StudyTables | None = None, power_studies: int = RP.STUDIES,
) -> Report:
    """Figures (PNG + SVG), statistics tables (CSV) and ``report.md`` into ``out_dir``.

    Written into a temporary sibling folder moved onto ``out_dir`` at the end, so an error
    or Ctrl-C leaves no half report; an existing ``out_dir`` is replaced only if it is an
    earlier report.
    Only the sample blocks the figures and metrics use are decoded (``report_windows``).
    ``tables``: the tables of this database already built (an export run's), else read.
    ``power_studies``: simulated studies per N of the planning part (0 leaves it out).
    """
    final = Path(out_dir)
    with atomic_folder(final, store, ours=is_report, what="report") as tmp:
        rep = _write_report(store, tmp, robot_length_m, rig, tables, power_studies)
    rep.page = final / rep.page.relative_to(tmp)
    rep.figures = [final / p.relative_to(tmp) for p in rep.figures]
    return rep


def _write_report(store: Store, out: Path, robot_length_m: float | None, rig: Rig | None,
                  tables: StudyTables | None, power_studies: int = RP.STUDIES) -> Report:
    """``write_report`` into ``out``, a new folder."""
    (out / "figures").mkdir(parents=True, exist_ok=True)
    (out / "tables").mkdir(parents=True, exist_ok=True)
    rig = rig or load_rig()
    tables = tables or StudyTables(store)
    data = tables.data
    colours = F.mapping_colours(data)
    hits = tables["hits"]
    trials = tables["trials"]
    stable = tables["stable"]
    adaptation = tables["adaptation"]
    strikes, onsets = _strikes_and_onsets(hits, data)
    fastest = _fastest_human(stable)
    human_onsets = onsets[
        (onsets["section"] == "human") & (onsets["test"] == "RxnM") & (onsets["subject"] == fastest)
    ]
    logged = store_sample_blocks(store) > 0
    samples = samples_table(load_samples(store, data, report_windows(data, trials, human_onsets)),
                              data, robot_length_m or rig.robot.length)
    last5 = TJ.last_trials(samples, trials=trials)
    human_steps = SR.human_step_curves(samples, human_onsets) if len(samples) else []
    robot_steps = SR.robot_step_curves(rig, human_steps)
    rep = Report(out / "report.md")
    errors = A.error_rates(trials)
    pct = RS.percent_rates(errors)
    rep.tables = {
        "stable": stable,
        "adaptation": adaptation,
        "adaptation_summary": T.adaptation_summary(adaptation),
        "error_rates": errors,
        "robot_vs_human_across_subjects": S.robot_vs_human_across_subjects(stable),
        "mappings_across_subjects": S.mappings_across_subjects(stable),
        "crossover": C.crossover_model(stable, trials),
        "second_mapping_gap": C.second_mapping_gap(trials),
        "errors_robot_vs_human": RS.per_rate(pct, S.robot_vs_human_across_subjects),
        "errors_mappings_across_subjects": RS.per_rate(pct, S.mappings_across_subjects),
        "robot_vs_human_per_subject": S.robot_vs_human(trials),
        "mappings_within_subject": S.mappings_within_subject(trials),
        "trajectory_metrics": TJ.trajectory_metrics(samples, strikes, trials=trials, last=last5)
        if len(last5)
        else pd.DataFrame(),
        "step_responses": SR.compare_steps(robot_steps, human_steps),
    }
    for name, df in rep.tables.items():
        df.to_csv(out / "tables" / f"{name}.csv", index=False)
    fig = out / "figures"
    names = F.mapping_names(data)
    per = C.periods(trials)
    first = dict(zip(per[per["period"] == 1]["subject"], per[per["period"] == 1]["mapping"],
                     strict=True))
    layout = _layout(store)
    paths = TJ.mean_paths(last5, TJ.movements(
        hits, lambda sid, b: T.to_host_s(sid, b, data.clock_sync)))
    drawn = {
        "stable_means": F.stable_means(stable, colours, fig / "stable_means", first, names),
        "seq_windows": F.seq_windows(trials, colours, fig / "seq_windows", names),
        "trajectories_frontal": F.trajectories(
            paths, colours, "frontal", fig / "trajectories_frontal", layout, names
        ),
        "trajectories_sagittal": F.trajectories(
            paths, colours, "sagittal", fig / "trajectories_sagittal", layout, names
        ),
        "step_responses": SR.draw(robot_steps, human_steps, fastest, fig / "step_responses"),
    }
    rep.figures = [p for paths in drawn.values() for p in paths]
    if not logged:
        rep.notes.append(
            "No trajectory samples are logged in this database yet: the "
            "trajectory figures and metrics and the human step responses are "
            "left out."
        )
    fig9_paths, fig9_tables, fig9_md = FO.report_part(rig, data, fig, out / "tables")
    rep.figures += fig9_paths
    rep.tables.update(fig9_tables)
    power_paths, power_tables, power_md = RP.report_part(store, data, stable, fig,
                                                         out / "tables", power_studies)
    rep.figures += power_paths
    rep.tables.update(power_tables)
    rep.page.write_text(_page(data, rep, drawn, fastest, trials) + "\n" + fig9_md + "\n"
                        + power_md, encoding="utf-8")
    return rep


def _layout(store: Store) -> dict[str, tuple]:
    """Target centres and home (ndl) of the study's recorded protocol; {} without a study
    or with a recorded protocol that no longer parses (the paths are drawn without them)."""
    if store.study() is None:
        return {}
    try:
        protocol, _ = study_protocol(store)
    except ConfigError:
        return {}
    return {**protocol.targets_ndl, "home": protocol.home_ndl}


def _figure(drawn: dict, name: str, caption: str, missing: str) -> str:
    if not drawn.get(name):
        return f"_{missing}_\n"
    return f"![{name}](figures/{name}.png)\n\n*{caption}* ([SVG](figures/{name}.svg))\n"


def _page(data: StudyData, rep: Report, drawn: dict, fastest: str | None,
          trials: pd.DataFrame) -> str:
    t = rep.tables
    blinding = (
        "**Blinded**: robot mappings are shown by their codes."
        if data.blinded
        else "Unblinded: robot mappings are shown by name (" + RS.key_text(data) + ")."
    )
    n_subjects = len(data.subjects)
    parts = [
        f"{PAGE_TITLE}{': ' + data.study_name if data.study_name else ''}\n",
        f"Source database: `{data.source}`; batak {batak.__version__}. {blinding} "
        f"{n_subjects} subjects, {len(data.sessions)} sessions. Every table behind this page "
        "is a CSV file under `tables/`.\n",
        *[f"> {n}\n" for n in rep.notes],
        RS.METHODS,
        "## Stable mean reaction times\n",
        _figure(drawn, "stable_means", F.STABLE_CAPTION, "No complete trials yet."),
        "Stable mean (ms) per subject; columns: test / mapping. All columns of every "
        "combination: `tables/stable.csv`.\n",
        RS.md_table(RS.stable_wide(t["stable"], data.labels())),
        *RS.speed_and_accuracy(t),
        *RS.crossover_section(t["crossover"], C.what_it_can_show(trials)),
        *RS.second_mapping_section(t["second_mapping_gap"]),
        *RS.per_subject_section(t),
        "## Adaptation\n",
        _figure(drawn, "seq_windows", F.SEQ_CAPTION, "No robot-section Seq trials yet."),
        *RS.adaptation_section(t["adaptation_summary"]),
        "## Nondimensional end-effector trajectories (last five trials)\n",
        _figure(drawn, "trajectories_frontal", F.trajectory_caption("frontal"),
                "No trajectory samples yet."),
        _figure(drawn, "trajectories_sagittal", F.trajectory_caption("sagittal"),
                "No trajectory samples yet."),
        *RS.trajectory_section(t["trajectory_metrics"]),
        SR.section(fastest, t["step_responses"], bool(drawn.get("step_responses")), RS.md_table),
    ]
    return "\n".join(parts)
