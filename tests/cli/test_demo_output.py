"""What ``batak demo`` prints, read as a newcomer reads it: in 80 columns, ending complete,
and saying what to run next on the demo's own database."""

import os
import re
import subprocess
import sys

import pytest

from batak.cli.demo import COMPILE_NOTICE
from batak.store import open_store


def test_demo_output_fits_80_columns_ends_complete_and_says_what_next(tmp_path):
    db = "data/demo.sqlite"  # the default, given: a path the user wrote is printed as written
    proc = subprocess.run(
        [sys.executable, "-m", "batak", "demo", "--protocol", "short", "--subjects", "1",
         "--db", db], cwd=tmp_path, env={**os.environ, "COLUMNS": "80"},
        capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.replace("\r", "\n").splitlines()
    assert all(len(line) <= 80 for line in lines), [line for line in lines if len(line) > 80]
    assert "…" not in proc.stdout  # no header or number cut to fit
    frames = [m.groups() for m in map(re.compile(r"(\d+)/(\d+)").search, lines) if m]
    assert frames and frames[-1][0] == frames[-1][1]  # the last progress frame is complete
    with open_store(str(tmp_path / db)) as store:
        codes = store.mapping_codes()
        trials = len(store.trials())
    assert int(frames[-1][0]) == trials
    table = "\n".join(lines)
    for code in codes:
        assert re.search(rf"robot {code} +│ RxnM +│ +\d+", table)
    assert re.search(r"human +│ Seq +│ +\d+", table)
    for command in ("status", "report", "export hits"):
        assert f"batak {command} --db {db}" in proc.stdout


@pytest.mark.slow
def test_a_cold_kernel_cache_is_announced_once(tmp_path):
    """A new install (here: an empty cache folder) says that the kernels compile first;
    the next run, with them cached, does not."""
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path / "cache"), "COLUMNS": "80"}
    env.pop("NUMBA_CACHE_DIR", None)
    outs = []
    for db in ("a.sqlite", "b.sqlite"):
        proc = subprocess.run(
            [sys.executable, "-m", "batak", "demo", "--protocol", "short", "--subjects", "1",
             "--db", db], cwd=tmp_path, env=env, capture_output=True, text=True,
            timeout=900, check=False)
        assert proc.returncode == 0, proc.stderr
        outs.append(proc.stdout)
    assert COMPILE_NOTICE in " ".join(outs[0].split())
    assert "compiled first" not in outs[1]
