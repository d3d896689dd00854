"""The allocation is written once and claimed atomically; the key stays hidden until unblinding."""

from __future__ import annotations

import subprocess
import sys
import threading
from pathlib import Path

import pytest

from batak.errors import BlindingError, StoreError
from batak.store import Store
from tests.store.helpers import KEY, make_test

ROOT = Path(__file__).resolve().parents[2]


def test_allocation_is_written_once(study: Store) -> None:
    before = study.allocation()
    with pytest.raises(StoreError, match="allocation already exists"):
        study.write_allocation([["A", "B"]], seed=1)
    assert study.allocation() == before
    assert [s.slot for s in before] == [1, 2, 3, 4, 5, 6]
    assert before[0].mapping_order == ("A", "B") and before[1].mapping_order == ("B", "A")
    assert all(s.subject_code is None and s.seed == 20210101 for s in before)


def test_allocation_uses_only_key_codes(store: Store) -> None:
    store.create_study("s", "p", seed=1)
    with pytest.raises(StoreError, match="blinding key before"):
        store.write_allocation([["A", "B"]], seed=1)
    store.create_blinding_key(KEY)
    with pytest.raises(StoreError, match="outside the blinding key"):
        store.write_allocation([["A", "C"]], seed=1)


def test_claim_gives_slots_in_order_and_keeps_them(study: Store) -> None:
    first = study.claim_allocation("S02")
    second = study.claim_allocation("S01")
    assert (first.slot, second.slot) == (1, 2)
    assert study.claim_allocation("S02") == first
    assert [s.subject_code for s in study.allocation()[:3]] == ["S02", "S01", None]
    with pytest.raises(StoreError, match="no subject"):
        study.claim_allocation("S99")


def test_claims_from_many_threads_never_share_a_slot(store: Store) -> None:
    from tests.store.helpers import make_study
    make_study(store, subjects=8, slots=6)
    results: dict[str, object] = {}

    def claim(code: str) -> None:
        try:
            results[code] = store.claim_allocation(code).slot
        except StoreError as err:
            results[code] = str(err)

    threads = [threading.Thread(target=claim, args=(f"S{i:02d}",)) for i in range(1, 9)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    slots = sorted(v for v in results.values() if isinstance(v, int))
    refusals = [v for v in results.values() if isinstance(v, str)]
    assert slots == [1, 2, 3, 4, 5, 6]
    assert len(refusals) == 2 and all("allocation exhausted" in r for r in refusals)


CLAIMER = """
import sys
from batak.store import open_store
store = open_store(sys.argv[1])
for code in sys.argv[2:]:
    print(code, store.claim_allocation(code).slot, flush=True)
"""


def test_claims_from_two_processes_never_share_a_slot(store: Store, store_url: str) -> None:
    from tests.store.helpers import make_study
    make_study(store, subjects=6, slots=6)
    procs = [subprocess.Popen([sys.executable, "-c", CLAIMER, store_url, *codes],
                              cwd=ROOT, stdout=subprocess.PIPE, text=True)
             for codes in (["S01", "S03", "S05"], ["S02", "S04", "S06"])]
    outputs = [p.communicate(timeout=60)[0] for p in procs]
    assert all(p.returncode == 0 for p in procs)
    claimed = dict(line.split() for out in outputs for line in out.splitlines())
    assert sorted(int(v) for v in claimed.values()) == [1, 2, 3, 4, 5, 6]
    assert {s.subject_code: str(s.slot) for s in store.allocation()} == claimed


def test_key_hidden_until_unblinding(study: Store) -> None:
    with pytest.raises(BlindingError, match="blinded"):
        study.reveal_mapping_key()
    with pytest.raises(BlindingError):
        study.table("blinding_key")
    assert study.mapping_codes() == ("A", "B")
    with pytest.raises(BlindingError, match="reason"):
        study.record_unblinding("alice", "  ")
    study.record_unblinding("alice", "primary analysis locked", scope="study")
    (record,) = study.unblindings()
    assert (record.who, record.reason, record.scope) == ("alice", "primary analysis locked",
                                                         "study")
    assert record.at.endswith("+00:00")
    assert study.reveal_mapping_key() == KEY


def test_blinding_key_is_written_once(study: Store) -> None:
    with pytest.raises(StoreError, match="already exists"):
        study.create_blinding_key({"A": "task", "B": "joint"})
    assert study.mapping_codes() == ("A", "B")


def test_blinding_key_must_be_a_bijection(store: Store) -> None:
    with pytest.raises(StoreError, match="different mapping"):
        store.create_blinding_key({"A": "joint", "B": "joint"})
    with pytest.raises(StoreError, match="letters or digits"):
        store.create_blinding_key({"A,B": "joint"})
    assert store.mapping_codes() == ()


def test_no_mapping_name_reaches_reads_or_messages(study: Store) -> None:
    session_id, test_id = make_test(study)
    sealed = study.sealed_mapping("A")
    assert sealed.unseal() == "joint"
    visible = [repr(sealed), str(sealed), f"{sealed}"]
    trial_id = study.start_trial(test_id, 1)
    study.add_hit(trial_id, 1, "TM", "button", 5)
    study.add_event(session_id, "mapping_switch", {"code": "A"})
    for frame in (study.trials(), study.hits(), study.stimuli(), study.events()):
        visible.append(frame.to_csv())
    for name in ("part", "allocation", "session", "event"):
        visible.append(study.table(name).to_csv())
    for bad in (lambda: study.add_part(session_id, 2, "Z"),
                lambda: study.sealed_mapping("Z")):
        with pytest.raises(StoreError) as info:
            bad()
        visible.append(str(info.value))
    text = "\n".join(visible)
    assert "joint" not in text and "task" not in text
