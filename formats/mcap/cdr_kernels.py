"""numba kernels that move CDR fields between message bytes and column arrays.

A compiled :class:`~armtrack.formats.mcap.cdr.Layout` reduces to *segments*: (wire offset, column,
byte offset in the column's row, byte count). Decoding copies each segment of each message
straight from the decompressed chunk into the columns; encoding starts each message from a
template row (encapsulation, string and sequence constants) and copies the columns in. One
pass over the messages either way, with no intermediate structured array.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from armtrack.formats.mcap.memcpy import copy_bytes
from armtrack.kernel_cache import refresh


@njit(cache=True, nogil=True)
def gather_segments(template, n, seg_src, seg_col, seg_dst, seg_len, ins, out):
    """Fill an (n, itemsize) block: each row is the template with the columns copied in."""
    for k in range(n):
        row = k * out.strides[0]
        copy_bytes(out, row, template, 0, template.size)
        for j in range(seg_src.size):
            src = ins[seg_col[j]]
            copy_bytes(out, row + seg_src[j], src, k * src.strides[0] + seg_dst[j], seg_len[j])


@njit(cache=True, nogil=True)
def match_constants(buf, starts, const_index, const_bytes):
    """For each message at ``starts``, whether its constant bytes equal ``const_bytes``."""
    ok = np.ones(starts.size, np.bool_)
    for k in range(starts.size):
        s = starts[k]
        for j in range(const_index.size):
            if buf[s + const_index[j]] != const_bytes[j]:
                ok[k] = False
                break
    return ok


@njit(cache=True, nogil=True)
def decode_checked(buf, starts, rows_a, rows_b, const_index, const_bytes,
                   seg_src, seg_col, seg_dst, seg_len, seg_to_b, outs):
    """Check each message's constants, and copy its segments into the output columns.

    Message k goes to row ``rows_a[k]`` of its outputs, or ``rows_b[k]`` for segments with
    ``seg_to_b`` set (the scratch block of columns still thought constant). Returns per
    message whether its constants matched; a message that did not is left half-copied, for
    the caller to decode again with the layout it does have.
    """
    n = starts.size
    ok = np.ones(n, np.bool_)
    n_const = const_index.size
    for k in range(n):
        s = starts[k]
        for j in range(n_const):
            if buf[s + const_index[j]] != const_bytes[j]:
                ok[k] = False
                break
        if not ok[k]:
            continue
        ra = rows_a[k]
        rb = rows_b[k]
        for j in range(seg_src.size):
            o = outs[seg_col[j]]
            r = rb if seg_to_b[j] else ra
            copy_bytes(o, r * o.strides[0] + seg_dst[j], buf, s + seg_src[j], seg_len[j])
    return ok


refresh(globals())  # numba keys its cache on this file alone (armtrack.kernel_cache)
