"""write_report on a small real study (engine + virtual board) and on the known study."""

import re

import numpy as np
import pandas as pd
import pytest
from matplotlib import image

from batak.analysis.bench import run_bench
from batak.analysis.report import write_report
from tests.engine.rig import make_rig, run_section

PNG = b"\x89PNG\r\n\x1a\n"
ALL = ("stable_means", "seq_windows", "trajectories_frontal", "trajectories_sagittal",
       "step_responses")


def assert_real_png(path):
    assert path.read_bytes()[:8] == PNG
    pixels = image.imread(path)
    assert pixels.ndim == 3 and pixels.shape[0] > 100 and pixels.shape[1] > 100
    assert float(pixels[..., :3].std()) > 0.01  # not one flat colour


@pytest.fixture(scope="module")
def real_db(new_db):
    db = new_db("real")
    subjects = {"S01": (0.06, 0.27, 0.33), "S02": (0.05, 0.26, 0.31)}
    store, _, _, client, _ = make_rig(db, "short", seed=4, subjects=subjects)
    for code in subjects:
        for section in ("human", "robot"):
            assert run_section(store, client, code, section)[1] == "complete"
    store.close()
    return db


def test_report_on_a_real_study_without_samples(real_db, tmp_path):
    from batak.store import open_store

    with open_store(real_db) as store:
        rep = write_report(store, tmp_path)
    names = {p.stem for p in rep.figures}
    assert names == {"stable_means", "seq_windows", "step_responses"}
    for p in rep.figures:
        assert p.exists() and p.stat().st_size > 1000
        if p.suffix == ".png":
            assert_real_png(p)
        else:
            assert p.read_text().lstrip().startswith("<?xml")
    page = rep.page.read_text()
    assert "No trajectory samples" in page
    for stem in names:
        assert f"figures/{stem}.png" in page
    assert "Mapping vs mapping across subjects" in page and "| test | mapping_a |" in page
    assert "joint" not in page and "task3d" not in page  # blinded
    assert (tmp_path / "tables" / "mappings_across_subjects.csv").exists()


def test_report_on_a_study_with_nothing_run_yet(new_db, tmp_path):
    """A study just created (protocol, allocation, no session): a page, not a traceback."""
    from batak.engine.protocol import load_protocol
    from batak.engine.study import create_study
    from batak.store import open_store

    with open_store(new_db("empty"), create=True) as store:
        create_study(store, load_protocol("short"), seed=1, n_slots=2)
        rep = write_report(store, tmp_path)
    assert rep.page.exists() and "No trajectory samples" in rep.page.read_text()


def test_report_with_samples_draws_every_figure(known, tmp_path):
    rep = write_report(known[0], tmp_path)
    assert {p.stem for p in rep.figures} == set(ALL)
    assert all(p.suffix in (".png", ".svg") for p in rep.figures) and len(rep.figures) == 10
    for p in rep.figures:
        if p.suffix == ".png":
            assert_real_png(p)
    assert "No trajectory samples" not in rep.page.read_text()
    assert rep.tables["trajectory_metrics"]["offset_frontal_deg"].iloc[0] == pytest.approx(30)


def test_report_decodes_only_the_samples_it_uses(known, tmp_path):
    from batak.analysis import tables as T
    from batak.analysis import trajectories as TJ
    from batak.analysis.load import load_samples, load_study
    from batak.analysis.report import report_windows
    from batak.analysis.samples_table import samples_table
    from tests.analysis.known import L_R

    store, ids = known
    data = load_study(store)
    trials = T.trials_table(data)
    everything = samples_table(load_samples(store, data), data, L_R)
    windows = report_windows(data, trials, pd.DataFrame(columns=["session_id", "onset_s", "hit_s"]))
    read = samples_table(load_samples(store, data, windows), data, L_R)
    assert len(everything) == 105 and len(read) == 50  # trial 12's block only
    assert set(read["trial"]) == {12}
    full = TJ.trajectory_metrics(everything, trials=trials)
    rep = write_report(store, tmp_path, robot_length_m=L_R)
    pd.testing.assert_frame_equal(rep.tables["trajectory_metrics"], full)


