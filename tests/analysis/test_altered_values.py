"""A number column holding text (SQLite keeps whatever it is given: a hand edit, another
tool) is one line in an export and a problem in ``db check``, not a traceback or "ok"."""

import shutil
import sqlite3
import subprocess
import sys

import pytest
from sqlalchemy.engine import make_url

from tests.cli.test_commands import fails


@pytest.fixture
def altered(known, tmp_path):
    store, _ = known
    if store.url.get_backend_name() != "sqlite":
        pytest.skip("PostgreSQL enforces column types itself")
    path = tmp_path / "altered.sqlite"
    shutil.copy(make_url(str(store.url)).database, path)
    with sqlite3.connect(path) as conn:
        conn.execute("update hit set rt_us = 'abc' where rowid = "
                     "(select min(rowid) from hit where rt_us is not null)")
    return str(path)


def test_an_export_names_the_altered_column(altered, tmp_path):
    out = tmp_path / "hits.csv"
    code, line = fails("export", "hits", "--db", altered, "--out", str(out))
    assert code == 5 and "column rt_us holds 'abc'" in line
    assert not out.exists()


def test_db_check_reports_text_in_a_number_column(altered):
    proc = subprocess.run([sys.executable, "-m", "batak", "db", "check", "--db", altered],
                          capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode != 0
    assert "types: 1 hit.rt_us value(s) are not numbers (first: 'abc')" in proc.stderr
