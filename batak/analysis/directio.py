"""A big export written past the page cache (O_DIRECT), where the system allows it.

A samples CSV is most of a gigabyte. Written the ordinary way, the kernel copies it into
page-cache pages it must first find and clear: about as much CPU as formatting the text,
taken from the cores that format it. Written with O_DIRECT, the device reads the text
from our buffer, and the writing thread waits without using a core. O_DIRECT needs
aligned memory, offsets and lengths, so text is gathered in a page-aligned buffer and
written a whole number of blocks at a time; the last, partial block is written padded
with zeros and the file cut back to its length.

The file goes on the ordinary way, from where it stands, where O_DIRECT is refused (no
such flag, a file system without it, an alignment it does not accept: EINVAL) or where
the device takes the text slower than the page cache would (a disk, a network file
system): the bytes are the same either way.
"""

from __future__ import annotations

import errno
import mmap
import os
import time

import numpy as np

BLOCK = 4096  # a multiple of every common logical block size (512, 4096)
BUFFER_BYTES = 8 << 20
MEASURED_BYTES = 64 << 20  # direct writes timed over this much before judging the device
SLOW_BYTES_PER_S = 500e6  # below this, the page cache is the quicker way
_O_DIRECT = getattr(os, "O_DIRECT", 0)
_OPEN = os.O_WRONLY | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_BINARY", 0)


class DirectWriter:
    """A write-only binary file (``write``, ``close``, a context manager) for one big
    sequential file, truncating ``path``. ``direct`` says whether it is still writing
    past the page cache."""

    def __init__(self, path: str | os.PathLike, buffer_bytes: int = BUFFER_BYTES,
                 block: int = BLOCK) -> None:
        self.path = os.fspath(path)
        self.block = block
        self.direct = False
        self._fill = 0
        self._written = 0  # bytes on the file
        self._timed = [0, 0.0]  # bytes written directly, and the seconds they took
        self._fd = -1
        flags = _OPEN | os.O_CREAT | os.O_TRUNC
        if _O_DIRECT:
            try:
                self._fd = os.open(self.path, flags | _O_DIRECT, 0o666)
                self.direct = True
            except OSError as exc:
                if exc.errno != errno.EINVAL:
                    raise
        if self._fd < 0:
            self._fd = os.open(self.path, flags, 0o666)
        self._size = max(buffer_bytes // block, 1) * block if self.direct else 0
        self._buf = mmap.mmap(-1, self._size) if self.direct else None  # page-aligned
        self._view = memoryview(self._buf) if self.direct else memoryview(b"")
        self._bytes = np.frombuffer(self._buf, np.uint8) if self.direct else None

    def write(self, data) -> int:
        if self._fd < 0:
            raise ValueError("I/O operation on closed file")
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
            direct = self.direct
            t = time.perf_counter()
            try:
                k = os.write(self._fd, view[done:])
            except OSError as exc:
                if exc.errno != errno.EINVAL or not direct:
                    raise
                self._go_ordinary()
                continue
            done += k
            self._written += k
            if direct:
                self._timed[0] += k
                self._timed[1] += time.perf_counter() - t
                if k % self.block or self._slow():  # off the alignment, or a slow device
                    self._go_ordinary()

    def _slow(self) -> bool:
        n, seconds = self._timed
        return n >= MEASURED_BYTES and n < SLOW_BYTES_PER_S * seconds

    def _go_ordinary(self) -> None:
        """Go on without O_DIRECT from the bytes already on the file: the flag dropped on
        the open file where the system lets it, else a new descriptor put in its place
        (the old number stays ours throughout)."""
        self.direct = False
        os.ftruncate(self._fd, self._written)
        try:
            import fcntl

            fcntl.fcntl(self._fd, fcntl.F_SETFL,
                        fcntl.fcntl(self._fd, fcntl.F_GETFL) & ~_O_DIRECT)
        except (ImportError, OSError):
            fd = os.open(self.path, _OPEN)
            try:
                os.dup2(fd, self._fd)
            finally:
                os.close(fd)
        os.lseek(self._fd, self._written, os.SEEK_SET)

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
        fd, self._fd = self._fd, -1
        self._bytes = None  # before the buffer it views is closed
        try:
            self._view.release()
            if self._buf is not None:
                self._buf.close()
        except BufferError:  # a slice still held (by the frames of an interrupted write,
            pass  # in the traceback being raised): the buffer goes when they do
        finally:
            os.close(fd)

    def __enter__(self) -> DirectWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        elif self._fd >= 0:  # the file is being given up: no tail to write, no new error
            self._release()


__all__ = ["BLOCK", "DirectWriter"]
