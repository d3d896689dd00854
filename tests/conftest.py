"""Test-wide set-up: temporary files on tmpfs when the machine has one.

Study databases run with synchronous=FULL, so every commit is an fsync; on tmpfs an
fsync costs nothing, which keeps whole simulated studies fast. Crash tests kill
processes, which tmpfs survives like any disk (power loss is not tested here).
"""

import os
import tempfile


def pytest_configure(config):
    shm = "/dev/shm"
    if config.option.basetemp is None and os.path.isdir(shm) and os.access(shm, os.W_OK):
        config.option.basetemp = tempfile.mkdtemp(prefix="batak-pytest-", dir=shm)
