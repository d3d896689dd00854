"""The benchmark's own load: bounded, stopped by itself, and every child reaped."""

import multiprocessing as mp
import os
import signal
import subprocess
import sys

import pytest

from batak.errors import TeleopError
from batak.teleop.stress import StressLoad


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def test_the_load_stops_by_itself_at_its_deadline():
    load = StressLoad(workers=2, mem_mb=1, max_s=0.5)
    with load:
        for p in load.procs:
            p.join(120.0)  # a bound for a busy machine; the load ends at its own deadline
        codes = [p.exitcode for p in load.procs]
    assert codes == [0, 0]  # ended by themselves, not terminated (which is -15)
    assert not set(load.procs) & set(mp.active_children())
    assert all(_gone(p.pid) for p in load.procs)


def test_leaving_early_as_on_ctrl_c_reaps_every_child():
    with pytest.raises(KeyboardInterrupt), StressLoad(workers=3, mem_mb=1, max_s=600) as load:
        pids = [p.pid for p in load.procs]
        assert all(p.is_alive() for p in load.procs)
        raise KeyboardInterrupt
    assert len(pids) == 3
    assert all(p.exitcode is not None for p in load.procs)
    assert all(_gone(pid) for pid in pids)


HOLDER = """
import signal, time
from batak.teleop.stress import StressLoad
signal.signal(signal.SIGINT, signal.default_int_handler)  # as at a terminal, whatever we inherit
with StressLoad(workers=2, mem_mb=1, max_s=600) as load:
    print(" ".join(str(p.pid) for p in load.procs), flush=True)
    time.sleep(600)
"""


def test_a_real_ctrl_c_to_the_process_group_leaves_no_child():
    """SIGINT to the whole group, as a terminal sends it: the children ignore it, the parent
    stops and reaps them on its way out."""
    holder = subprocess.Popen([sys.executable, "-c", HOLDER], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        pids = [int(x) for x in holder.stdout.readline().split()]  # the load is up
        assert len(pids) == 2 and not any(_gone(pid) for pid in pids)
        os.killpg(holder.pid, signal.SIGINT)
        holder.wait(120.0)  # a bound for a busy machine
    finally:
        if holder.poll() is None:
            os.killpg(holder.pid, signal.SIGKILL)
            holder.wait()
    assert "KeyboardInterrupt" in holder.stderr.read()  # the parent's, not a child's crash
    assert all(_gone(pid) for pid in pids)


def test_sizes_must_be_positive():
    with pytest.raises(TeleopError, match="must be > 0"):
        StressLoad(workers=1, mem_mb=0)
