"""A study is made whole or not at all; the seal guards unblinding; odd URLs are refused."""

import re

import pytest
import sqlalchemy as sa

from batak.engine.protocol import load_protocol
from batak.engine.study import create_study
from batak.errors import ConfigError, StoreError
from batak.store import open_store
from batak.store import schema as S
from tests.store.helpers import make_study, make_test


def counts(store) -> dict[str, int]:
    with store.engine.connect() as conn:
        return {table.name: conn.execute(sa.select(sa.func.count()).select_from(table))
                .scalar() for table in (S.study, S.blinding_key, S.blinding_seal,
                                        S.allocation)}


def test_a_negative_seed_writes_no_study(store):
    with pytest.raises(ConfigError, match="seed"):
        create_study(store, load_protocol("short"), -5, 6)
    assert set(counts(store).values()) == {0}
    create_study(store, load_protocol("short"), 5, 6)  # the database is not blocked
    assert counts(store)["allocation"] == 6


def test_a_failing_allocation_undoes_the_study_and_its_key(store):
    with pytest.raises(StoreError, match="outside the blinding key"):
        store.create_study_with_key("s", "[study]\n", 1, {"A": "joint", "B": "task"},
                                    [["A", "Z"]])
    assert set(counts(store).values()) == {0}
    store.create_study_with_key("s", "[study]\n", 1, {"A": "joint"}, [["A"]])
    with pytest.raises(StoreError, match="already recorded"):
        store.create_study_with_key("s", "[study]\n", 1, {"A": "joint"}, [["A"]])


def test_unblinding_an_altered_key_is_refused(study):
    study.check_seal()
    with study.engine.begin() as conn:
        conn.execute(S.blinding_key.update().where(S.blinding_key.c.code == "A")
                     .values(mapping="teleport"))
    with pytest.raises(StoreError, match="altered"):
        study.record_unblinding("pi", "analysis")
    assert not study.unblindings()


def test_answers_are_saved_together_or_not_at_all(study):
    session_id, _ = make_test(study)
    study.add_answers(session_id, {"preference": "A"})
    with pytest.raises(StoreError, match="already answered"):
        study.add_answers(session_id, {"hindrance": "cable", "preference": "B"})
    assert list(study.table("answer")["question_key"]) == ["preference"]


@pytest.mark.parametrize("url", ["mysql://x@127.0.0.1:1/none", "foo://bar",
                                 "oracle+cx_oracle://u@h/db"])
def test_open_refuses_other_backends_naming_the_scheme(url):
    scheme = url.split("://")[0]
    with pytest.raises(StoreError, match=re.escape(f"URL scheme {scheme!r}")):
        open_store(url)


def test_the_empty_database_message_names_the_command(sqlite_path):
    sqlite_path.touch()
    with pytest.raises(StoreError, match="batak init") as err:
        open_store(sqlite_path)
    assert "create=True" not in str(err.value)


def test_make_study_still_works(store):  # the single-step writes share the new helpers
    make_study(store)
    assert counts(store) == {"study": 1, "blinding_key": 2, "blinding_seal": 1,
                             "allocation": 6}
