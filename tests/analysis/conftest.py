import pytest

from batak.store import open_store
from tests.analysis.known import build


@pytest.fixture(scope="module")
def known(new_db):
    """The known-values study (blinded), opened read-only by convention."""
    path = new_db("known")
    ids = build(path)
    store = open_store(str(path))
    yield store, ids
    store.close()


@pytest.fixture
def known_unblinded(new_db):
    path = new_db("unblinded")
    ids = build(path)
    store = open_store(str(path))
    store.record_unblinding("statistician", "analysis after the last session")
    yield store, ids
    store.close()
