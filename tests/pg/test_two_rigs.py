"""Two rig processes, six subjects, one PostgreSQL study at once (issue 7's concurrency test).

Both rigs go through all six subjects, in opposite orders, starting together: they meet
in the middle and race for the same subjects. Afterwards every hit a rig recorded is in
the database exactly once, the allocation is claimed once per subject and balanced, and
no subject ran a section twice.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from batak.engine.protocol import load_protocol
from batak.engine.study import create_study
from batak.store import open_store
from batak.store.check import check_database
from tests.engine.rig import SUBJECTS

pytestmark = [pytest.mark.pg, pytest.mark.slow]


def test_two_rigs_six_subjects_one_database(pg_server, tmp_path):
    url = pg_server.new_database("tworigs")
    with open_store(url, create=True) as store:
        create_study(store, load_protocol("short"), seed=3, n_slots=len(SUBJECTS))
        for code, (l1, up, fo) in SUBJECTS.items():
            store.add_subject(code, l1, up, fo)
    go = tmp_path / "go"
    codes = list(SUBJECTS)
    rigs = [subprocess.Popen([sys.executable, "-m", "tests.pg.rig_child", url, str(go),
                              str(seed), ",".join(order)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            for seed, order in ((3, codes), (4, codes[::-1]))]
    for rig in rigs:
        assert json.loads(rig.stdout.readline()) == {"ready": True}
    go.touch()
    lines = []
    for rig in rigs:
        out, err = rig.communicate(timeout=300)
        assert rig.returncode == 0, err
        lines.append([json.loads(line) for line in out.splitlines()])

    ran = [r for rig in lines for r in rig if "session" in r]
    assert sorted((r["subject"], r["section"]) for r in ran) == sorted(
        (c, s) for c in codes for s in ("human", "robot"))  # each exactly once, none lost
    assert all(r["status"] == "complete" for r in ran)
    assert all(any("session" in r for r in rig) for rig in lines)  # both rigs worked

    with open_store(url) as store:
        sessions = store.sessions()
        assert len(sessions) == 12 and len({(s.subject_code, s.section) for s in sessions}) == 12
        hits = store.hits()
        assert hits["hit_id"].is_unique
        assert not hits.duplicated(["trial_id", "hit_index"]).any()
        per_session = hits.groupby("session_id").size().to_dict()
        assert per_session == {r["session"]: r["hits"] for r in ran}  # every hit, once
        slots = store.allocation()
        assert sorted(s.subject_code for s in slots) == codes  # one slot per subject
    result = check_database(url)
    assert result.ok, result.problems  # includes: allocation balanced, no slot claimed twice
