"""What Linux gives the 1 kHz loop process when it is permitted, and one line saying what not.

Four measures, the usual ones for a periodic control thread (ros2_control's, cyclictest's):
a real-time scheduling class (SCHED_FIFO or SCHED_RR: the loop runs the moment its sleep ends,
ahead of every ordinary process), locked memory (``mlockall(MCL_CURRENT | MCL_FUTURE)``: no page
fault, no swap-in inside a tick), one CPU (affinity: no migration between ticks) and, for
Python, no cyclic garbage collector during the loop (``gc.freeze`` then ``gc.disable``: a
collection walks every tracked object and can take milliseconds).

The decisions are pure and tested with given capabilities and errors: ``plan`` (what to
request), ``why_refused`` (the reason for an ``OSError``) and ``report`` (the one line). The OS
edge is ``probe`` (capabilities and limits of this process) and ``apply`` (the system calls),
kept thin. Each measure that is refused leaves the loop running without it: a rehearsal laptop
still runs a session, and the line says what its timing is worth.
"""

from __future__ import annotations

import ctypes
import errno as E
import gc
import os
import resource
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

MODES = ("fifo", "rr", "off")
"""``LoopSpec.realtime``: SCHED_FIFO, SCHED_RR, or none of the measures (the baseline)."""

PRIORITY = 50
"""Real-time priority asked for: the middle of 1..99, ros2_control's default for its control
thread; above it stay the kernel's own (migration, watchdog at 99), beside it threaded IRQs."""

CAP_IPC_LOCK = 14
CAP_SYS_NICE = 23
MCL_CURRENT, MCL_FUTURE = 1, 2

_POLICY = {"fifo": ("SCHED_FIFO", os.SCHED_FIFO), "rr": ("SCHED_RR", os.SCHED_RR)}


@dataclass(frozen=True)
class Request:
    """What to ask the kernel for. ``policy`` None: ordinary scheduling (no request)."""

    policy: str | None
    priority: int
    lock_memory: bool
    cpu: int | None
    gc_off: bool


@dataclass(frozen=True)
class Permissions:
    """What this process may ask for: its effective capabilities and its limits."""

    caps: frozenset[int]
    rtprio_limit: int
    memlock_limit: int  # bytes; resource.RLIM_INFINITY for none
    cpus: frozenset[int]
    priority_max: int = 99


@dataclass(frozen=True)
class Outcome:
    """What was granted and what refused (measure -> reason)."""

    request: Request
    refused: tuple[tuple[str, str], ...] = ()


def plan(mode: str, cpus: frozenset[int], priority_max: int = 99) -> Request:
    """The request for ``mode``. The CPU is the highest-numbered allowed one (CPU 0 takes
    most housekeeping and unbound interrupts); with a single allowed CPU none is set."""
    if mode not in MODES:
        raise ValueError(f"real-time mode {mode!r}; allowed: {', '.join(MODES)}")
    if mode == "off":
        return Request(None, 0, False, None, False)
    cpu = max(cpus) if len(cpus) > 1 else None
    return Request(mode, min(PRIORITY, priority_max), True, cpu, True)


def capabilities_from_status(text: str) -> frozenset[int]:
    """The effective capability bits from /proc/<pid>/status (its ``CapEff:`` hex line)."""
    for line in text.splitlines():
        if line.startswith("CapEff:"):
            bits = int(line.split()[1], 16)
            return frozenset(i for i in range(bits.bit_length()) if bits >> i & 1)
    return frozenset()


def _kib(n: int) -> str:
    return "unlimited" if n == resource.RLIM_INFINITY else f"{n // 1024} KiB"


