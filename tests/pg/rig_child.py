"""One rig process of the two-rig test: runs subjects in the given order into one database.

Usage: python -m tests.pg.rig_child URL GO_FILE SEED S01,S02,...
Waits for GO_FILE (so both rigs start together), then runs each subject's human and
robot sections; a subject already taken by the other rig is skipped. Prints one JSON
line per section: {"subject", "section", "session", "hits"} or {"refused": reason}.
"""

import json
import sys
import time
from pathlib import Path

from batak.engine import events as ev
from batak.errors import BatakError
from tests.engine.rig import make_rig, run_section


def main() -> None:
    url, go, seed, order = sys.argv[1], Path(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
    store, clock, board, client, subject = make_rig(url, "short", seed=seed, create=False)
    print(json.dumps({"ready": True}), flush=True)
    while not go.exists():
        time.sleep(0.005)
    for code in order.split(","):
        for section in ("human", "robot"):
            hits = 0

            def count(action) -> None:
                nonlocal hits
                hits += isinstance(action, ev.RecordHit)

            try:
                sid, status = run_section(store, client, code, section, on_action=count)
            except BatakError as err:
                print(json.dumps({"subject": code, "section": section, "refused": str(err)}),
                      flush=True)
                break  # the other rig has this subject
            print(json.dumps({"subject": code, "section": section, "session": sid,
                              "status": status, "hits": hits}), flush=True)
    store.close()


if __name__ == "__main__":
    main()
