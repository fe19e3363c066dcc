"""MCAP records: opcodes, (de)serialisation of the small records, and the bulk kernels.

The small records (header, schema, channel, chunk, indexes, footer...) are few per file and
are packed with :mod:`struct`. Message records are millions, so the two jobs that touch each
of them, indexing a decompressed chunk and packing messages into one, are numba kernels that
walk the bytes once. Reference: the MCAP specification (mcap.dev/spec), format version 0.
"""

from __future__ import annotations

import struct

import numpy as np
from numba import njit

from armtrack.formats.mcap.memcpy import copy_bytes, copy_from_address
from armtrack.kernel_cache import refresh

MAGIC = b"\x89MCAP0\r\n"

OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_CHUNK_INDEX = 0x08
OP_ATTACHMENT = 0x09
OP_ATTACHMENT_INDEX = 0x0A
OP_STATISTICS = 0x0B
OP_METADATA = 0x0C
OP_METADATA_INDEX = 0x0D
OP_SUMMARY_OFFSET = 0x0E
OP_DATA_END = 0x0F

MESSAGE_HEADER_SIZE = 2 + 4 + 8 + 8  # channel, sequence, log_time, publish_time
RECORD_PREFIX_SIZE = 1 + 8  # opcode, length


def record(opcode: int, content: bytes) -> bytes:
    return struct.pack("<BQ", opcode, len(content)) + content


def pack_string(s: str) -> bytes:
    b = s.encode()
    return struct.pack("<I", len(b)) + b


def pack_bytes32(b: bytes) -> bytes:
    return struct.pack("<I", len(b)) + b


def pack_string_map(m: dict[str, str]) -> bytes:
    body = b"".join(pack_string(k) + pack_string(v) for k, v in m.items())
    return pack_bytes32(body)


class Cursor:
    """Reads the fields of one small record's content."""

    def __init__(self, data: bytes | memoryview, offset: int = 0):
        self.data = data
        self.off = offset

    def _take(self, fmt: str):
        size = struct.calcsize(fmt)
        if self.off + size > len(self.data):
            raise ValueError("record content ends early")
        (value,) = struct.unpack_from(fmt, self.data, self.off)
        self.off += size
        return value

    def u8(self) -> int:
        return self._take("<B")

    def u16(self) -> int:
        return self._take("<H")

    def u32(self) -> int:
        return self._take("<I")

    def u64(self) -> int:
        return self._take("<Q")

    def raw(self, n: int) -> bytes:
        if self.off + n > len(self.data):
            raise ValueError("record content ends early")
        out = bytes(self.data[self.off : self.off + n])
        self.off += n
        return out

    def string(self) -> str:
        return self.raw(self.u32()).decode("utf-8", "replace")

    def bytes32(self) -> bytes:
        return self.raw(self.u32())

    def bytes64(self) -> bytes:
        return self.raw(self.u64())

    def string_map(self) -> dict[str, str]:
        end = self.u32() + self.off
        out = {}
        while self.off < end:
            k = self.string()
            out[k] = self.string()
        return out

    def u16_u64_map(self) -> dict[int, int]:
        end = self.u32() + self.off
        out = {}
        while self.off < end:
            k = self.u16()
            out[k] = self.u64()
        return out


# --- kernels -----------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _u64(buf, i):
    v = np.uint64(0)
    for k in range(8):
        v |= np.uint64(buf[i + k]) << np.uint64(8 * k)
    return v


@njit(cache=True)
def index_records(buf):
    """Walk the records of a decompressed chunk (or any record run) in one pass.

    Returns (opcode u1, content offset i8, content length i8) per record, and the number of
    bytes that formed complete records (less than ``len(buf)`` when the run is cut short).
    """
    n = buf.size
    count = 0
    i = 0
    while i + 9 <= n:
        length = np.int64(_u64(buf, i + 1))
        if length < 0 or i + 9 + length > n:
            break
        count += 1
        i += 9 + length
    ops = np.empty(count, np.uint8)
    offs = np.empty(count, np.int64)
    lens = np.empty(count, np.int64)
    i = 0
    for k in range(count):
        ops[k] = buf[i]
        offs[k] = i + 9
        lens[k] = np.int64(_u64(buf, i + 1))
        i += 9 + lens[k]
    return ops, offs, lens, i


