"""The BIDS export: accepted by the official validator, and its conventions held."""

import json
import os
import shutil
import subprocess
import tempfile

import pandas as pd
import pytest

from batak.analysis.bids import session_events
from batak.analysis.export import export_bids
from batak.analysis.load import load_study
from batak.analysis.tables import hits_table

VALIDATOR = "bids-validator-deno"


def _validator() -> str:
    path = shutil.which(VALIDATOR)
    if path is None:
        reason = f"{VALIDATOR} is not installed (pip install {VALIDATOR})"
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail(f"the BIDS validator must run in CI: {reason}", pytrace=False)
        pytest.skip(reason)
    return path


@pytest.fixture(scope="module")
def tree(known, tmp_path_factory):
    store, _ = known
    return export_bids(store, tmp_path_factory.mktemp("bids") / "bids")


def test_the_official_validator_finds_no_error(tree):
    validator = _validator()
    # deno refuses paths under /dev (the tests' temporary folders are in /dev/shm)
    with tempfile.TemporaryDirectory(dir="/tmp" if os.path.isdir("/tmp") else None) as tmp:
        copy = shutil.copytree(tree, os.path.join(tmp, "bids"))
        proc = subprocess.run([validator, copy, "--format", "json"], capture_output=True,
                              text=True, timeout=300, check=False)
    assert proc.stdout, proc.stderr[-2000:]
    issues = json.loads(proc.stdout)["issues"]["issues"]
    errors = [i for i in issues if i.get("severity") == "error"]
    assert errors == [] and proc.returncode == 0, errors
    codes = {(i["code"], i.get("subCode")) for i in issues}
    for fixed in (("README_FILE_MISSING", None), ("NO_AUTHORS", "Authors"),
                  ("JSON_KEY_RECOMMENDED", "License"),
                  ("SIDECAR_KEY_RECOMMENDED", "TaskName"),
                  ("SIDECAR_KEY_RECOMMENDED", "TaskDescription"),
                  ("SIDECAR_KEY_RECOMMENDED", "Instructions")):
        assert fixed not in codes, fixed


def test_source_is_a_uri_and_the_top_level_files_are_there(tree, known):
    desc = json.loads((tree / "dataset_description.json").read_text())
    url = desc["SourceDatasets"][0]["URL"]
    assert url.startswith("file:///") if known[0].url.get_backend_name() == "sqlite" \
        else "://" in url
    assert desc["License"] and desc["Authors"]
    assert (tree / "README").read_text().startswith("#")
    sidecars = sorted(p.name for p in tree.glob("task-*_events.json"))
    assert sidecars == ["task-RxnS_events.json", "task-Seq_events.json"]
    assert not list(tree.rglob("sub-*_events.json"))  # inherited, not copied per file
    side = json.loads((tree / "task-Seq_events.json").read_text())
    assert side["TaskName"] == "Seq" and side["Instructions"] and side["TaskDescription"]


def test_participants_and_sessions(tree):
    text = (tree / "participants.tsv").read_text()
    parts = pd.read_csv(tree / "participants.tsv", sep="\t", dtype=str)
    assert parts["sequence"].tolist() == ["A-B", "B-A"]
    assert parts["arm_length_m"].tolist() == ["0.65", "0.6"]  # no float noise
    assert "0000000" not in text and "9999999" not in text
    ses = pd.read_csv(tree / "sub-S01" / "sub-S01_sessions.tsv", sep="\t")
    assert ses["session_id"].tolist() == ["ses-human", "ses-robot"]


def test_runs_conditions_and_times(tree, known):
    robot = tree / "sub-S01" / "ses-robot" / "beh"
    assert sorted(p.name for p in robot.iterdir()) == [
        f"sub-S01_ses-robot_task-{t}_run-{r}_events.tsv" for t in ("RxnS", "Seq")
        for r in (1, 2)]
    run1 = pd.read_csv(robot / "sub-S01_ses-robot_task-Seq_run-1_events.tsv", sep="\t",
                       na_values="n/a")
    assert set(run1["trial_type"]) == {"A"} and "wrong_target" in set(run1["outcome"])
    human = pd.read_csv(tree / "sub-S01" / "ses-human" / "beh" /
                        "sub-S01_ses-human_task-Seq_events.tsv", sep="\t", na_values="n/a")
    assert set(human["trial_type"]) == {"human"}
    assert (human["duration"] == 0).all() and (run1["duration"] == 0).all()
    # onset + response_time is the strike: in Seq the next row's onset (the strike made
    # the next target due), after a wrong target too
    seq = run1[run1["outcome"] == "valid"]
    for (_, trial), rows in seq.groupby(["part", "trial"]):
        strike = (rows["onset"] + rows["response_time"]).round(6).tolist()
        assert strike[1:-1] == rows["onset"].round(6).tolist()[2:], trial
    store, _ = known
    events = session_events(hits_table(load_study(store)))
    timed = events.dropna(subset=["response_time"])
    assert len(timed) and (timed["response_time"] > 0).all()
