"""A study database with KNOWN values, written through the store's own API.

Two subjects; key A -> joint, B -> task; S01 runs A then B, S02 B then A. Board times start at
1 s per session and run on; no clock sync, so host seconds = board us / 1e6.

Seq trial k (from 1) has intervals m_k + (-20, -10, 0, 10, 20) ms (mean m_k, SD sqrt(250)):
  human: m_k = 300 + o - 10 k, k = 1..3, plus trial 4 incomplete (one interval, then a miss)
  robot: m_k = base + o - 10 k, k = 1..12, base A = 400, B = 360
with o = 0 for S01 and 20 for S02. S01's robot part-1 Seq trial 5 has an extra wrong-target hit
after its second hit. S02's robot Seq trial 12 in part 2 (mapping A) is excluded by a correction.
RxnS: two trials of three valid reactions, delays 600/700/800 ms:
  human: rts 250, 260, 270 (+o); trial 1 has an anticipation before its second stimulus,
  trial 2 a miss before its second valid reaction.
  robot: A 280, 290, 300 (+o); B 270, 280, 290 (+o).
Samples: S01's robot part 1 (A), Seq trials 7 and 12: human ee on a straight line along y,
robot ee on a line at 30 degrees to it in the frontal plane; five samples before any trial.
"""

from __future__ import annotations

import math

import numpy as np

from batak.store import open_store, sample_dtype

SEQ = ["TL", "TM", "TR", "BR", "BM", "BL"]
PATTERN = (-20, -10, 0, 10, 20)
L_H = {"S01": 0.30 + 0.35, "S02": 0.28 + 0.32}
L_R = 0.35
ANGLE_DEG = 30.0


class Clock:
    def __init__(self) -> None:
        self.us = 1_000_000


def seq_trial(store, test_id, number, clock, m, wrong_after=None, complete=True):
    tid = store.start_trial(test_id, number)
    index = 0
    windows = []
    store.add_hit(tid, index, "TL", "button", clock.us)
    start = clock.us
    index += 1
    for i, d in enumerate(PATTERN):
        if wrong_after == i + 1:
            store.add_hit(tid, index, "BM", "button", clock.us + 1000, None, "wrong_target")
            index += 1
        if not complete and i == 1:
            store.add_hit(tid, index, SEQ[i + 1], None, None, None, "miss")
            store.end_trial(tid, False, "timeout")
            clock.us += 1_000_000
            return tid, (start, clock.us)
        clock.us += (m + d) * 1000
        store.add_hit(tid, index, SEQ[i + 1], "proximity" if i % 2 else "button", clock.us,
                      (m + d) * 1000)
        index += 1
    windows = (start, clock.us)
    store.end_trial(tid, True)
    clock.us += 1_000_000
    return tid, windows


def rxn_trial(store, test_id, number, clock, rts, anticipate=False, miss=False):
    tid = store.start_trial(test_id, number)
    hit = stim = 0
    for j, (rt, delay) in enumerate(zip(rts, (600, 700, 800), strict=True)):
        if anticipate and j == 1:
            sid = store.add_stimulus(tid, stim, "TM", delay * 1000, None)
            stim += 1
            store.add_hit(tid, hit, "TM", "button", clock.us + 100_000, None, "anticipation", sid)
            hit += 1
            clock.us += 200_000
        if miss and j == 1:
            clock.us += delay * 1000
            sid = store.add_stimulus(tid, stim, "TM", delay * 1000, clock.us)
            stim += 1
            store.add_hit(tid, hit, "TM", None, None, None, "miss", sid)
            hit += 1
            clock.us += 3_000_000
        clock.us += delay * 1000
        sid = store.add_stimulus(tid, stim, "TM", delay * 1000, clock.us)
        stim += 1
        clock.us += rt * 1000
        store.add_hit(tid, hit, "TM", "button", clock.us, rt * 1000, None, sid)
        hit += 1
    store.end_trial(tid, True)
    clock.us += 1_000_000
    return tid


def line_samples(t0_us: int, t1_us: int, n: int = 50) -> np.ndarray:
    """Human ee along -y at x 0.5, z 0.1; robot ee along a line 30 deg off it in y-z."""
    s = np.linspace(0.0, 1.0, n)
    a = math.radians(ANGLE_DEG)
    rows = np.zeros(n, dtype=sample_dtype())
    rows["t_s"] = np.linspace(t0_us + 1000, t1_us - 1000, n) / 1e6
    rows["human_ee_x"] = 0.5
    rows["human_ee_y"] = 0.2 - 0.4 * s
    rows["human_ee_z"] = 0.1
    rows["robot_ee_x"] = 0.25
    rows["robot_ee_y"] = 0.1 - 0.2 * s * math.cos(a)
    rows["robot_ee_z"] = 0.05 - 0.2 * s * math.sin(a)
    return rows


def build(path) -> dict:
    """Write the known study; returns ids the tests need."""
    store = open_store(str(path), create=True)
    store.create_study("known", "[study]\nname = 'known'\n", seed=1)
    store.create_blinding_key({"A": "joint", "B": "task"})
    store.write_allocation([["A", "B"], ["B", "A"]], seed=1)
    store.add_subject("S01", 0.05, 0.30, 0.35)
    store.add_subject("S02", 0.05, 0.28, 0.32)
    ids: dict = {"windows": {}}
    for o, code in ((0, "S01"), (20, "S02")):
        order = store.claim_allocation(code).mapping_order
        clock = Clock()
        sid = store.start_session(code, "human", "op", "rig")
        ids[(code, "human")] = sid
        part = store.add_part(sid, 1)
        seq = store.add_test(part, "Seq", 1)
        for k in (1, 2, 3):
            seq_trial(store, seq, k, clock, 300 + o - 10 * k)
        seq_trial(store, seq, 4, clock, 300 + o - 40, complete=False)
        rxn = store.add_test(part, "RxnS", 2)
        rxn_trial(store, rxn, 1, clock, [250 + o, 260 + o, 270 + o], anticipate=True)
        rxn_trial(store, rxn, 2, clock, [250 + o, 260 + o, 270 + o], miss=True)
        store.end_session(sid, "complete")
        clock = Clock()
        sid = store.start_session(code, "robot", "op", "rig")
        ids[(code, "robot")] = sid
        for p, mc in enumerate(order, start=1):
            part = store.add_part(sid, p, mc)
            ids[(code, mc)] = part
            seq = store.add_test(part, "Seq", 1)
            base = {"A": 400, "B": 360}[mc]
            for k in range(1, 13):
                wrong = 2 if (code, p, k) == ("S01", 1, 5) else None
                tid, win = seq_trial(store, seq, k, clock, base + o - 10 * k, wrong)
                ids["windows"][(code, mc, k)] = win
                if (code, mc, k) == ("S02", "A", 12):
                    store.add_correction("exclude", "operator bumped the board", "tester",
                                         trial_id=tid)
            rxn = store.add_test(part, "RxnS", 2)
            rb = {"A": 280, "B": 270}[mc] + o
            rxn_trial(store, rxn, 1, clock, [rb, rb + 10, rb + 20])
            rxn_trial(store, rxn, 2, clock, [rb, rb + 10, rb + 20])
        store.end_session(sid, "complete")
    part_a = ids[("S01", "A")]
    sid = ids[("S01", "robot")]
    before = np.zeros(5, dtype=sample_dtype())
    before["t_s"] = np.linspace(0.1, 0.5, 5)
    store.add_samples(sid, part_a, before)
    for k in (7, 12):
        store.add_samples(sid, part_a, line_samples(*ids["windows"][("S01", "A", k)]))
    store.close()
    return ids
