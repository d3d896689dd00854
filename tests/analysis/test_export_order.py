"""Exports in one order: the same study gives the same files row for row (issue 14.5)."""

import pandas as pd
import pytest

from batak.analysis.export import export_all, export_table, read_table
from batak.analysis.schema import ORDER
from batak.store import open_store
from tests.cli.test_commands import ok

IDS = ("session_id", "trial_id")


@pytest.mark.parametrize("name", ["hits", "trials", "stable", "adaptation"])
def test_exports_are_sorted_by_subject_section_part_test_trial_hit(known, tmp_path, name):
    store, _ = known
    df, _ = read_table(export_table(store, name, "csv", tmp_path / f"{name}.csv"))
    keys = ORDER[name]
    want = df.sort_values(keys, kind="stable").reset_index(drop=True)
    pd.testing.assert_frame_equal(df, want)
    assert df[keys].drop_duplicates().shape[0] == len(df) or name == "hits"


def test_trials_carry_the_session_and_the_consoles_trial_number(known, tmp_path):
    store, ids = known
    trials, meta = read_table(export_table(store, "trials", "csv", tmp_path / "t.csv"))
    stored = store.trials().set_index("trial_id")
    assert trials["session_id"].tolist() == stored.loc[trials["trial_id"], "session_id"].tolist()
    assert trials["console_trial"].tolist() == \
        stored.loc[trials["trial_id"], "trial_number"].tolist()
    robot = trials[(trials["subject"] == "S01") & (trials["section"] == "robot")]
    assert set(robot["session_id"]) == {ids[("S01", "robot")]}
    assert "console" in meta["columns"]["console_trial"]["description"]


def _without_ids(folder):
    """Every exported table's rows, ids aside (new each run), and its sidecar's columns."""
    out = {}
    for path in sorted(folder.glob("*.csv")):
        df = pd.read_csv(path, dtype=str, keep_default_na=False)
        out[path.name] = df.drop(columns=[c for c in IDS if c in df]).to_csv(index=False)
    return out


def test_two_demos_with_the_same_seed_give_the_same_exports(tmp_path):
    exports = []
    for run, workers in enumerate(("2", "1")):
        db = tmp_path / f"demo{run}.sqlite"
        ok("demo", "--db", str(db), "--protocol", "short", "--subjects", "2", "--seed", "7",
           "--workers", workers)
        with open_store(str(db)) as store:
            export_all(store, tmp_path / f"out{run}", "csv")
        exports.append(_without_ids(tmp_path / f"out{run}"))
    assert sorted(exports[0]) == ["adaptation.csv", "hits.csv", "samples.csv", "stable.csv",
                                  "trials.csv"]
    for name in exports[0]:
        assert exports[0][name] == exports[1][name], name
