"""A CPU and memory load of batak's own, for ``batak bench teleop --stress``.

Each load process, until its deadline: maps a fresh buffer of ``mem_mb``, writes every page
of it (page faults, memory bandwidth, the shared cache flushed), frees it, then burns the CPU
in arithmetic for as long again; the kind of neighbour a lab PC has (a browser, a compile, the
database). Bounded three ways: in size (``workers`` x ``mem_mb``), in time (each process stops
itself at its deadline, so a killed benchmark leaves nothing running past it) and by
``StressLoad.__exit__``, which stops and reaps every child, on Ctrl-C too (the children
ignore SIGINT: the parent stops them).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time

from batak.errors import TeleopError
from batak.teleop.ipc import sigint_ignored

PAGE = 4096


def _burn(until: float, mem_bytes: int, up) -> None:
    """One load process (top level, so that the spawn context can start it)."""
    up.put(os.getpid())
    x = 1
    while time.monotonic() < until:
        a = time.monotonic()
        buf = bytearray(mem_bytes)  # a fresh mapping: every page faults in below
        buf[::PAGE] = b"\x01" * len(range(0, mem_bytes, PAGE))
        del buf
        spent = time.monotonic() - a
        end = min(until, time.monotonic() + max(spent, 0.005))
        while time.monotonic() < end:
            for i in range(1000):
                x = (x * 1103515245 + i) & 0xFFFFFFFF


class StressLoad:
    """``with StressLoad(workers, mem_mb, max_s):`` the load runs inside the block, at most
    ``max_s`` seconds."""

    def __init__(self, workers: int | None = None, mem_mb: int = 64, max_s: float = 120.0,
                 start_timeout_s: float = 60.0) -> None:
        if mem_mb < 1 or max_s <= 0:
            raise TeleopError(f"stress load: mem_mb {mem_mb} and max_s {max_s} must be > 0")
        self.workers = workers or (os.cpu_count() or 1) + 1
        self.mem_bytes = mem_mb * 1024 * 1024
        self.max_s = max_s
        self.start_timeout_s = start_timeout_s
        self.procs: list = []

    def __enter__(self) -> StressLoad:
        ctx = mp.get_context("spawn")
        up = ctx.Queue()
        until = time.monotonic() + self.max_s
        try:
            for _ in range(self.workers):
                p = ctx.Process(target=_burn, args=(until, self.mem_bytes, up), daemon=True)
                with sigint_ignored():
                    p.start()
                self.procs.append(p)
            for _ in self.procs:  # running, not just forked
                up.get(timeout=self.start_timeout_s)
        except BaseException:
            self.stop()
            raise
        finally:
            up.close()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def stop(self) -> None:
        """Terminate what still runs and reap every child."""
        for p in self.procs:
            if p.is_alive():
                p.terminate()
        for p in self.procs:
            p.join(5.0)
            if p.is_alive():
                p.kill()
                p.join()