@njit(cache=True, nogil=True)
def index_messages(buf):
    """One pass over a run of records that are (almost) all messages.

    Returns, per message record: content offset, content length, channel id and log time;
    and the index of the first record that is not a message (-1 if none) or that is cut
    short (then ``-2``). The caller handles non-message records with :func:`index_records`.
    """
    n = buf.size
    cap = n // 31 + 1
    offs = np.empty(cap, np.int64)
    lens = np.empty(cap, np.int64)
    chan = np.empty(cap, np.uint16)
    log_time = np.empty(cap, np.int64)
    i = 0
    k = 0
    stop = -1
    while i + 9 <= n:
        length = np.int64(_u64(buf, i + 1))
        if length < 0 or i + 9 + length > n:
            stop = -2
            break
        if buf[i] != 5 or length < 22:
            stop = i
            break
        o = i + 9
        offs[k] = o
        lens[k] = length
        chan[k] = np.uint16(buf[o]) | (np.uint16(buf[o + 1]) << np.uint16(8))
        log_time[k] = np.int64(_u64(buf, o + 6))
        k += 1
        i = o + length
    if stop == -1 and i != n:
        stop = -2
    return offs[:k], lens[:k], chan[:k], log_time[:k], stop


@njit(cache=True)
def message_fields(buf, offs):
    """Channel id, sequence, log and publish time of the message records at ``offs``."""
    n = offs.size
    chan = np.empty(n, np.uint16)
    seq = np.empty(n, np.uint32)
    log_time = np.empty(n, np.int64)
    pub_time = np.empty(n, np.int64)
    for k in range(n):
        o = offs[k]
        chan[k] = np.uint16(buf[o]) | (np.uint16(buf[o + 1]) << np.uint16(8))
        s = np.uint32(0)
        for b in range(4):
            s |= np.uint32(buf[o + 2 + b]) << np.uint32(8 * b)
        seq[k] = s
        log_time[k] = np.int64(_u64(buf, o + 6))
        pub_time[k] = np.int64(_u64(buf, o + 14))
    return chan, seq, log_time, pub_time


@njit(cache=True)
def gather_rows(buf, starts, width, out):
    """Copy ``width`` bytes from each of ``starts`` into the rows of ``out``."""
    for k in range(starts.size):
        copy_bytes(out, k * out.strides[0], buf, starts[k], width)


@njit(cache=True)
def gather_ranges(buf, starts, lengths, out, out_starts):
    """Copy variable-length byte ranges into one flat buffer at ``out_starts``."""
    for k in range(starts.size):
        copy_bytes(out, out_starts[k], buf, starts[k], lengths[k])


@njit(cache=True, inline="always")
def _put_le(out, p, value, nbytes):
    v = np.uint64(value)
    for b in range(nbytes):
        out[p + b] = np.uint8((v >> np.uint64(8 * b)) & np.uint64(0xFF))


@njit(cache=True, nogil=True)
def pack_records(
    src, row, length, chan, seq, log_time, pub_time,  # per message, in file order
    kind, templates, tmpl_off, seg_begin, seg_end, raw_index,  # per source
    seg_src, seg_col, seg_dst, seg_len,  # per segment
    col_addr, col_stride, raw_addr, out,  # per column / raw block: data address, row stride
):
    """Write message records into ``out``, encoding each payload as it goes.

    A message of an encoded source (kind 0) is its layout's template row with the source's
    column bytes copied in by segment (see :meth:`armtrack.formats.mcap.cdr.Layout.segments`); a
    message of a raw source (kind 1) is a copy of raw block ``raw_index`` at offset ``row``.
    Columns and raw blocks are passed as the addresses of their data (the caller keeps them
    alive), so the kernel's signature, and its on-disk cache, do not depend on how many.
    Returns each record's offset in ``out`` (what the message index records point at).
    """
    n = src.size
    rec_offs = np.empty(n, np.int64)
    p = 0
    for k in range(n):
        rec_offs[k] = p
        size = length[k]
        out[p] = 5
        _put_le(out, p + 1, 22 + size, 8)
        _put_le(out, p + 9, chan[k], 2)
        _put_le(out, p + 11, seq[k], 4)
        _put_le(out, p + 15, log_time[k], 8)
        _put_le(out, p + 23, pub_time[k], 8)
        p += 31
        i = src[k]
        if kind[i] == 0:
            copy_bytes(out, p, templates, tmpl_off[i], size)
            r = row[k]
            for j in range(seg_begin[i], seg_end[i]):
                c = seg_col[j]
                copy_from_address(out, p + seg_src[j], col_addr[c] + r * col_stride[c] + seg_dst[j], seg_len[j])
        else:
            copy_from_address(out, p, raw_addr[raw_index[i]] + row[k], size)
        p += size
    return rec_offs


refresh(globals())  # numba keys its cache on this file alone (armtrack.kernel_cache)
