"""File modes for what the exports write: ordinary files and folders, by the umask."""

from __future__ import annotations

import os


def umask() -> int:
    """The process's umask (read by setting and restoring it: there is no getter)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


__all__ = ["umask"]
