"""The power surrogate agrees with the full chain (issue 20 part 3): a small wang2021 study of
S01 and S02 through the whole simulator (board, engine, 1 kHz teleop chain, robot dynamics),
against 200 surrogate replicates of the same two subjects in the same mapping orders.
``RIG_FACTOR`` was measured at seed 1; this study runs at seed 2 (out of sample)."""

import sqlite3

import numpy as np
import pytest

from batak.analysis.export import StudyTables
from batak.builtin import SUBJECTS_DIR
from batak.engine.protocol import load_protocol
from batak.sim import load_subjects
from batak.sim.demo import run_demo
from batak.sim.surrogate import design, simulate, values_of
from batak.store import open_store

REPLICATES = 200
COMBOS = [(t, m) for t in ("Seq", "RxnS", "RxnM") for m in ("joint", "task")]


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    db = str(tmp_path_factory.mktemp("surrogate") / "full.sqlite")
    run_demo(db, n_subjects=2, seed=2, workers=1)
    with sqlite3.connect(db) as c:  # the test is the unblinded analyst
        key = dict(c.execute("select code, mapping from blinding_key"))
    store = open_store(db)
    try:
        trials = StudyTables(store)["trials"]
    finally:
        store.close()
    trials = trials.assign(mapping=trials["mapping"].map(key))
    full = trials[(trials["section"] == "robot") & trials["complete"].astype(bool)]
    subjects = load_subjects(SUBJECTS_DIR)[:2]
    joint_first = np.array([full[(full.subject == s.code) & (full.part == 1)].mapping.iloc[0]
                            == "joint" for s in subjects])
    v = {k: np.tile(x, REPLICATES) for k, x in values_of(subjects).items()}
    sim = simulate(design(load_protocol("wang2021")), v, np.tile(joint_first, REPLICATES),
                   np.random.default_rng(0))
    return full, sim, [s.code for s in subjects]


def _full(full, code, test, mapping):
    return full[(full.subject == code) & (full.test == test) & (full.mapping == mapping)]


def _sim(values, i):
    return values.reshape(REPLICATES, 2)[:, i]


@pytest.mark.slow
def test_stable_means_agree(both):
    full, sim, codes = both
    ratios = []
    for test, mapping in COMBOS:
        for i, code in enumerate(codes):
            chain = _full(full, code, test, mapping)["mean_ms"].tail(10).mean() / 1000.0
            ratios.append(chain / _sim(sim.stable_means(test, mapping), i).mean())
    err = np.abs(np.array(ratios) - 1.0)
    assert err.max() < 0.12 and np.median(err) < 0.05, ratios


@pytest.mark.slow
def test_adaptation_windows_agree(both):
    full, sim, codes = both
    for test, mapping in COMBOS:
        for i, code in enumerate(codes):
            n = _sim(sim.n_trials(test, mapping), i)
            assert n.min() <= len(_full(full, code, test, mapping)) <= n.max(), (test, mapping)


@pytest.mark.slow
def test_error_counts_agree(both):
    full, sim, codes = both
    for test in ("RxnS", "RxnM"):
        for i, code in enumerate(codes):
            chain = sum(int(g.n_anticipations.sum() + g.n_errors.sum()) for g in
                        (_full(full, code, test, m) for m in ("joint", "task")))
            surr = sum(_sim(np.nansum(sim.errors[(test, m)], axis=1), i)
                       for m in ("joint", "task"))
            lo, hi = np.percentile(surr, [0.5, 99.5])
            assert lo <= chain <= hi, (test, code, chain, lo, hi)
