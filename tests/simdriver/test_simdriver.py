"""The simulation driver: fast path == stepwise loop, demo invariants, seeds, sources, rates."""

import numpy as np
import pandas as pd
import pytest

from batak.sim.demo import run_demo
from batak.store import open_store
from batak.store import schema as S
from batak.store.samples import VALUE_COLUMNS

MAPPING_NAMES = ("joint", "task", "task3d")
HIT_KEYS = ["subject", "section", "part_index", "test", "trial_number", "hit_index", "target",
            "source", "board_us", "rt_us", "flag"]


def _demo(tmp_path_factory, name, **kw):
    db = str(tmp_path_factory.mktemp(name) / "study.sqlite")
    result = run_demo(db, **kw)
    return result, open_store(db)


def _hits(store) -> pd.DataFrame:
    """Hits in their natural order (subjects may run in parallel: insertion order varies)."""
    return store.hits()[HIT_KEYS].sort_values(HIT_KEYS[:6], kind="stable").reset_index(drop=True)


@pytest.fixture(scope="module")
def short2(tmp_path_factory):
    return _demo(tmp_path_factory, "short2", protocol="short", n_subjects=2, seed=5, workers=2)


@pytest.fixture(scope="module")
def fast_and_step(tmp_path_factory):
    fast = _demo(tmp_path_factory, "fast", protocol="short", n_subjects=1, seed=9, mode="fast")
    step = _demo(tmp_path_factory, "step", protocol="short", n_subjects=1, seed=9, mode="step")
    return fast, step


@pytest.mark.slow
def test_fast_path_and_stepwise_loop_give_the_same_hits_and_samples(fast_and_step):
    (rf, sf), (rs, ss) = fast_and_step
    hf, hs = _hits(sf), _hits(ss)
    assert len(hf) > 50
    pd.testing.assert_frame_equal(hf, hs)  # targets, sources, board times to the microsecond
    assert [s.status for s in rf.sessions] == [s.status for s in rs.sessions] == ["complete"] * 2
    for a, b in zip(sf.sessions(), ss.sessions(), strict=True):
        xa, xb = sf.read_samples(a.id), ss.read_samples(b.id)
        assert len(xa) == len(xb) > 1000
        np.testing.assert_array_equal(xa["t_s"].to_numpy(), xb["t_s"].to_numpy())
        np.testing.assert_array_equal(xa["flags"].to_numpy(), xb["flags"].to_numpy())
        va = xa[list(VALUE_COLUMNS)].to_numpy(float)
        vb = xb[list(VALUE_COLUMNS)].to_numpy(float)
        np.testing.assert_allclose(va, vb, rtol=1e-5, atol=1e-6, equal_nan=True)


def test_short_demo_holds_the_engine_invariants(short2):
    result, store = short2
    assert [s.status for s in result.sessions] == ["complete"] * 4
    trials = store.trials()
    assert trials["complete"].all()
    per = trials.groupby(["subject", "section", "part_index", "test"]).size()
    for (_, _, _, test), n in per.items():
        assert n == {"Seq": 3, "RxnS": 2, "RxnM": 2}[test]
    assert trials[trials["section"] == "robot"].groupby("subject")["part_index"].nunique() \
        .eq(3).all()
    hits = store.hits()
    valid = hits[hits["flag"].isna()]
    count = valid.groupby(["trial_id", "test"]).size().reset_index(name="n")
    assert (count[count["test"] == "Seq"]["n"] == 6).all()
    assert (count[count["test"] != "Seq"]["n"] == 4).all()
    stim = store.stimuli()
    assert set(stim[stim["test"] == "RxnS"]["target"]) == {"TM"}
    delays = stim[stim["test"] != "Seq"]["planned_delay_us"].astype(float) / 1e6
    assert delays.between(0.5, 1.0).all()
    # reaction times are physical: no valid reaction faster than 100 ms
    rts = valid[valid["test"] != "Seq"]["rt_us"].astype(float)
    assert (rts >= 100_000).all() and rts.median() < 2_000_000
    assert result.summary and all(r["stable_mean_ms"] for r in result.summary)
    codes = {r["mapping_code"] for r in result.summary}
    assert not codes & set(MAPPING_NAMES)


