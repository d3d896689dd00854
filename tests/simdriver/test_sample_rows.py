"""Both chains log the sample rows the rig asks for: its rate, the layout's columns."""

import dataclasses

import numpy as np
import pytest

from batak.board.virtual import BoardWorld, VirtualBoard
from batak.builtin import SUBJECTS_DIR
from batak.clock import VirtualClock
from batak.engine.protocol import load_protocol
from batak.samplerow import SAMPLE_ROW
from batak.sim.behaviour import SimulatedSubject
from batak.sim.driver import SimulatedRig
from batak.sim.subject_file import load_subjects
from batak.teleop.rig import load_rig


def _rows(section: str, mode: str, publish_hz: float, until_s: float = 0.5) -> np.ndarray:
    """The rows a simulated subject at rest logs in the first ``until_s`` of a session."""
    protocol = load_protocol("short")
    params = load_subjects(SUBJECTS_DIR)[0]
    rig = load_rig()
    rig = dataclasses.replace(rig, loop=dataclasses.replace(rig.loop, publish_hz=publish_hz))
    length = params.anthropometrics.arm_length_m if section == "human" else rig.robot.length
    targets = tuple(tuple(float(v) * length for v in protocol.targets_ndl[n])
                    for n in ("TL", "TM", "TR", "BL", "BM", "BR"))
    clock = VirtualClock()
    board = VirtualBoard(clock, BoardWorld(seed=1, positions=targets))
    sim = SimulatedRig(SimulatedSubject(params, np.random.default_rng(1)), board, clock,
                       protocol, section, rig=rig, mode=mode)
    board.advance_to(until_s)
    return sim.samples(until_s)


@pytest.mark.parametrize("section", ["human", "robot"])
@pytest.mark.parametrize("publish_hz", [200.0, 100.0, 1000.0])
def test_both_chains_log_at_the_rigs_publish_rate(section, publish_hz):
    fast, step = _rows(section, "fast", publish_hz), _rows(section, "step", publish_hz)
    every = round(1000 / publish_hz)
    for rows in (fast, step):
        assert rows.shape == (501 // every, SAMPLE_ROW.width)  # ticks 0 .. 500
        np.testing.assert_allclose(np.diff(rows[:, SAMPLE_ROW.slice("t")], axis=0),
                                   1 / publish_hz, atol=1e-9)
        assert rows[0, SAMPLE_ROW["t"].start] == pytest.approx((every - 1) / 1000)
    np.testing.assert_array_equal(fast[:, SAMPLE_ROW.slice("t")], step[:, SAMPLE_ROW.slice("t")])
    np.testing.assert_array_equal(fast[:, SAMPLE_ROW.slice("flags")],
                                  step[:, SAMPLE_ROW.slice("flags")])
    np.testing.assert_allclose(fast, step, rtol=1e-7, atol=1e-9, equal_nan=True)
    robot_measured = ~np.isnan(fast[:, SAMPLE_ROW.slice("robot_ee")])
    assert robot_measured.all() if section == "robot" else not robot_measured.any()
