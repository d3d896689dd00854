"""A big export written past the page cache (O_DIRECT), where the system allows it.

A samples CSV is most of a gigabyte. Written the ordinary way, the kernel copies it into
page-cache pages it must first find and clear: about as much CPU as formatting the text,
taken from the cores that format it. Written with O_DIRECT, the device reads the text
from our buffer, and the writing thread waits without using a core. O_DIRECT needs
aligned memory, offsets and lengths, so text is gathered in a page-aligned buffer and
written a whole number of blocks at a time; the last, partial block is written padded
with zeros and the file cut back to its length.

Where O_DIRECT is refused (no such flag, a file system without it, an alignment it does
not accept: EINVAL), the file goes on the ordinary way from where it stands: the bytes
are the same either way.
"""

from __future__ import annotations

import errno
import mmap
import os

import numpy as np

BLOCK = 4096  # a multiple of every common logical block size (512, 4096)
BUFFER_BYTES = 8 << 20


class DirectWriter:
    """A write-only binary file (``write``, ``close``, a context manager) for one big
    sequential file, truncating ``path``. ``direct`` says whether it is still writing
    past the page cache."""

    def __init__(self, path: str | os.PathLike, buffer_bytes: int = BUFFER_BYTES,
                 block: int = BLOCK) -> None:
        self.path = os.fspath(path)
        self.block = block
        self._size = max(buffer_bytes // block, 1) * block
        self._buf = mmap.mmap(-1, self._size)  # page-aligned
        self._view = memoryview(self._buf)
        self._bytes = np.frombuffer(self._buf, np.uint8)
        self._fill = 0
        self._written = 0  # bytes on the file
        flag = getattr(os, "O_DIRECT", 0)
        base = os.O_WRONLY | os.O_CREAT | os.O_TRUNC | getattr(os, "O_CLOEXEC", 0)
        self.direct = bool(flag)
        self._fd = -1
        if flag:
            try:
                self._fd = os.open(self.path, base | flag, 0o666)
            except OSError as exc:
                if exc.errno != errno.EINVAL:
                    raise
                self.direct = False
        if self._fd < 0:
            self._fd = os.open(self.path, base, 0o666)

    def write(self, data) -> int:
        view = memoryview(data).cast("B")
        n = len(view)
        if not self.direct:
            self._drain()
            self._write_all(view)
            return n
        done = 0
        while done < n:
            take = min(n - done, self._size - self._fill)
            # numpy copies a big block without the GIL (a memoryview copy holds it)
            self._bytes[self._fill:self._fill + take] = np.frombuffer(view, np.uint8, take, done)
            self._fill += take
            done += take
            if self._fill == self._size:
                self._flush_blocks()
        return n

    def _flush_blocks(self) -> None:
        """Write the buffer's whole blocks, keeping a partial one's bytes at its start."""
        whole = self._fill - self._fill % self.block
        if whole:
            self._write_all(self._view[:whole])
            rest = self._fill - whole
            self._view[:rest] = self._view[whole:self._fill]
            self._fill = rest

    def _drain(self) -> None:
        """Write what the buffer holds (after a fall back to ordinary writes)."""
        if self._fill:
            self._write_all(self._view[:self._fill])
            self._fill = 0

    def _write_all(self, view: memoryview) -> None:
        done = 0
        while done < len(view):
            try:
                k = os.write(self._fd, view[done:])
            except OSError as exc:
                if exc.errno != errno.EINVAL or not self.direct:
                    raise
                self._go_ordinary()
                continue
            done += k
            self._written += k
            if self.direct and k % self.block:  # a short write off the alignment
                self._go_ordinary()

    def _go_ordinary(self) -> None:
        """Go on without O_DIRECT from the bytes already on the file."""
        os.close(self._fd)
        self._fd = os.open(self.path, os.O_WRONLY | getattr(os, "O_CLOEXEC", 0))
        os.ftruncate(self._fd, self._written)
        os.lseek(self._fd, self._written, os.SEEK_SET)
        self.direct = False

    def close(self) -> None:
        """Write what is buffered and close (once; later calls do nothing)."""
        if self._fd < 0:
            return
        try:
            if self.direct:
                self._flush_blocks()
            if self._fill and self.direct:  # the tail: padded, then cut back
                length = self._written + self._fill
                padded = -(-self._fill // self.block) * self.block
                self._view[self._fill:padded] = bytes(padded - self._fill)
                self._write_all(self._view[:padded])
                os.ftruncate(self._fd, length)
                self._written = length
                self._fill = 0
            self._drain()
        finally:
            self._release()

    def _release(self) -> None:
        os.close(self._fd)
        self._fd = -1
        del self._bytes  # before the buffer it views is closed
        self._view.release()
        self._buf.close()

    def __enter__(self) -> DirectWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        elif self._fd >= 0:  # the file is being given up: no tail to write, no new error
            self._release()


__all__ = ["BLOCK", "DirectWriter"]
