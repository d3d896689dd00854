"""Large arrays in ordinary pages.

numpy asks for transparent huge pages for every array of 4 MiB or more. On this project's
machines (VMs with free page reporting) a huge page is mostly memory the host has taken
back, and faulting it in costs far more than the same memory in 4 KiB pages: building and
writing the samples table spent about a second more in the kernel (parquet export 3.6 s
-> 2.6 s without). Exports touch each array once, in order, so huge pages buy them
nothing.
"""

from __future__ import annotations

import threading
from contextlib import contextmanager

import numpy as np


class _State:
    lock = threading.Lock()
    depth = 0  # small_pages() blocks open, over all threads
    saved = True  # numpy's setting before the first of them


def _setter():
    core = getattr(np, "_core", None) or getattr(np, "core", None)
    return getattr(getattr(core, "multiarray", None), "_set_madvise_hugepage", None)


@contextmanager
def small_pages():
    """Within: new numpy arrays are not madvised for huge pages (nests, across threads;
    the setting is the process's, restored when the last one leaves)."""
    setter = _setter()
    if setter is None:
        yield
        return
    with _State.lock:
        if _State.depth == 0:
            _State.saved = setter(False)
        _State.depth += 1
    try:
        yield
    finally:
        with _State.lock:
            _State.depth -= 1
            if _State.depth == 0:
                setter(_State.saved)
