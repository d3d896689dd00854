"""numba for batak's compiled loops: one decorator, and a cache that cannot go stale.

numba caches a compiled function next to its source and checks only that file's time
stamp, so a change to a function or constant it uses from another module (the kinematics
in ``teleop/arm.py``, the limiter's constants in ``teleop/safety.py``) would leave a stale
compiled copy; and an install without a writable ``__pycache__`` cannot import a
``cache=True`` function at all. So batak's compiled functions are cached in a directory
named after a hash of every source they are compiled from (and numba's version), under
the user's cache directory, else the temporary one, else not at all. ``NUMBA_CACHE_DIR``,
if set, is left to numba.
"""

from __future__ import annotations

import getpass
import hashlib
import os
import tempfile
from pathlib import Path

import numba

_PACKAGE = Path(__file__).resolve().parent
SOURCES = ("teleop/arm.py", "teleop/control.py", "teleop/filters.py", "teleop/robot_sim.py",
           "teleop/safety.py", "teleop/transmission.py", "board/proximity.py", "sim/kernels.py")
"""Every module with compiled functions, or whose names they compile in."""


def source_tag(sources: tuple[str, ...] = SOURCES) -> str:
    # where batak is installed, too: numba keys its cache files by the source's path, so
    # another install's files would be of no use here and would hide a cold cache
    h = hashlib.sha256(f"{numba.__version__} {_PACKAGE}".encode())
    for rel in sources:
        h.update((_PACKAGE / rel).read_bytes())
    return h.hexdigest()[:16]


def _writable(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f".probe-{os.getpid()}"
        probe.touch()
        probe.unlink()
        return True
    except OSError:
        return False


def _user_tag() -> str:
    """Who owns the temporary cache: the uid where there is one (POSIX), else the login
    name (Windows has no ``os.getuid``)."""
    if hasattr(os, "getuid"):
        return str(os.getuid())
    return getpass.getuser()


def cache_dir() -> str | None:
    """Where batak's compiled functions are cached ('' for nowhere; None: numba's own
    ``NUMBA_CACHE_DIR``)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return None
    tag = f"numba-{source_tag()}"
    # the temporary fallback must not be a folder named "batak": a script run from the
    # temp dir would import it instead of the package
    places = [Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "batak",
              Path(tempfile.gettempdir()) / f"batak-cache-{_user_tag()}"]
    for place in places:
        path = place / tag
        if _writable(path):
            return str(path)
    return ""


_CACHE_DIR = cache_dir()


def cache_is_cold(module: str = "sim/kernels.py") -> bool:
    """Whether ``module``'s compiled functions are not in the cache yet (a new install or
    changed sources): a first run then spends some seconds compiling them, with nothing
    else to show, so a command can say so. Unknown (``NUMBA_CACHE_DIR``) counts as warm;
    no cache at all as cold."""
    if _CACHE_DIR is None:
        return False
    if _CACHE_DIR == "":
        return True
    return not any(Path(_CACHE_DIR).rglob(f"{Path(module).stem}.*.nbi"))


def jit(fn=None, *, inline: bool = False):
    """``numba.njit(nogil=True)``, cached in ``cache_dir()`` (IEEE arithmetic in source
    order: no fast-math, so the compiled code gives the Python code's results).

    ``@jit(inline=True)``: a small helper compiled into each caller (numba's
    ``inline="always"``), not called across a function boundary in a hot loop.
    """
    if fn is None:
        return lambda f: jit(f, inline=inline)
    options = {"nogil": True, "inline": "always" if inline else "never"}
    if _CACHE_DIR == "":
        return numba.njit(**options)(fn)
    old = numba.config.CACHE_DIR
    try:
        if _CACHE_DIR is not None:
            numba.config.CACHE_DIR = _CACHE_DIR  # read once, when the cache is set up
        return numba.njit(cache=True, **options)(fn)
    except RuntimeError:  # numba found no place to cache after all
        return numba.njit(**options)(fn)
    finally:
        numba.config.CACHE_DIR = old


__all__ = ["SOURCES", "cache_dir", "cache_is_cold", "jit", "source_tag"]
