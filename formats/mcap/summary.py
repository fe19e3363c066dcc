"""An MCAP file's summary section: its schemas, channels, statistics and chunk indexes.

A seekable file with a summary tells, before a byte of its data is read, which chunks hold
which channels (each chunk index's message index offsets). :func:`armtrack.formats.mcap.reader.read_mcap`
uses it to decompress only the chunks of the topics it decodes, and to copy the others, byte
ranges of the input, into an output without reading them (:class:`ChunkRange`).
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass, field

from armtrack.formats.mcap import records as R

FOOTER_SIZE = 29  # opcode, length, summary start, summary offset start, crc


@dataclass(frozen=True)
class ChunkRef:
    """One chunk index: where the chunk record and its message indexes are, and what it holds.

    start: offset of the chunk record; length: its length, prefix included; index_length: the
    bytes of message index records after it; index_offsets: channel id -> offset of that
    channel's message index record (absolute); times in ns.
    """

    start: int
    length: int
    index_length: int
    start_time: int
    end_time: int
    index_offsets: dict[int, int]
    compression: str
    compressed_size: int
    uncompressed_size: int


@dataclass(frozen=True)
class ChunkRange:
    """A chunk kept by reference: the byte range of the input that holds the chunk record and its
    message indexes, copied verbatim into an output (:meth:`McapWriter.copy_recording`).

    counts: channel id -> messages of that channel in the chunk (from its message indexes).
    """

    path: str
    ref: ChunkRef
    counts: dict[int, int]


@dataclass
class Summary:
    schemas: list[bytes] = field(default_factory=list)  # record contents
    channels: list[bytes] = field(default_factory=list)
    chunks: list[ChunkRef] = field(default_factory=list)
    counts: dict[int, int] | None = None  # statistics: messages per channel id
    message_count: int = 0


def read_summary(f) -> Summary | None:
    """The summary of a seekable file (``None`` without one, or on any doubt). Leaves f at 0."""
    try:
        f.seek(0, os.SEEK_END)
        size = f.tell()
        if size < len(R.MAGIC) * 2 + FOOTER_SIZE:
            return None
        f.seek(size - len(R.MAGIC) - FOOTER_SIZE)
        tail = f.read(FOOTER_SIZE + len(R.MAGIC))
        if tail[-8:] != R.MAGIC or tail[0] != R.OP_FOOTER:
            return None
        summary_start, _, _ = struct.unpack_from("<QQI", tail, 9)
        if not summary_start or summary_start >= size:
            return None
        f.seek(summary_start)
        data = f.read(size - summary_start)
    except OSError:
        return None
    finally:
        try:
            f.seek(0)
        except OSError:
            pass
    try:
        return _parse(data)
    except (ValueError, struct.error, IndexError):
        return None


def _records(data: bytes):
    """(opcode, content) of each whole record of a summary section, in plain Python: the
    summary is a few hundred small records, and a stage that streams reads it before it needs
    numba, so that the hash and the copy of the input start while numba loads."""
    pos, end = 0, len(data)
    while pos + 9 <= end:
        op, n = struct.unpack_from("<BQ", data, pos)
        if pos + 9 + n > end:
            break
        yield op, data[pos + 9:pos + 9 + n]
        pos += 9 + n


def _parse(data: bytes) -> Summary:
    s = Summary()
    for op, content in _records(data):
        if op == R.OP_SCHEMA:
            s.schemas.append(content)
        elif op == R.OP_CHANNEL:
            s.channels.append(content)
        elif op == R.OP_STATISTICS:
            c = R.Cursor(content)
            s.message_count = c.u64()
            c.off = 8 + 2 + 4 * 4 + 16
            s.counts = c.u16_u64_map()
        elif op == R.OP_CHUNK_INDEX:
            c = R.Cursor(content)
            start_time, end_time, start, length = c.u64(), c.u64(), c.u64(), c.u64()
            index_offsets = c.u16_u64_map()
            index_length = c.u64()
            compression = c.string()
            compressed, uncompressed = c.u64(), c.u64()
            s.chunks.append(ChunkRef(start, length, index_length, start_time, end_time, index_offsets, compression,
                                     compressed, uncompressed))
    s.chunks.sort(key=lambda ch: ch.start)
    return s


def chunk_counts(f, ref: ChunkRef) -> dict[int, int]:
    """Messages per channel in a chunk, from its message index records (which follow it)."""
    counts: dict[int, int] = {}
    if not ref.index_length:
        return counts
    f.seek(ref.start + ref.length)
    data = f.read(ref.index_length)
    pos = 0
    while pos + 9 <= len(data):
        op, n = struct.unpack_from("<BQ", data, pos)
        if op == R.OP_MESSAGE_INDEX and n >= 6:
            cid, pairs = struct.unpack_from("<HI", data, pos + 9)
            counts[cid] = counts.get(cid, 0) + pairs // 16
        pos += 9 + n
    return counts
