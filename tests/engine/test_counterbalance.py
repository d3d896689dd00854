"""Williams squares, balanced allocation, reproducible blinding keys."""

from collections import Counter
from itertools import pairwise

import pytest

from batak.engine.counterbalance import allocate, williams_rows


@pytest.mark.parametrize("k", [2, 3, 4, 5, 6])
def test_williams_square_is_first_order_balanced(k):
    rows = williams_rows(k)
    assert len(rows) == (k if k % 2 == 0 else 2 * k)
    for row in rows:
        assert sorted(row) == list(range(k))
    follows = Counter(pair for row in rows for pair in pairwise(row))
    expected = 1 if k % 2 == 0 else 2
    assert all(follows[(a, b)] == expected for a in range(k) for b in range(k) if a != b)
    for pos in range(k):  # each condition once per position (per square)
        assert Counter(row[pos] for row in rows) == {c: len(rows) // k for c in range(k)}


def test_paper_design_three_and_three():
    key, orders = allocate(["joint", "task"], 6, seed=1)
    assert sorted(key) == ["A", "B"] and sorted(key.values()) == ["joint", "task"]
    assert Counter(orders) == {("A", "B"): 3, ("B", "A"): 3}


@pytest.mark.parametrize("n", [5, 7])
def test_odd_subject_counts_as_balanced_as_possible(n):
    _, orders = allocate(["joint", "task"], n, seed=2)
    counts = Counter(orders)
    assert max(counts.values()) - min(counts.values()) <= 1
    _, orders3 = allocate(["joint", "task", "task3d"], n, seed=2)
    counts3 = Counter(orders3)
    assert max(counts3.values()) - min(counts3.values()) <= 1 and len(counts3) == min(n, 6)


def test_allocation_is_reproducible_from_the_seed():
    assert (allocate(["joint", "task", "task3d"], 6, 42)
            == allocate(["joint", "task", "task3d"], 6, 42))
    keys = {tuple(sorted(allocate(["joint", "task", "task3d"], 6, s)[0].items()))
            for s in range(20)}
    assert len(keys) > 1  # the key really depends on the seed
