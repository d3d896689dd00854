"""The paper's Fig. 9 in the report: drawn after unblinding, a note before."""

import pandas as pd

from batak.analysis.report import write_report
from tests.analysis.test_report import assert_real_png

FIG9 = {"fig9_arm_heights", "fig9_offset_sweeps", "fig9_offset_angles"}


def test_unblinded_report_carries_the_fig9_figures_and_tables(known_unblinded, tmp_path):
    store, _ = known_unblinded
    rep = write_report(store, tmp_path)
    drawn = {p.stem for p in rep.figures}
    assert FIG9 <= drawn
    for p in rep.figures:
        if p.stem in FIG9 and p.suffix == ".png":
            assert_real_png(p)
    page = rep.page.read_text()
    for stem in FIG9:
        assert f"figures/{stem}.png" in page
    offsets = pd.read_csv(tmp_path / "tables" / "fig9_offsets.csv")
    assert set(offsets["linkage"]) == {"yaw_roll", "roll_yaw"}
    heights = pd.read_csv(tmp_path / "tables" / "fig9_arm_heights.csv")
    assert (heights["human_height_joint_ndl"] > heights["robot_height_ndl"]).all()
    assert "mean subject arm" in page


def test_blinded_report_withholds_fig9(known, tmp_path):
    store, _ = known
    rep = write_report(store, tmp_path)
    assert not FIG9 & {p.stem for p in rep.figures}
    page = rep.page.read_text()
    assert "Drawn after a recorded unblinding" in page
    assert "joint" not in page and "task" not in page.replace("`batak teleop offsets`", "")
