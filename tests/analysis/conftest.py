import pytest

from batak.store import open_store
from tests.analysis.known import build


@pytest.fixture(scope="module")
def known(tmp_path_factory):
    """The known-values study (blinded), opened read-only by convention."""
    path = tmp_path_factory.mktemp("known") / "known.sqlite"
    ids = build(path)
    store = open_store(str(path))
    yield store, ids
    store.close()


@pytest.fixture
def known_unblinded(tmp_path):
    path = tmp_path / "unblinded.sqlite"
    ids = build(path)
    store = open_store(str(path))
    store.record_unblinding("statistician", "analysis after the last session")
    yield store, ids
    store.close()
