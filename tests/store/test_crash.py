"""Committed hits survive a writer process that dies without closing anything."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

from batak.store import Store, open_store
from tests.store.helpers import make_test

ROOT = Path(__file__).resolve().parents[2]

WRITER = """
import os, sys
import numpy as np
from batak.store import SampleWriter, open_store
store = open_store(sys.argv[1])
session_id, test_id, limit = sys.argv[2], sys.argv[3], int(sys.argv[4])
writer = SampleWriter(store, session_id, block_rows=50)
number, index = 1, 0
trial = store.start_trial(test_id, number)
for n in range(1, 10**9):
    index += 1
    block = np.zeros((10, 24)); block[:, 0] = n + np.arange(10) / 10
    writer.append(block)
    store.add_hit(trial, index, "TM", "button", n * 1000, rt_us=250_000)
    print(n, flush=True)  # only after add_hit returned, i.e. committed
    if index == 10:
        store.end_trial(trial, True)
        number, index = number + 1, 0
        trial = store.start_trial(test_id, number)
    if n == limit:
        os._exit(0)  # no close, no flush, no atexit
"""


def _spawn(store_url: str, session_id: str, test_id: str, limit: int) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", WRITER, store_url, session_id, test_id,
                             str(limit)], cwd=ROOT, stdout=subprocess.PIPE, text=True)


def test_hits_survive_sigkill(study: Store, store_url: str) -> None:
    session_id, test_id = make_test(study)
    proc = _spawn(store_url, session_id, test_id, limit=10**9)
    acknowledged = 0
    for line in proc.stdout:
        acknowledged = int(line)
        if acknowledged >= 45:
            break
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    proc.stdout.close()
    with open_store(store_url) as reopened:
        assert reopened.integrity_check() == "ok"
        hits = reopened.hits(session_id=session_id)
        # every acknowledged hit survived; the child may have committed more before the
        # kill landed (the pipe and the scheduler decide how many), never fewer
        assert len(hits) >= acknowledged
        assert hits["board_us"].tolist() == [n * 1000 for n in range(1, len(hits) + 1)]
        (test,) = reopened.session_progress(session_id).parts[0].tests
        assert test.ended == tuple(range(1, len(test.ended) + 1))
        assert len(test.interrupted) <= 1  # the trial the kill cut short
        assert reopened.session(session_id).status is None  # still open: to be resumed


def test_hits_survive_os_exit(study: Store, store_url: str) -> None:
    session_id, test_id = make_test(study)
    proc = _spawn(store_url, session_id, test_id, limit=25)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0 and out.split()[-1] == "25"
    with open_store(store_url) as reopened:
        assert reopened.integrity_check() == "ok"
        assert len(reopened.hits()) == 25
        (test,) = reopened.session_progress(session_id).parts[0].tests
        assert (test.ended, test.interrupted, test.next_number) == ((1, 2), (3,), 4)
