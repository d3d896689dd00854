"""The simulation's time grid is the rig's loop rate: a rig at a rate it cannot tick is
refused in one line naming the file and the key, before anything runs."""

import numpy as np
import pytest

from batak.board.virtual import BoardWorld, VirtualBoard
from batak.builtin import SUBJECTS_DIR
from batak.clock import VirtualClock
from batak.engine.protocol import load_protocol
from batak.errors import ConfigError
from batak.sim.behaviour import SimulatedSubject
from batak.sim.driver import SimulatedRig
from batak.sim.subject_file import load_subjects
from batak.sim.ticks import RATE_HZ, rate_of, tick_after, tick_at_or_before
from batak.teleop.rig import DEFAULT_RIG, load_rig


def _simulated(rig, section: str, mode: str) -> SimulatedRig:
    protocol = load_protocol("short")
    params = load_subjects(SUBJECTS_DIR)[0]
    clock = VirtualClock()
    board = VirtualBoard(clock, BoardWorld(seed=1, positions=((0.3, 0.0, 0.0),) * 6))
    return SimulatedRig(SimulatedSubject(params, np.random.default_rng(1)), board, clock,
                        protocol, section, rig=rig, mode=mode)


@pytest.mark.parametrize("section", ["human", "robot"])
@pytest.mark.parametrize("mode", ["fast", "step"])
def test_a_rig_at_another_loop_rate_is_refused_by_the_simulation(tmp_path, section, mode):
    text = DEFAULT_RIG.read_text()
    assert "rate_hz = 1000 " in text
    path = tmp_path / "rig_500.toml"
    path.write_text(text.replace("rate_hz = 1000 ", "rate_hz = 500 ", 1))
    rig = load_rig(path)  # a valid rig: the real loop runs at 500 Hz
    assert rig.loop.rate_hz == 500
    with pytest.raises(ConfigError) as err:
        _simulated(rig, section, mode)
    assert str(err.value) == (f"{path}: key 'loop.rate_hz': expected 1000 Hz, the rate "
                              "batak's simulation ticks the chain at, got 500.0")


def test_the_default_rig_is_simulated_at_its_own_rate():
    rig = load_rig()
    assert rate_of(rig) == RATE_HZ == rig.loop.rate_hz
    assert _simulated(rig, "robot", "fast").chain.rate == rig.loop.rate_hz


def test_host_times_fall_on_the_tick_grid():
    assert tick_at_or_before(0.0) == 0 and tick_after(0.0) == 1
    assert tick_at_or_before(0.0015) == 1 and tick_at_or_before(0.002) == 2
    assert tick_at_or_before(0.3) == 300  # 0.3 * 1000 is 300.00000000000006; 300 / 1000 <= 0.3
