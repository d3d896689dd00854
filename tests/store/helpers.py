"""Helpers shared by the store tests: a small study and a robot session with one test."""

from __future__ import annotations

from batak.store import Store

KEY = {"A": "joint", "B": "task"}


def make_study(store: Store, subjects: int = 2, slots: int = 6) -> None:
    """A study with the paper's two codes, an allocation and some subjects."""
    store.create_study("test study", "[study]\nname = 'test'\n", seed=20210101)
    store.create_blinding_key(KEY)
    store.write_allocation([["A", "B"] if i % 2 == 0 else ["B", "A"] for i in range(slots)],
                           seed=20210101)
    for i in range(1, subjects + 1):
        store.add_subject(f"S{i:02d}", 0.60, 0.29, 0.33)


def make_test(store: Store, subject: str = "S01", name: str = "RxnS") -> tuple[str, str]:
    """A robot session with one part and one test; returns (session_id, test_id)."""
    session_id = store.start_session(subject, "robot", "op", "rig: test\n", "fw-1", "board-1", 7)
    part_id = store.add_part(session_id, 1, "A")
    return session_id, store.add_test(part_id, name, 1)
