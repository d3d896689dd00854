"""Run a subject's human section and SIGKILL this very process after N committed hits.

Usage: python -m tests.engine.crash_child DB N
"""

import os
import signal
import sys

from batak.engine import events as ev
from tests.engine.rig import make_rig, run_section


def main() -> None:
    db, n = sys.argv[1], int(sys.argv[2])
    store, clock, board, client, subject = make_rig(db, "short")
    hits = 0

    def after(action) -> None:
        nonlocal hits
        if isinstance(action, ev.RecordHit):
            hits += 1
            if hits >= n:
                print(f"killed after {hits} hits", flush=True)
                os.kill(os.getpid(), signal.SIGKILL)

    run_section(store, client, "S01", "human", on_action=after)


if __name__ == "__main__":
    main()
