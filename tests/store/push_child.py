"""Push a rig's study and SIGKILL this process half way through the hit table.

Usage: python -m tests.store.push_child RIG_URL CENTRAL_URL
"""

import os
import signal
import sys

from batak.store import sync


def main() -> None:
    rig, central = sys.argv[1], sys.argv[2]

    def progress(table: str, new: int, present: int) -> None:
        if table == "hit" and new + present >= 20:
            print(f"killed in {table} after {new} rows", flush=True)
            os.kill(os.getpid(), signal.SIGKILL)

    sync.push(rig, central, chunk_rows=10, progress=progress)


if __name__ == "__main__":
    main()
