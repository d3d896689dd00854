"""``batak bench teleop --stress --robot emulated:RIG``: the paper's arm through its emulated
actuators, the bus time per tick beside each run's period figures, and every process it
started (emulators, loop processes, the load) gone when it ends, by itself or on Ctrl-C.

Each run's processes are found by a marker in their environment (every descendant inherits
it; other engineers' emulators on the machine do not carry it)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from batak.builtin import PROTOCOLS_DIR

pytestmark = [
    pytest.mark.slow,  # 20-60 s of wall clock on a loaded two-core machine
    pytest.mark.skipif(sys.platform != "linux", reason="reads /proc"),
]
RIG = PROTOCOLS_DIR / "rig_wang2021_arm.toml"
RUNS = ("idle_rt", "idle", "stress_rt", "stress")


def _marked(mark: str) -> list[str]:
    """The command lines of live processes carrying ``mark`` in their environment."""
    want = f"BATAK_BENCH_MARK={mark}".encode()
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            if want in (d / "environ").read_bytes().split(b"\0"):
                out.append((d / "cmdline").read_bytes().replace(b"\0", b" ").decode())
        except OSError:  # gone, or not ours
            continue
    return out


def _bench(tmp_path, mark, loop_seconds, **kw) -> subprocess.Popen:
    env = dict(os.environ, BATAK_BENCH_MARK=mark, TMPDIR=str(tmp_path))
    return subprocess.Popen(
        [sys.executable, "-m", "batak", "bench", "teleop", "--stress", "--json",
         "--robot", f"emulated:{RIG}", "--loop-seconds", str(loop_seconds), "--workers", "1",
         "--mem-mb", "1"], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        **kw)


@pytest.fixture(autouse=True)
def _needs_cheetah():
    pytest.importorskip("batak.teleop.actuators.cheetah_emulator")
    pytest.importorskip("msgpack", reason="python-can's udp_multicast needs msgpack")


def test_the_bench_reports_the_bus_time_and_leaves_nothing_behind(tmp_path):
    mark = uuid.uuid4().hex
    proc = _bench(tmp_path, mark, 0.5)
    out, err = proc.communicate(timeout=300)  # a bound for a busy machine
    assert proc.returncode == 0, err[-800:]
    figures = json.loads(out)
    for run in RUNS:
        p50, p99 = figures[f"bus_us_per_tick_p50_{run}"], figures[f"bus_us_per_tick_p99_{run}"]
        assert 0 < p50 <= p99  # each tick did its bus transactions, timed
        assert f"loop_period_error_us_p99_{run}" in figures
    assert "bus_us_per_tick" not in figures  # the "none" line is sim's alone
    assert _marked(mark) == []
    assert list(tmp_path.iterdir()) == []  # the emulated rig's copy went with its folder


def test_ctrl_c_stops_the_emulators_and_the_loop(tmp_path):
    mark = uuid.uuid4().hex
    proc = _bench(tmp_path, mark, 60, start_new_session=True)
    try:
        deadline = time.monotonic() + 120  # until the loop process runs beside the emulators
        while not any("spawn_main" in c for c in _marked(mark)):
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.1)
        assert sum("_emulator" in c for c in _marked(mark)) == 2
        os.killpg(proc.pid, signal.SIGINT)  # as a terminal sends it, to the whole group
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, err[-800:]
    assert "interrupted" in err
    assert _marked(mark) == []
