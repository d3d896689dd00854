"""A second host on a live session, on a PostgreSQL study: refused, naming the holder;
after a kill -9 of the holder the subject is free (issue 16). The library's lease rules
run on PostgreSQL in tests/cli/test_session_lease.py (``new_db``)."""

import pytest

from tests.cli.terminal import study
from tests.cli.test_session_lease import second_host_story

pytestmark = pytest.mark.pg


def test_a_second_host_is_refused_on_postgresql(pg_server, tmp_path):
    second_host_story(study(tmp_path, db=pg_server.new_database("lease")))
