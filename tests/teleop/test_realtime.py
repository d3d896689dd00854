"""The loop process's real-time measures: what is requested, the one line when refused (the
pure part, with given capabilities and errnos), the OS edge where it can refuse without root,
and a tick that allocates nothing that stays (tracemalloc over many ticks)."""

import errno
import gc
import json
import subprocess
import sys
import tracemalloc

import pytest

from batak.clock import VirtualClock
from batak.teleop import realtime as rt
from batak.teleop.chain import build_loop, build_robot
from batak.teleop.ipc import TimedLink
from batak.teleop.sources import SimulatedPilot

ROOT = rt.Permissions(frozenset({rt.CAP_SYS_NICE, rt.CAP_IPC_LOCK}), 0, 8 << 20,
                      frozenset({0, 1}))
USER = rt.Permissions(frozenset(), 0, 8 << 20, frozenset({0, 1}))


def test_plan_asks_for_every_measure_and_off_for_none():
    assert rt.plan("fifo", frozenset({0, 1, 2, 3})) == rt.Request("fifo", 50, True, 3, True)
    assert rt.plan("rr", frozenset({0, 1}), priority_max=10) == rt.Request("rr", 10, True, 1, True)
    assert rt.plan("fifo", frozenset({2})).cpu is None  # nowhere else to go
    assert rt.plan("off", frozenset({0, 1})) == rt.Request(None, 0, False, None, False)
    with pytest.raises(ValueError, match="allowed: fifo, rr, off"):
        rt.plan("deadline", frozenset({0}))


def test_capabilities_are_read_from_the_effective_set():
    status = "Name:\tpython\nCapInh:\t0000000000000000\nCapEff:\t0000000000804000\n"
    assert rt.capabilities_from_status(status) == {rt.CAP_IPC_LOCK, rt.CAP_SYS_NICE}
    assert rt.capabilities_from_status("Name:\tx\n") == frozenset()


def test_all_granted_is_one_line_naming_each_measure():
    req = rt.plan("fifo", ROOT.cpus)
    line = rt.report(rt.Outcome(req))
    assert line == ("real-time: SCHED_FIFO priority 50, memory locked, on CPU 1, "
                    "no GC in the loop")


def test_an_unprivileged_user_is_told_why_in_one_line():
    req = rt.plan("fifo", USER.cpus)
    refused = (("sched", rt.why_refused("sched", errno.EPERM, USER, req)),
               ("mlock", rt.why_refused("mlock", errno.ENOMEM, USER, req)))
    line = rt.report(rt.Outcome(req, refused))
    assert line == ("real-time: SCHED_FIFO refused (no CAP_SYS_NICE, RLIMIT_RTPRIO 0); "
                    "mlockall refused (no CAP_IPC_LOCK, RLIMIT_MEMLOCK 8192 KiB); "
                    "running at normal priority")
    assert "\n" not in line


def test_a_refusal_despite_permission_blames_the_container_and_keeps_the_rest():
    req = rt.plan("rr", ROOT.cpus)
    why = rt.why_refused("sched", errno.EPERM, ROOT, req)
    assert "cgroup or container" in why
    line = rt.report(rt.Outcome(req, (("sched", why),)))
    assert line.startswith("real-time: SCHED_RR refused (EPERM although permitted")
    assert line.endswith("running at normal priority")
    rtprio_user = rt.Permissions(frozenset(), 99, 8 << 20, frozenset({0, 1}))
    assert "cgroup" in rt.why_refused("sched", errno.EPERM, rtprio_user, req)  # RLIMIT allows
    cpu = rt.why_refused("cpu", errno.EINVAL, ROOT, req)
    assert rt.report(rt.Outcome(req, (("cpu", cpu),))) == (
        "real-time: CPU 1 refused (CPU 1 not allowed (allowed: [0, 1])); running with "
        "SCHED_RR priority 50, memory locked, no GC in the loop")


def test_the_line_says_how_much_memory_is_locked_and_how():
    req = rt.plan("fifo", ROOT.cpus)
    line = rt.report(rt.Outcome(req, on_fault=True, resident_kib=160 * 1024))
    assert line == ("real-time: SCHED_FIFO priority 50, memory locked (on fault, 160 MB "
                    "resident), on CPU 1, no GC in the loop")
    whole = rt.report(rt.Outcome(req, resident_kib=456 * 1024))
    assert "memory locked (456 MB resident)" in whole
    status = "Name:\tpython\nVmLck:\t  464012 kB\nVmRSS:\t  159936 kB\n"
    assert rt.kib_from_status(status, "VmRSS") == 159936
    assert rt.kib_from_status(status, "VmLck") == 464012
    assert rt.kib_from_status(status, "VmSwap") is None


