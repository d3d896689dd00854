"""The direct writer gives the file the bytes written, whatever their sizes, with or
without O_DIRECT."""

import errno
import os

import numpy as np
import pytest

from batak.analysis.directio import DirectWriter


def pieces(sizes, seed=0):
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, size, dtype=np.uint8) for size in sizes]


SIZES = [
    (),
    (0,),
    (1,),
    (4096,),
    (4096 * 4,),  # exactly the buffer
    (4096 * 4, 1),
    (5, 20_000, 8191, 3, 70_000, 1),
    (100_003,),
]


@pytest.mark.parametrize("sizes", SIZES)
def test_the_file_holds_what_was_written(tmp_path, sizes):
    data = pieces(sizes)
    path = tmp_path / "out.bin"
    with DirectWriter(path, buffer_bytes=4096 * 4) as fh:
        for piece in data:
            assert fh.write(memoryview(piece)) == len(piece)
    assert path.read_bytes() == b"".join(p.tobytes() for p in data)


def test_bytes_and_buffers_of_any_kind(tmp_path):
    path = tmp_path / "out.bin"
    with DirectWriter(path) as fh:
        fh.write(b"header\n")
        fh.write(bytearray(b"x" * 10_000))
        fh.write(np.arange(1000, dtype=np.int32))  # cast to bytes
    ints = np.arange(1000, dtype=np.int32).tobytes()
    assert path.read_bytes() == b"header\n" + b"x" * 10_000 + ints


@pytest.mark.parametrize("sizes", [(1000, 7, 5000), (1,), (250,)])
def test_a_refused_alignment_goes_on_the_ordinary_way(tmp_path, sizes):
    """Blocks of 100 bytes are no device's: O_DIRECT writes of them fail (EINVAL) and the
    writer goes on without it from where the file stands."""
    data = pieces(sizes, seed=1)
    path = tmp_path / "out.bin"
    with DirectWriter(path, buffer_bytes=1000, block=100) as fh:
        for piece in data:
            fh.write(piece)
    assert path.read_bytes() == b"".join(p.tobytes() for p in data)


def test_it_truncates_an_existing_file(tmp_path):
    path = tmp_path / "out.bin"
    path.write_bytes(b"old" * 10_000)
    with DirectWriter(path) as fh:
        fh.write(b"new")
    assert path.read_bytes() == b"new"


def test_close_twice_and_a_missing_directory(tmp_path):
    fh = DirectWriter(tmp_path / "a.bin")
    fh.write(b"abc")
    fh.close()
    fh.close()
    assert (tmp_path / "a.bin").read_bytes() == b"abc"
    with pytest.raises(ValueError, match="closed"):
        fh.write(b"more")
    with pytest.raises(FileNotFoundError):
        DirectWriter(tmp_path / "no" / "such" / "dir.bin")


@pytest.mark.skipif(not hasattr(os, "O_DIRECT"), reason="no O_DIRECT on this system")
def test_past_the_page_cache_where_the_file_system_allows(tmp_path):
    path = tmp_path / "out.bin"
    with DirectWriter(path, buffer_bytes=8192) as fh:
        fh.write(b"y" * 20_000)
        still_direct = fh.direct
    assert path.read_bytes() == b"y" * 20_000
    if not still_direct:
        pytest.skip("this file system refuses O_DIRECT")


def test_an_error_inside_leaves_the_buffer_unwritten(tmp_path):
    """Leaving on an error closes the file without writing the buffered tail (the export
    around it deletes the file), and the error is the one raised inside."""
    path = tmp_path / "out.bin"
    with pytest.raises(KeyError), DirectWriter(path) as fh:
        fh.write(b"z" * 100)
        raise KeyError("inside")
    assert path.read_bytes() == b""


def test_an_interrupt_while_a_slice_of_the_buffer_is_held_is_the_interrupt(tmp_path):
    """Ctrl-C during a write leaves that write's frames, and the slice of the buffer they
    hold, in the traceback: the buffer cannot be closed yet, and the error raised is the
    interrupt, not a BufferError from the cleanup."""
    path = tmp_path / "out.bin"
    with pytest.raises(KeyboardInterrupt), DirectWriter(path, buffer_bytes=8192) as fh:
        fh.write(b"z" * 100)
        if not fh.direct:
            pytest.skip("this file system refuses O_DIRECT: no buffer to hold")
        held = fh._view[:4096]  # as the interrupted os.write's frame holds its slice
        raise KeyboardInterrupt
    assert len(held) == 4096 and fh._fd == -1  # the file closed all the same


def test_a_device_slower_than_the_page_cache_is_left_to_it(tmp_path, monkeypatch):
    """Judged after the first direct writes: any real device is slower than this."""
    import batak.analysis.directio as D

    monkeypatch.setattr(D, "MEASURED_BYTES", 4096)
    monkeypatch.setattr(D, "SLOW_BYTES_PER_S", 1e30)
    data = pieces((50_000, 3, 70_000), seed=3)
    path = tmp_path / "out.bin"
    with DirectWriter(path, buffer_bytes=8192) as fh:
        for piece in data:
            fh.write(piece)
        assert not fh.direct
    assert path.read_bytes() == b"".join(p.tobytes() for p in data)


def test_without_fcntl_a_new_descriptor_takes_the_old_ones_place(tmp_path, monkeypatch):
    import fcntl

    def refuse(*args):
        raise OSError(errno.EINVAL, "no")

    monkeypatch.setattr(fcntl, "fcntl", refuse)
    data = pieces((1000, 7, 5000), seed=4)
    path = tmp_path / "out.bin"
    with DirectWriter(path, buffer_bytes=1000, block=100) as fh:
        fd = fh._fd
        for piece in data:
            fh.write(piece)
        assert fh._fd == fd  # the same number, now without O_DIRECT
    assert path.read_bytes() == b"".join(p.tobytes() for p in data)
