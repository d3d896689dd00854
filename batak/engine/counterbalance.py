"""Counterbalanced, blinded allocation: Williams squares and the code-to-mapping key.

Generated once, before the study, from a recorded seed; never edited. Mapping codes
are study-wide letters (the same code means the same mapping for every subject), and
the allocation is written in codes only, so it can be printed without unblinding.
"""

from __future__ import annotations

import string
from collections.abc import Sequence

import numpy as np


def williams_rows(k: int) -> list[tuple[int, ...]]:
    """A balanced Latin square for k conditions (its mirror appended when k is odd).

    Even k: every condition follows every other exactly once across the rows; odd k
    needs the square and its mirror image for the same first-order balance.
    """
    if k < 1:
        raise ValueError("a Latin square needs at least one condition")
    first = [0]
    lo, hi = 1, k - 1
    for i in range(1, k):
        if i % 2:
            first.append(lo)
            lo += 1
        else:
            first.append(hi)
            hi -= 1
    rows = [tuple((c + r) % k for c in first) for r in range(k)]
    if k % 2:
        rows += [row[::-1] for row in rows]
    return rows


def blinding_key(mappings: Sequence[str], rng: np.random.Generator) -> dict[str, str]:
    """Letters A, B, C... assigned to the mappings in a seeded random order."""
    order = rng.permutation(len(mappings))
    return {string.ascii_uppercase[i]: mappings[j] for i, j in enumerate(order)}


def allocate(mappings: Sequence[str], n_subjects: int, seed: int
             ) -> tuple[dict[str, str], list[tuple[str, ...]]]:
    """The blinding key and one mapping-code order per subject slot.

    Slots run through the Williams rows in blocks; each block uses every row once, in
    a seeded random order, so any number of subjects is as balanced as it can be
    (row counts differ by at most one).
    """
    if n_subjects < 1:
        raise ValueError("allocate at least one subject slot")
    rng = np.random.default_rng(seed)
    key = blinding_key(mappings, rng)
    codes = sorted(key)
    rows = williams_rows(len(codes))
    orders: list[tuple[str, ...]] = []
    while len(orders) < n_subjects:
        for r in rng.permutation(len(rows)):
            orders.append(tuple(codes[c] for c in rows[r]))
    return key, orders[:n_subjects]