def why_refused(measure: str, err: int, perms: Permissions, request: Request) -> str:
    """A short reason for ``err`` (an errno) refusing ``measure``, from what the process may do."""
    if measure == "sched" and err == E.EPERM:
        if CAP_SYS_NICE not in perms.caps and perms.rtprio_limit < request.priority:
            return f"no CAP_SYS_NICE, RLIMIT_RTPRIO {perms.rtprio_limit}"
        return "EPERM although permitted: no real-time budget in this cgroup or container"
    if measure == "mlock" and err in (E.EPERM, E.ENOMEM, E.EAGAIN):
        if CAP_IPC_LOCK not in perms.caps:
            return f"no CAP_IPC_LOCK, RLIMIT_MEMLOCK {_kib(perms.memlock_limit)}"
        return f"{E.errorcode.get(err, err)}: not enough lockable memory"
    if measure == "cpu" and err == E.EINVAL:
        return f"CPU {request.cpu} not allowed (allowed: {sorted(perms.cpus)})"
    return f"{E.errorcode.get(err, err)}: {os.strerror(err)}"


def report(outcome: Outcome) -> str:
    """The one line for the console and the log: what the loop runs with, what it could not
    get and why."""
    r = outcome.request
    if r.policy is None:
        return "real-time: off (asked for none); ordinary priority, memory unlocked, GC on"
    refused = dict(outcome.refused)
    name = _POLICY[r.policy][0]
    parts, missing = [], []
    if "sched" in refused:
        missing.append(f"{name} refused ({refused['sched']})")
    else:
        parts.append(f"{name} priority {r.priority}")
    if r.lock_memory:
        if "mlock" in refused:
            missing.append(f"mlockall refused ({refused['mlock']})")
        else:
            parts.append("memory locked")
    if r.cpu is not None:
        if "cpu" in refused:
            missing.append(f"CPU {r.cpu} refused ({refused['cpu']})")
        else:
            parts.append(f"on CPU {r.cpu}")
    if r.gc_off:
        parts.append("no GC in the loop")
    if not missing:
        return "real-time: " + ", ".join(parts)
    tail = "running at normal priority" if "sched" in refused else "running with " + \
        ", ".join(parts)
    return "real-time: " + "; ".join(missing) + "; " + tail


# ---------------------------------------------------------------------------- the OS edge
def probe() -> Permissions:
    """This process's capabilities, limits and allowed CPUs."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            caps = capabilities_from_status(f.read())
    except OSError:
        caps = frozenset()
    return Permissions(caps, resource.getrlimit(resource.RLIMIT_RTPRIO)[0],
                       resource.getrlimit(resource.RLIMIT_MEMLOCK)[0],
                       frozenset(os.sched_getaffinity(0)),
                       os.sched_get_priority_max(os.SCHED_FIFO))


def _mlockall() -> int:
    """mlockall(MCL_CURRENT | MCL_FUTURE) through libc; 0 or the errno."""
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
        return 0
    return ctypes.get_errno()


def apply(request: Request, perms: Permissions | None = None) -> Outcome:
    """Make the request for the calling thread (Linux schedules threads: threads it starts
    later inherit policy and affinity). Refusals are collected, never raised."""
    perms = perms or probe()
    refused = []

    def attempt(measure: str, call) -> None:
        try:
            err = call()
        except OSError as exc:
            err = exc.errno
        if err:
            refused.append((measure, why_refused(measure, err, perms, request)))

    if request.policy is not None:
        policy = _POLICY[request.policy][1]
        attempt("sched", lambda: os.sched_setscheduler(
            0, policy, os.sched_param(request.priority)))
    if request.lock_memory:
        attempt("mlock", _mlockall)
    if request.cpu is not None:
        attempt("cpu", lambda: os.sched_setaffinity(0, {request.cpu}))
    return Outcome(request, tuple(refused))


@contextmanager
def gc_paused(off: bool) -> Iterator[None]:
    """No cyclic GC inside: collect once, freeze what survives (later collections skip it),
    disable; the tick makes no reference cycles (tests/teleop/test_realtime.py checks that
    memory does not grow over many ticks), so nothing piles up."""
    if not off:
        yield
        return
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        gc.enable()
        gc.unfreeze()
