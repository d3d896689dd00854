"""A whole human section of ``protocols/short.toml`` on emulated time against the
firmware in simavr: the engine's ``SessionRunner`` and the real ``BoardClient`` on the
harness pty, the clock being the emulator's cycle count (stepped harness), and a
subject who presses each lit target exactly ``DELAY_US`` after its LED-on edge."""

from __future__ import annotations

import numpy as np
import pytest

from batak.board.client import BoardClient
from batak.board.emulated import (
    CYCLES_PER_US,
    EmulatedBoard,
    EmulatedClock,
    EmulatedPort,
    ScriptedPresser,
    missing_tools,
)
from batak.engine.protocol import load_protocol
from batak.engine.runner import ScriptedOperator, SessionRunner
from batak.engine.study import create_study, open_or_resume
from batak.store import open_store

_missing = missing_tools()
pytestmark = [pytest.mark.skipif(
    bool(_missing), reason=f"avr-gcc/simavr not installed (missing: {', '.join(_missing)})"),
    pytest.mark.slow, pytest.mark.xdist_group("firmware")]

DELAY_US = 213_457  # not a round number: no alignment with ticks, overflows or heartbeats


def test_human_section_of_short_protocol_on_emulated_time(tmp_path):
    store = open_store(str(tmp_path / "study.sqlite"), create=True)
    protocol = load_protocol("short")
    create_study(store, protocol, seed=5, n_slots=1)
    store.add_subject("S01", 0.06, 0.27, 0.33)
    with EmulatedBoard(step=True) as board:
        clock = EmulatedClock(board)
        ScriptedPresser(board, DELAY_US * CYCLES_PER_US)
        client = BoardClient(lambda: EmulatedPort(board, clock), clock)
        client.connect()
        sid, engine = open_or_resume(store, "S01", "human", "tester", "simavr", 0.6,
                                     track_home=False)
        status = SessionRunner(engine, client, store, sid, ScriptedOperator()).run()
        presses = [e.cycle for e in board.input_edges if e.value == 1]
        emulated_s = clock.now()
        client.close()
    assert status == "complete"
    assert [s.status for s in store.sessions("S01")] == ["complete"]
    assert client.stats.frames_lost == 0

    trials = store.trials()
    assert trials["complete"].all()
    spec = protocol.section("human")
    assert trials.groupby("test").size().to_dict() == {
        test.name: test.stop.trials for test in spec.tests} == {"Seq": 3, "RxnS": 2, "RxnM": 2}
    hits = store.hits()
    assert hits["flag"].isna().all()  # no misses, strays, anticipations or wrong targets
    per_trial = hits.groupby("trial_id").size()
    kinds = trials.set_index("trial_id")["test"]
    hits_per = {test.name: test.hits for test in spec.tests}
    assert (per_trial == kinds[per_trial.index].map(hits_per).to_numpy()).all()

    # Reaction tests: every stored reaction time is the injected delay, to within 1 us.
    rxn = hits[hits["stimulus_id"].notna()]
    assert len(rxn) == 16
    assert np.abs(rxn["rt_us"].astype(float).to_numpy() - DELAY_US).max() <= 1.0
    # Seq: hit-to-hit times equal the injected press cycles' differences to within 1 us.
    seq = hits[hits["test"] == "Seq"].sort_values("board_us")
    board_us = seq["board_us"].astype(float).to_numpy()
    by_cycle = np.array(presses[6:6 + len(seq)], dtype=float) / CYCLES_PER_US  # after calibration
    assert len(by_cycle) == len(board_us) == 18
    stored = seq["rt_us"].astype(float).to_numpy()
    mask = ~np.isnan(stored)
    assert mask.sum() == 15
    within = np.diff(board_us)[np.diff(trials.set_index("trial_id").loc[
        seq["trial_id"], "trial_number"].to_numpy()) == 0]
    assert (stored[mask] == within).all()
    err = (board_us - board_us[0]) - (by_cycle - by_cycle[0])
    assert np.abs(err).max() <= 1.0
    assert emulated_s > 20  # the whole section ran on the board's clock