def test_no_mapping_name_in_any_table_but_the_blinding_key(short2):
    _, store = short2
    for name in S.metadata.tables:
        if name in ("blinding_key", "sample_block", "alembic_version"):
            continue
        frame = store.table(name)
        for col in frame.columns:
            if name == "study" and col == "protocol_text":
                continue  # the protocol lists the mappings it compares, not which code is which
            values = frame[col].dropna().astype(str).str.lower()
            for mapping in MAPPING_NAMES:
                assert not values.eq(mapping).any(), (name, col, mapping)
                assert not values.str.contains(f'"{mapping}"').any(), (name, col, mapping)


def test_robot_hits_come_from_the_robot_end_effector(short2):
    _, store = short2
    hits = store.hits()
    struck = hits[hits["source"].notna()]
    assert set(struck["source"]) == {"proximity"}
    robot = struck[struck["section"] == "robot"]
    assert len(robot) > 100
    # the robot's end-effector is at the robot's (smaller) board when it hits
    samples = store.read_samples(robot["session_id"].iloc[0])
    ee = samples[["robot_ee_x", "robot_ee_y", "robot_ee_z"]].to_numpy()
    assert np.nanmax(ee[:, 0]) < 0.35 and np.isfinite(ee).all()
    human = store.read_samples(struck[struck["section"] == "human"]["session_id"].iloc[0])
    assert human["robot_ee_x"].isna().all() and human["human_ee_x"].notna().all()


def test_samples_are_logged_at_the_protocol_rate(short2):
    _, store = short2
    for s in store.sessions():
        x = store.read_samples(s.id)
        dt = np.diff(x["t_s"].to_numpy())
        np.testing.assert_allclose(dt, 1 / 200, atol=1e-9)


def test_same_seed_same_hits(short2, tmp_path_factory):
    _, store = short2
    _, again = _demo(tmp_path_factory, "again", protocol="short", n_subjects=2, seed=5)
    pd.testing.assert_frame_equal(_hits(store), _hits(again))
    _, other = _demo(tmp_path_factory, "other", protocol="short", n_subjects=1, seed=6)
    h1 = _hits(store)
    h1 = h1[h1["subject"] == "S01"].reset_index(drop=True)
    assert not h1["board_us"].equals(_hits(other)["board_us"])


def test_subjects_in_parallel_processes_give_the_same_hits_as_one_process(tmp_path_factory, short2):
    result_par, par = short2
    assert result_par.workers == 2
    result_one, one = _demo(tmp_path_factory, "one_worker", protocol="short", n_subjects=2,
                            seed=5, workers=1)
    pd.testing.assert_frame_equal(_hits(par), _hits(one))
    assert [(s.subject, s.section, s.trials) for s in result_par.sessions] == \
        [(s.subject, s.section, s.trials) for s in result_one.sessions]


def test_samples_belong_to_the_part_their_trial_is_in(short2):
    """A sample is written under the part it was taken in, also across a part switch
    (the simulation collects samples once a second; the runner collects before it
    switches the writer to the next part)."""
    from batak.analysis import tables as T
    from batak.analysis.export import StudyTables

    _, store = short2
    tb = StudyTables(store)
    s = tb["samples"]
    win = T.trial_windows(tb.data)[["session_id", "start_s", "part"]]
    s = s[s["trial"].notna()][["session_id", "t_s", "part"]]
    m = pd.merge_asof(s.astype({"session_id": object}).sort_values("t_s"),
                      win.astype({"session_id": object}).sort_values("start_s"),
                      left_on="t_s", right_on="start_s", by="session_id",
                      suffixes=("", "_trial"))
    assert len(m) > 1000
    assert (m["part"].astype(float) == m["part_trial"].astype(float)).all()


def test_workers_are_forked_only_from_a_single_threaded_process():
    """A fork copies only the forking thread: with another thread running (it could hold
    a lock the fork would keep forever), workers come from the fork server instead."""
    import sys
    import threading

    from batak.sim.demo import worker_context

    release = threading.Event()
    other = threading.Thread(target=release.wait)
    other.start()
    try:
        assert worker_context().get_start_method() in ("forkserver", "spawn")
    finally:
        release.set()
        other.join()
    if sys.platform.startswith("linux") and threading.active_count() == 1:
        assert worker_context().get_start_method() == "fork"
