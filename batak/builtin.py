"""Where the built-in protocols, rig file and simulated subjects are: in the installed package.

They are edited in the checkout's top-level ``protocols/`` and ``subjects/``; the build maps
those folders to the packages ``batak.protocols`` and ``batak.subjects`` (pyproject.toml), so a
wheel carries them and an editable install reads the checkout's own files. Either way they are
found with importlib.resources, from any working directory; a user's own files are given by path.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from batak.errors import ConfigError


def builtin_dir(package: str) -> Path:
    """The folder of ``batak.<package>`` (``protocols`` or ``subjects``) as a file-system path."""
    root = files(f"batak.{package}")
    if not isinstance(root, Path):  # e.g. imported from a zip file
        raise ConfigError(f"batak's built-in {package} are not files on disk ({root}); "
                          "install batak from its wheel with pip")
    return root


PROTOCOLS_DIR = builtin_dir("protocols")
"""The built-in protocols (``wang2021``, ``short``) and the default rig file."""
SUBJECTS_DIR = builtin_dir("subjects")
"""The six simulated subjects S01-S06 (models of simulated people, not participant records)."""

__all__ = ["PROTOCOLS_DIR", "SUBJECTS_DIR", "builtin_dir"]