@pytest.mark.slow
def test_bench_reports_both_formats_and_both_csv_writers(real_db):
    out = run_bench(real_db)
    keys = ["export_parquet_s", "export_csv_s", "report_s", "samples_csv_s",
            "samples_csv_pyarrow_s"]
    assert all(out[k] > 0 for k in keys) and out["figures"] == 6
    assert np.isfinite([out[k] for k in keys]).all()
    assert isinstance(out["parquet_goal_met"], bool) and isinstance(out["csv_goal_met"], bool)

def page_tables(page: str) -> list[list[str]]:
    """The Markdown tables of a page, each as its lines."""
    tables, current = [], []
    for line in page.splitlines():
        if line.startswith("|"):
            current.append(line)
        elif current:
            tables.append(current)
            current = []
    return tables + ([current] if current else [])


def test_page_says_what_a_paper_quotes(known, tmp_path):
    rep = write_report(known[0], tmp_path)
    page = rep.page.read_text()
    for heading in ("## Statistics used", "## Robot vs human across subjects",
                    "## Accuracy: wrong-target, anticipation and miss rates",
                    "## The crossover: mapping, period and carry-over",
                    "## Adapting to the second mapping, by sequence",
                    "## Per-subject tests (descriptive)"):
        assert heading in page
    assert "J = 1 - 3 / (4 (n - 1) - 1)" in page and "d_z = mean(d) / SD(d)" in page
    assert "order_effect" not in rep.tables and "transfer_ms" not in page
    assert "order effect" not in page.lower()
    for name in ("error_rates", "robot_vs_human_across_subjects", "crossover",
                 "adaptation_summary", "errors_robot_vs_human", "second_mapping_gap"):
        assert (tmp_path / "tables" / f"{name}.csv").exists(), name
    assert "p_holm" in rep.tables["mappings_within_subject"]
    assert "Seq" in set(rep.tables["second_mapping_gap"]["test"])
    # rounded to their precision: no number in a table carries more than three decimals
    cells = [c.strip() for t in page_tables(page) for line in t[2:] for c in line.split("|")]
    assert not [c for c in cells if re.fullmatch(r"-?\d+\.\d{4,}", c)]
    assert "joint" not in page and "A = " not in page  # blinded: codes only


def test_no_long_table_in_the_page(known, tmp_path):
    rep = write_report(known[0], tmp_path)
    tables = page_tables(rep.page.read_text())
    rows = max(len(t) - 2 for t in tables)  # header and rule
    assert tables and rows <= 40
    assert rows < len(rep.tables["stable"])  # no table of one row per combination
    stable = pd.read_csv(tmp_path / "tables" / "stable.csv")
    assert len(stable) == len(rep.tables["stable"])  # the whole table is in the file


def test_unblinded_page_and_figures_give_codes_and_names(known_unblinded, tmp_path):
    from batak.analysis import figures as F
    from batak.analysis.load import load_study

    store, _ = known_unblinded
    rep = write_report(store, tmp_path)
    page = rep.page.read_text()
    assert "A = joint" in page and "B = task" in page
    names = F.mapping_names(load_study(store))
    assert names["joint"] == "robot A (joint)" and names["none"] == "human section"


def test_blinded_figure_names_are_codes(known):
    from batak.analysis import figures as F
    from batak.analysis.load import load_study

    names = F.mapping_names(load_study(known[0]))
    assert names == {"none": "human section", "A": "robot A", "B": "robot B"}


def test_page_numbers_round_by_their_column():
    from batak.analysis.report_sections import cell

    assert cell(892.8990600000001, "mean_diff_ms") == "892.9"
    assert cell(0.0004, "p_wilcoxon") == "<0.001" and cell(0.03125, "p_t") == "0.031"
    assert cell(1.41306, "dz") == "1.41" and cell(5.0, "df") == "5.0"
    assert cell(0.09563, "robot_rise_s") == "0.096" and cell(6, "n") == "6"
    assert cell(float("nan"), "t") == "" and cell(True, "adapted") == "yes"
