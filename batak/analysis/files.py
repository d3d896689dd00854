"""File modes and target checks for what the exports write: ordinary files and folders.

Every export path comes from outside, so it is checked before anything is written: not the
study database, not something else that happens to be there (a device, a folder of the
user's), under a folder that can be written. A folder export (BIDS, report) is built in a
temporary sibling and swapped into place, so a failure or Ctrl-C leaves the old one.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from batak.errors import ExportError
from batak.store import db as _db


def umask() -> int:
    """The process's umask (read by setting and restoring it: there is no getter)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


DB_COMPANIONS = ("", "-wal", "-shm", "-journal", "-lock")


def database_files(store) -> list[Path]:
    """The store's SQLite file and its companions, resolved (none for other backends)."""
    url = getattr(store, "url", None)
    path = _db.sqlite_file(url) if url is not None else None
    if path is None:
        return []
    path = path.resolve()
    return [path.with_name(path.name + s) for s in DB_COMPANIONS]


def check_target(out: Path, store=None, folder: bool = False,
                 ours: Callable[[Path], bool] | None = None, what: str = "export") -> Path:
    """Refuse an output path that cannot or must not be written; returns it as given.

    A file export may replace a regular file that ``ours`` recognises as an earlier export
    of the same kind (any regular file when ``ours`` is None: ``--force``); a folder
    export only a folder ``ours`` recognises, or an empty one (it is deleted on
    replacement)."""
    text = os.fspath(out)
    if not text.strip() or Path(text).name in ("", ".", ".."):
        raise ExportError(f"{what} output path {text!r} does not name a "
                          f"{'folder' if folder else 'file'}")
    out = Path(text)
    real = out.resolve()
    dbs = database_files(store) if store is not None else []
    if real in dbs:
        raise ExportError(f"{what} output {out} is the study database (or one of its files)")
    if folder and any(real in d.parents for d in dbs[:1]):
        raise ExportError(f"{what} output {out} holds the study database")
    if out.exists() or out.is_symlink():
        if folder:
            if not out.is_dir():
                raise ExportError(f"{what} output {out} exists and is not a folder")
            if any(out.iterdir()) and (ours is None or not ours(out)):
                raise ExportError(f"{what} output {out} exists and is not an earlier "
                                  f"{what}; choose another --out or remove it")
        elif not out.is_file():
            raise ExportError(f"{what} output {out} exists and is not a regular file")
        elif ours is not None and not ours(out):
            raise ExportError(f"{what} output {out} exists and is not an earlier batak "
                              f"{what}; choose another --out, or --force to replace it")
    parent = real.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise ExportError(f"{what} output {out}: {parent} is not a folder")
    return out


def missing_folder(out: Path) -> Path | None:
    """The outermost folder above ``out`` that does not exist yet (an export creates it)."""
    missing = None
    for parent in Path(out).absolute().parents:
        if parent.exists():
            break
        missing = parent
    return missing


def make_parent(out: Path) -> None:
    """``out``'s folder, created if needed; an ExportError naming it if that fails."""
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ExportError(f"cannot create folder {out.parent}: {exc.strerror or exc}") from exc


@contextmanager
def atomic_folder(out: Path, store=None, ours: Callable[[Path], bool] | None = None,
                  what: str = "export") -> Iterator[Path]:
    """A fresh folder beside ``out`` to build a folder export in (checked as by
    ``check_target``), swapped onto ``out`` when the block ends; removed on an error or
    Ctrl-C, leaving ``out`` as it was."""
    out = check_target(out, store, folder=True, ours=ours, what=what)
    tmp = _temp_dir_for(out)
    try:
        yield tmp
        _swap_dir(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _temp_dir_for(out: Path) -> Path:
    """A fresh folder next to ``out`` with a normal folder's mode, to build the export in."""
    make_parent(out)
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    except OSError as exc:
        raise ExportError(f"cannot write in {out.parent}: {exc.strerror or exc}") from exc
    tmp.chmod(0o777 & ~umask())  # mkdtemp makes it 0700; the tree is a normal folder
    return tmp


def _swap_dir(tmp: Path, out: Path) -> None:
    """Move the finished ``tmp`` onto ``out`` (an earlier export, already checked, or none)."""
    old = None
    if out.exists():
        old = out.with_name(f".{out.name}.old")
        shutil.rmtree(old, ignore_errors=True)
        out.rename(old)
    tmp.rename(out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


__all__ = ["atomic_folder", "check_target", "database_files", "make_parent",
           "missing_folder", "umask"]
