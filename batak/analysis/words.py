"""Unaligned 8-byte loads and stores into byte arrays, for compiled text writers.

numba indexes a uint8 array a byte at a time; text a word at a time (eight digits made
in a register, a short cell copied in two moves) needs a load and a store at any byte
offset. These lower to a single unaligned ``load``/``store`` of an i64 (little-endian on
every platform numba targets: x86-64, AArch64, ppc64le). No bounds check: the caller
keeps 16 bytes of slack past anything it writes or reads.
"""

from __future__ import annotations

import sys

from llvmlite import ir
from numba import types
from numba.extending import intrinsic

if sys.byteorder != "little":  # the word layouts built on these assume it
    raise ImportError("batak's compiled text writers need a little-endian machine")


def _bytes_array(array, writable: bool) -> bool:
    """A 1-D C-contiguous uint8 array (and writable, for a store): gep counts elements."""
    return (isinstance(array, types.Array) and array.dtype == types.uint8
            and array.ndim == 1 and array.layout == "C" and (array.mutable or not writable))


def _word_pointer(context, builder, array_type, array, pos):
    data = context.make_array(array_type)(context, builder, array).data
    return builder.bitcast(builder.gep(data, [pos]), ir.IntType(64).as_pointer())


@intrinsic
def load8(typingctx, array, pos):
    """The 8 bytes at ``array[pos:pos + 8]`` as a little-endian uint64."""
    if not _bytes_array(array, writable=False):
        return None

    def codegen(context, builder, signature, args):
        return builder.load(_word_pointer(context, builder, signature.args[0], *args), align=1)
    return types.uint64(array, pos), codegen


@intrinsic
def store8(typingctx, array, pos, word):
    """``array[pos:pos + 8]`` = the uint64 ``word``'s bytes, least significant first."""
    if not _bytes_array(array, writable=True):
        return None

    def codegen(context, builder, signature, args):
        array_, pos_, word_ = args
        word_ = context.cast(builder, word_, signature.args[2], types.uint64)
        builder.store(word_, _word_pointer(context, builder, signature.args[0], array_, pos_),
                      align=1)
        return context.get_dummy_value()
    return types.void(array, pos, word), codegen


__all__ = ["load8", "store8"]
