"""The blinding key's seal: a SHA-256 over the key's rows, written with the key.

``batak db check`` recomputes it to show the key is present and untouched. The rows'
UUIDs are part of the digest, so the seal (readable by anyone) cannot be matched
against guessed code -> mapping assignments without the key table itself.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable


def key_digest(rows: Iterable[tuple[str, str, str, str]]) -> str:
    """Digest of (id, code, mapping, created_at) rows, independent of their order."""
    lines = sorted("\x1f".join(row) for row in rows)
    return hashlib.sha256("\x1e".join(lines).encode("utf-8")).hexdigest()
