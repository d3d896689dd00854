"""What Linux gives the 1 kHz loop process when it is permitted, and one line saying what not.

Four measures, the usual ones for a periodic control thread (ros2_control's, cyclictest's):
a real-time scheduling class (SCHED_FIFO or SCHED_RR: the loop runs the moment its sleep ends,
ahead of every ordinary process), locked memory (``mlockall(MCL_CURRENT | MCL_FUTURE |
MCL_ONFAULT)``: what the loop has touched stays resident, no swap-in inside a tick), one CPU
(affinity: no migration between ticks) and, for Python, no cyclic garbage collector during the
loop (``gc.freeze`` then ``gc.disable``: a collection walks every tracked object and can take
milliseconds).

The decisions are pure and tested with given capabilities and errors: ``plan`` (what to
request), ``why_refused`` (the reason for an ``OSError``) and ``report`` (the one line). The OS
edge is ``probe`` (capabilities and limits of this process) and ``apply`` (the system calls),
kept thin.

Memory is locked on fault (Linux >= 4.4; an older kernel refuses the flag and gets the whole
lock): without it mlockall makes every page of every mapping resident, and numba, llvmlite and
scipy (numba imports it) are mapped in the loop process, so about 456 MB were pinned for a
loop whose pages fill about 160 MB; each thread's 8 MB stack too (MCL_FUTURE). On fault,
only what is resident is pinned, and a page the loop touches later stays once touched; the
loop loads its compiled code before the lock (``TeleopLoop.warm``), so its ticks touch
little that is new. The one line says what is resident (``VmRSS``: locked, all of it).

Each measure that is refused leaves the loop running without it: a rehearsal laptop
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
MCL_CURRENT, MCL_FUTURE, MCL_ONFAULT = 1, 2, 4
"""mlockall's flags (Linux on x86 and arm)."""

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
    on_fault: bool = False
    """Memory locked as it is touched (MCL_ONFAULT), not made resident all at once."""
    resident_kib: int | None = None
    """VmRSS after the lock (KiB), when memory was locked: what is pinned."""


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


def kib_from_status(text: str, key: str) -> int | None:
    """A ``<key>: <n> kB`` figure of /proc/<pid>/status (VmRSS, VmLck), in KiB."""
    for line in text.splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1])
    return None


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
        elif outcome.resident_kib is None:
            parts.append("memory locked")
        else:
            how = "on fault, " if outcome.on_fault else ""
            parts.append(f"memory locked ({how}{outcome.resident_kib / 1024:.0f} MB resident)")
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
    caps = capabilities_from_status(_status())
    return Permissions(caps, resource.getrlimit(resource.RLIMIT_RTPRIO)[0],
                       resource.getrlimit(resource.RLIMIT_MEMLOCK)[0],
                       frozenset(os.sched_getaffinity(0)),
                       os.sched_get_priority_max(os.SCHED_FIFO))


def _status() -> str:
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            return f.read()
    except OSError:
        return ""


def _mlockall() -> tuple[int, bool]:
    """mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT) through libc, or without
    MCL_ONFAULT where the kernel does not know it (EINVAL); (0 or the errno, on fault)."""
    libc = ctypes.CDLL(None, use_errno=True)
    for flags in (MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT, MCL_CURRENT | MCL_FUTURE):
        if libc.mlockall(flags) == 0:
            return 0, bool(flags & MCL_ONFAULT)
        err = ctypes.get_errno()
        if err != E.EINVAL:
            return err, False
    return err, False


def apply(request: Request, perms: Permissions | None = None) -> Outcome:
    """Make the request for the calling thread (Linux schedules threads: threads it starts
    later inherit policy and affinity). Refusals are collected, never raised."""
    perms = perms or probe()
    refused = []
    locked = {}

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

        def lock() -> int:
            err, locked["on_fault"] = _mlockall()
            return err

        attempt("mlock", lock)
        if not refused or refused[-1][0] != "mlock":
            locked["resident_kib"] = kib_from_status(_status(), "VmRSS")
    if request.cpu is not None:
        attempt("cpu", lambda: os.sched_setaffinity(0, {request.cpu}))
    return Outcome(request, tuple(refused), **locked)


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