LOCK_THEN_MAP = r"""
import json, re, numpy as np
from batak.teleop import realtime as rt
st = lambda: int(re.search(r"VmRSS:\s+(\d+)", open("/proc/self/status").read())[1])
before = st()
out = rt.apply(rt.Request(None, 0, True, None, False))
locked = st()
big = np.empty(64 << 20, dtype=np.uint8)  # mapped, never touched
print(json.dumps({"refused": out.refused, "before": before, "locked": locked, "after": st(),
                  "on_fault": getattr(out, "on_fault", None)}))
"""


def test_locking_memory_pins_what_is_resident_not_every_mapping():
    """In a process of its own (the lock would pin pytest's memory): mlockall makes nothing
    resident that was not (numba's and scipy's libraries, a thread's stack, a buffer mapped
    later and never touched); it used to make every mapping resident, about 456 MB in the
    loop process."""
    run = subprocess.run([sys.executable, "-c", LOCK_THEN_MAP], capture_output=True, text=True,
                         check=True)
    got = json.loads(run.stdout)
    if got["refused"]:
        pytest.skip(f"mlockall refused here: {got['refused']}")
    assert got["locked"] - got["before"] < 8 * 1024, got
    assert got["after"] - got["locked"] < 8 * 1024, got
    assert got["on_fault"] is True


def test_off_reports_the_baseline():
    assert rt.report(rt.Outcome(rt.plan("off", ROOT.cpus))).startswith("real-time: off")


def test_the_os_edge_collects_a_refusal_instead_of_raising():
    """A CPU this machine does not have: the kernel refuses without needing root."""
    perms = rt.probe()
    req = rt.Request(None, 0, False, 4095, False)
    out = rt.apply(req, perms)
    assert out.refused == (("cpu", rt.why_refused("cpu", errno.EINVAL, perms, req)),)
    assert rt.report(rt.apply(rt.plan("off", perms.cpus), perms)).startswith("real-time: off")


def test_gc_is_off_inside_and_back_on_after():
    assert gc.isenabled()
    with rt.gc_paused(True):
        assert not gc.isenabled()
    assert gc.isenabled()
    with rt.gc_paused(False):
        assert gc.isenabled()


def test_the_tick_keeps_no_allocation(rig):
    """Memory traced over 5,000 ticks of the loop as its process runs it (simulated pilot,
    timed robot link, tick times recorded, samples handed on and dropped, GC off) does not
    grow: nothing is kept per tick, and no tick makes a reference cycle for the GC to find."""
    clock = VirtualClock()
    c = rig.human_targets.centres()
    seq = [c["TM"], c["BL"], c["TR"], c["BM"], c["TL"], c["BR"], c["TM"]]
    pilot = SimulatedPilot(rig.human, seq, [0.6] * 6, rate_hz=rig.loop.rate_hz, hold_s=0.3,
                           t0=0.0, repeat=True)
    samples: list = []
    robot = TimedLink(build_robot(rig), 1024)
    loop = build_loop(rig, "task3d", pilot, clock, robot=robot, sink=samples.append)
    warm, n = 2000, 5000
    traced = [0, 0]
    state = {"k": 0}

    def between() -> None:
        state["k"] += 1
        if len(samples) >= 10:
            samples.clear()
            loop.drain_events()
        if state["k"] == warm:
            traced[0] = tracemalloc.get_traced_memory()[0]
        elif state["k"] == warm + n:
            traced[1] = tracemalloc.get_traced_memory()[0]

    tracemalloc.start()
    try:
        with rt.gc_paused(True):
            loop.run(warm + n + 1, record_ticks=True, between=between)
    finally:
        tracemalloc.stop()
    assert loop.ticks == warm + n + 1
    assert traced[1] - traced[0] < 1024, f"{traced[1] - traced[0]} bytes kept over {n} ticks"


def test_the_schedule_skips_ticks_only_when_more_than_a_period_late():
    from batak.teleop.loop import next_tick

    T = 0.001
    assert next_tick(10.0, 5, T, 10.0042) == 5  # early: sleep until it is due
    assert next_tick(10.0, 5, T, 10.0059) == 5  # late by less than a period: run it now
    assert next_tick(10.0, 5, T, 10.0094) == 9  # 4.4 periods late: 5-8 skipped, 9 runs