def test_hits_and_onsets_at_timer5_overflows():
    """The 16-bit Timer5 extended by an overflow count: hits injected at every cycle from
    48 before to 48 after an overflow, and onsets scheduled (AT) at board times either
    side of a tick wrap, on the stepped emulator. A TCNT/TOV race shows as a 32.768 ms
    (or any large) error; the bound is the stamp resolution plus the reference's."""
    from batak.board import messages as m
    from batak.board.host import Received

    ovf = 65536 * 8  # cycles per Timer5 period
    with EmulatedBoard(step=True) as b:
        clock = EmulatedClock(b)
        client = BoardClient(lambda: EmulatedPort(b, clock), clock)
        client.connect()
        client.command(m.Arm(0x3F))

        def first(cls):
            end = clock.now() + 5.0
            while clock.now() < end:
                got = [e.msg for e in client.poll(end)
                       if isinstance(e, Received) and isinstance(e.msg, cls)]
                if got:
                    return got[0]
            raise AssertionError(f"no {cls.__name__}")

        client.command(m.ScheduleOnset(0, m.OnsetMode.AFTER_NOW, 1000))
        onset = first(m.Onset)
        c0 = b.wait_for(lambda: b.led_on_edges(0))[0] - (2 * onset.time_us + 1) * 8
        client.command(m.SetLeds(0))
        k0 = (b.at_cycle - c0) // ovf + 1
        errors = []
        for i, d in enumerate(range(-48, 48)):
            at = c0 + (k0 + i) * ovf + d
            b.press(i % 6, at_cycle=at)
            b.release(i % 6, at_cycle=at + 10_000 * CYCLES_PER_US)
            errors.append(first(m.Hit).time_us - (at - c0) / CYCLES_PER_US)
        assert max(map(abs, errors)) <= 1.5, errors
        for i, d in enumerate(range(-24, 24)):
            now_us = (b.at_cycle - c0) // CYCLES_PER_US
            at_us = ((now_us * 2) // 65536 + 2) * 32768 + d
            target = i % 6
            n = len(b.led_on_edges(target))
            client.command(m.ScheduleOnset(target, m.OnsetMode.AT, at_us))
            onset = first(m.Onset)
            led = b.wait_for(lambda: b.led_on_edges(target)[n:])[0]  # noqa: B023
            assert onset.time_us == at_us
            assert abs((led - c0) / CYCLES_PER_US - at_us) <= 1.0
            client.command(m.SetLeds(0))
        client.close()


def test_a_reset_mid_section_on_the_emulated_firmware(tmp_path):
    """The firmware reset (external reset: RAM lost, boot counter kept in EEPROM) while a
    reaction stimulus is lit: the host sees it, greets the board again and restores it;
    that trial ends incomplete, the section completes with the protocol's counts, and
    every reaction time is still the injected one to within 1 us."""
    from batak.engine import events as ev

    store = open_store(str(tmp_path / "study.sqlite"), create=True)
    protocol = load_protocol("short")
    create_study(store, protocol, seed=5, n_slots=1)
    store.add_subject("S01", 0.06, 0.27, 0.33)
    with EmulatedBoard(step=True) as board:
        clock = EmulatedClock(board)
        ScriptedPresser(board, DELAY_US * CYCLES_PER_US)
        client = BoardClient(lambda: EmulatedPort(board, clock), clock)
        first = client.connect().boot_count
        sid, engine = open_or_resume(store, "S01", "human", "tester", "simavr", 0.6,
                                     track_home=False)
        onsets = []

        def on_action(a) -> None:
            if isinstance(a, ev.RecordStimulus) and a.onset_board_us is not None:
                onsets.append(a)
                if len(onsets) == 6:  # the second stimulus of the second RxnS trial
                    board.reset()

        status = SessionRunner(engine, client, store, sid, ScriptedOperator(),
                               on_action=on_action).run()
        client.close()
    assert status == "complete" and client.hello.boot_count == first + 1
    events = store.events(sid)
    assert (events["kind"] == "board_reset").sum() == 1
    trials = store.trials()
    broken = trials[~trials["complete"].astype(bool)]
    assert broken["reason"].tolist() == ["board_reset"] and broken["test"].tolist() == ["RxnS"]
    done = trials[trials["complete"].astype(bool)]
    assert done.groupby("test").size().to_dict() == {"Seq": 3, "RxnS": 2, "RxnM": 2}
    hits = store.hits()
    rxn = hits[hits["stimulus_id"].notna() & hits["rt_us"].notna()]
    assert np.abs(rxn["rt_us"].astype(float).to_numpy() - DELAY_US).max() <= 1.0
    assert np.all(np.diff(hits["board_us"].dropna().astype(float).to_numpy()) > 0)
