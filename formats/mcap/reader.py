"""Reading MCAP files into whole-topic arrays, in one pass.

:func:`read_mcap` walks the file's records once, in order, so it works on stdin as well as on
files: schemas, channels, metadata and attachments are collected on the way, and each chunk
is decompressed, indexed by a kernel, and its messages of the wanted topics are decoded in
bulk (see :mod:`.cdr`) before the next chunk is read. Topics can also be kept as raw
:class:`~armtrack.formats.mcap.blocks.MessageBlock` for copying through to an output file.

On a seekable file the summary is read first, so that each topic's arrays are allocated once
at their final size (peak memory: the decoded arrays plus one chunk).
"""

from __future__ import annotations

import hashlib
import os
import struct
import sys
import zlib
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import BinaryIO, Iterable

import numpy as np

from armtrack.formats.mcap import records as R
from armtrack.formats.io_faults import io_fault
from armtrack.formats.mcap.blocks import MessageBlock
from armtrack.formats.errors import (
    CorruptFileError,
    EmptyFileError,
    MissingTopicError,
    NotMcapError,
    SchemaError,
    TruncatedFileError,
    UnknownSchemaError,
)
from armtrack.formats.mcap.ros2msg import MessageDef, normalize_type_name, parse_schema
from armtrack.formats.mcap.summary import ChunkRange, ChunkRef, chunk_counts, read_summary
from armtrack.formats.mcap.topic_data import TopicData
from armtrack.formats.mcap.topic_decoder import TopicDecoder, decode_messages

STDIO = "-"


@dataclass(frozen=True)
class Schema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True)
class Channel:
    id: int
    topic: str
    message_encoding: str
    schema: Schema | None
    metadata: dict

    @property
    def type_name(self) -> str:
        return self.schema.name if self.schema else ""


@dataclass(frozen=True)
class Attachment:
    name: str
    media_type: str
    data: bytes
    log_time: int = 0
    create_time: int = 0


@dataclass(frozen=True)
class KeptChunk:
    """A chunk as it was in the file, with its messages' index, for copying it verbatim."""

    content: bytes  # the chunk record's content
    channel: np.ndarray  # (m,) uint16, per message record
    log_time: np.ndarray  # (m,) int64
    offset: np.ndarray  # (m,) int64, record offsets in the uncompressed chunk
    start_time: int
    end_time: int


@dataclass
class Recording:
    """What one pass over an MCAP file found."""

    source: str
    profile: str = ""
    library: str = ""
    channels: dict[str, Channel] = field(default_factory=dict)
    message_counts: dict[str, int] = field(default_factory=dict)
    topics: dict[str, TopicData] = field(default_factory=dict)
    raw: dict[str, MessageBlock] = field(default_factory=dict)
    stamps: dict[str, np.ndarray] = field(default_factory=dict)
    log_times: dict[str, np.ndarray] = field(default_factory=dict)
    metadata: list[tuple[str, dict]] = field(default_factory=list)
    attachments: list[Attachment] = field(default_factory=list)
    chunk_count: int = 0
    complete: bool = True  # the footer was reached
    damaged_chunks: int = 0  # skipped by allow_truncated (bad CRC, undecodable)
    stopped_at: int | None = None  # where allow_truncated stopped reading, in bytes
    stop_reason: str = ""
    sha256: str = ""  # of the input bytes, when read with hash_input
    kept_chunks: list | None = None  # KeptChunk per chunk, when read with keep_chunks
    loose_messages: bool = False  # messages outside chunks (a file written without chunking)
    bag: object = None  # formats.bag.BagInfo, when the recording is a ROS 2 bag
    segments: dict = field(default_factory=dict)  # pipeline.segments.SegmentTopics by segment, once mapped
    notes: list[str] = field(default_factory=list)  # what reading it repaired (for /armtrack/log)

    def topic(self, name: str) -> TopicData:
        if name not in self.topics:
            raise MissingTopicError(_missing(name, self.source, self.channels))
        return self.topics[name]

    def attachment(self, name: str) -> Attachment | None:
        """The last attachment of that name (later stages override earlier ones)."""
        found = [a for a in self.attachments if a.name == name]
        return found[-1] if found else None

    def metadata_records(self, name: str) -> list[dict]:
        return [m for n, m in self.metadata if n == name]


def _missing(topic: str, source: str, channels) -> str:
    have = ", ".join(sorted(channels)) or "no topics at all"
    return f"{source} has no topic {topic} (it has: {have})"


# --- the stream ------------------------------------------------------------------------


def _open(source) -> tuple[BinaryIO, str, bool]:
    if isinstance(source, (str, os.PathLike)):
        if str(source) == STDIO:
            return sys.stdin.buffer, "stdin", False
        path = os.fspath(source)
        try:
            return open(path, "rb"), path, True
        except FileNotFoundError:
            raise EmptyFileError(f"{path} does not exist") from None
        except IsADirectoryError:
            raise NotMcapError(f"{path} is a directory, not an MCAP file") from None
        except OSError as e:
            raise io_fault(e, path, writing=False) from None
    name = getattr(source, "name", "stream")
    try:
        seekable = source.seekable()
    except (AttributeError, OSError):
        seekable = False
    return source, str(name), seekable


class _RecordStream:
    def __init__(self, f: BinaryIO, name: str, hasher=None):
        self.f = f
        self.name = name
        self.pos = 0
        self.hasher = hasher

    def read_exact(self, n: int) -> bytes:
        parts = []
        need = n
        while need:
            try:
                b = self.f.read(need)
            except OSError as e:
                raise io_fault(e, self.name, writing=False) from None
            if not b:
                break
            parts.append(b)
            need -= len(b)
        data = b"".join(parts) if len(parts) != 1 else parts[0]
        self.pos += len(data)
        if self.hasher is not None:
            self.hasher.update(data)
        return data

    def skip_to(self, pos: int) -> None:
        """Go on reading at ``pos`` (a seekable file), hashing what lies between."""
        if self.hasher is not None and pos > self.pos:
            self.read_exact(pos - self.pos)
            return
        self.f.seek(pos)
        self.pos = pos

    def next_record(self):
        start = self.pos
        head = self.read_exact(9)
        if not head:
            return None, None, start
        if len(head) < 9:
            raise TruncatedFileError(self._truncated(start))
        opcode, length = struct.unpack("<BQ", head)
        if length > (1 << 40):
            raise CorruptFileError(f"{self.name}: record at byte {start} claims {length} bytes")
        content = self.read_exact(length)
        if len(content) < length:
            raise TruncatedFileError(self._truncated(start))
        return opcode, content, start

    def _truncated(self, start: int) -> str:
        return (
            f"{self.name} is truncated: it ends inside the record at byte {start}. "
            f"Run 'armtrack recover {self.name} -o FIXED.mcap' to keep every complete chunk"
        )


# --- per-topic decoding ---------------------------------------------------------------------


def _defs_for(channel: Channel) -> dict[str, MessageDef]:
    s = channel.schema
    if s is None or s.encoding != "ros2msg" or channel.message_encoding != "cdr":
        enc = f"{s.encoding}/{channel.message_encoding}" if s else f"no schema/{channel.message_encoding}"
        raise UnknownSchemaError(
            f"topic {channel.topic} uses {enc}; armtrack reads ROS 2 topics (ros2msg schemas, "
            f"CDR messages) only"
        )
    try:
        return parse_schema(s.name, s.data.decode("utf-8", "replace"))
    except SchemaError as e:
        raise UnknownSchemaError(f"topic {channel.topic}: cannot parse schema {s.name}: {e}") from None


# --- the pass ------------------------------------------------------------------------------


def read_mcap(
    source,
    topics: Iterable[str] | None = (),
    *,
    raw: Iterable[str] | bool = False,
    stamps: bool = False,
    require: bool = True,
    allow_truncated: bool = False,
    hash_input: bool = False,
    keep_chunks: bool = False,
    types: Iterable[str] = (),
) -> Recording:
    """Read an MCAP file (path, ``-`` for stdin, or binary stream) in one pass.

    topics: topics to decode into :class:`TopicData`; ``None`` decodes every topic; a
        callable decodes the topics for which it returns True.
    raw: topics (or True for all) to keep as encoded blocks, for copying through.
    stamps: collect every topic's log times (and header stamps, for types with a header) in
        ``Recording.log_times`` / ``Recording.stamps`` without decoding the rest (``info``).
    require: raise :class:`MissingTopicError` when a decoded topic is absent.
    allow_truncated: stop quietly at a cut-off end instead of raising (``recover``); the
        result's ``complete`` says whether the footer was reached. Damaged chunks are skipped
        and counted in ``Recording.damaged_chunks``.
    hash_input: compute the SHA-256 of the bytes read (``Recording.sha256``), for provenance.
    keep_chunks: keep every chunk's compressed bytes and message index
        (``Recording.kept_chunks``), so a writer can copy them without re-encoding.
    types: message types (``sensor_msgs/msg/Imu``) whose topics are decoded too, whatever
        their names (a bag's sensors, before they are mapped to segments).
    """
    f, name, seekable = _open(source)
    is_path = isinstance(source, (str, os.PathLike)) and str(source) != STDIO
    # a file's hash is taken on another core while the chunks it needs are read (a stage may
    # read only some of them); a stream's, from the bytes as they pass
    hashing = _hash_in_background(name) if hash_input and is_path and seekable else None
    try:
        rec = _read(f, name, seekable, topics, raw, stamps, require, allow_truncated,
                    hash_input and hashing is None, keep_chunks, {normalize_type_name(t) for t in types},
                    name if is_path else None)
        if hashing is not None:
            rec.sha256 = hashing.result()
        return rec
    finally:
        if is_path:
            f.close()


def _hash_in_background(path: str):
    def digest() -> str:
        h = hashlib.sha256()
        try:
            with open(path, "rb", buffering=0) as g:
                buf = bytearray(1 << 22)
                view = memoryview(buf)
                while n := g.readinto(buf):
                    h.update(view[:n])  # releases the GIL
        except OSError as e:
            raise io_fault(e, path, writing=False) from None
        return h.hexdigest()

    from concurrent.futures import ThreadPoolExecutor

    pool = ThreadPoolExecutor(max_workers=1)
    future = pool.submit(digest)
    pool.shutdown(wait=False)
    return future


#: chunks decompressed ahead of the one being decoded, each on its own thread
DECOMPRESS_AHEAD = 2


def _read(f, name, seekable, topics, raw, stamps, require, allow_truncated, hash_input, keep_chunks, types,
          path=None):
    summary = read_summary(f) if seekable and not allow_truncated else None
    counts = summary.counts if summary is not None else None
    hasher = hashlib.sha256() if hash_input else None
    stream = _RecordStream(f, name, hasher)
    magic = stream.read_exact(len(R.MAGIC))
    if not magic:
        raise EmptyFileError(f"{name} is empty (0 bytes): it holds no MCAP data")
    if magic != R.MAGIC:
        if R.MAGIC.startswith(magic):
            raise TruncatedFileError(f"{name} is truncated inside the MCAP magic ({len(magic)} bytes)")
        raise NotMcapError(f"{name} is not an MCAP file (it does not start with the MCAP magic bytes)")
    rec = Recording(source=name, complete=False)
    if keep_chunks:
        rec.kept_chunks = []
    chunk_index: list = []  # (record offsets, channels, log times) of the chunk being read
    required: set[str] = set()  # topics named explicitly: they must be there
    if topics is None:
        def decode_topic(topic: str) -> bool:
            return True
    elif callable(topics):
        decode_topic = topics
    else:
        required = set(topics)
        decode_topic = required.__contains__
    want_raw = raw if isinstance(raw, bool) else set(raw)
    schemas: dict[int, Schema] = {}
    by_id: dict[int, Channel] = {}
    decoders: dict[int, TopicDecoder] = {}
    raw_parts: dict[int, list[MessageBlock]] = {}
    stamp_parts: dict[int, list] = {}
    stamp_ok: dict[int, bool] = {}

    def on_schema(content: bytes) -> None:
        c = R.Cursor(content)
        sid = c.u16()
        schemas[sid] = Schema(sid, c.string(), c.string(), c.bytes32())

    def on_channel(content: bytes) -> None:
        c = R.Cursor(content)
        cid, sid = c.u16(), c.u16()
        topic, enc, meta = c.string(), c.string(), c.string_map()
        if cid in by_id:
            return
        if sid and sid not in schemas:
            raise CorruptFileError(f"{name}: channel {topic} refers to schema {sid}, which is not defined")
        ch = Channel(cid, topic, enc, schemas.get(sid), meta)
        by_id[cid] = ch
        rec.channels[topic] = ch
        if decode_topic(topic) or (types and ch.schema and normalize_type_name(ch.schema.name) in types):
            decoders[cid] = TopicDecoder(topic, ch.schema.name if ch.schema else "", _defs_for(ch),
                                         (counts or {}).get(cid))
        if want_raw is True or (want_raw and topic in want_raw):
            raw_parts[cid] = []
        if stamps:
            stamp_parts[cid] = []
            stamp_ok[cid] = _starts_with_stamp(ch)

    def on_messages(buf: np.ndarray, offs: np.ndarray, lens: np.ndarray, chan=None, log_time=None) -> None:
        seq = pub_time = None
        if chan is None or raw_parts:
            chan, seq, log_time, pub_time = R.message_fields(buf, offs)
        if keep_chunks:
            chunk_index.append((offs - R.RECORD_PREFIX_SIZE, chan, log_time))
        data_starts = offs + R.MESSAGE_HEADER_SIZE
        data_lens = lens - R.MESSAGE_HEADER_SIZE
        if (data_lens < 0).any():
            raise CorruptFileError(f"{name}: a message record is shorter than its header")
        per_channel = np.bincount(chan)
        present = np.flatnonzero(per_channel)
        for cid in present.tolist():
            if cid not in by_id:
                raise CorruptFileError(f"{name}: a message refers to channel {cid}, which is not defined")
            topic = by_id[cid].topic
            rec.message_counts[topic] = rec.message_counts.get(topic, 0) + int(per_channel[cid])
        decode_messages(buf, offs, lens, chan, log_time, decoders)
        for cid in present.tolist():
            if cid not in raw_parts and cid not in stamp_parts:
                continue
            sel = np.flatnonzero(chan == cid) if len(present) > 1 else slice(None)
            if cid in raw_parts:
                raw_parts[cid].append(_raw_block(buf, data_starts[sel], data_lens[sel],
                                                 log_time[sel], pub_time[sel], seq[sel]))
            if cid in stamp_parts:
                stamp_parts[cid].append((log_time[sel], _stamps(buf, data_starts[sel], data_lens[sel])
                                         if stamp_ok[cid] else None))

    def on_run(buf: np.ndarray, where: str) -> None:
        offs, lens, chan, log_time, stop = R.index_messages(buf)
        if stop == -1:  # the usual chunk: nothing but messages
            on_messages(buf, offs, lens, chan, log_time)
            return
        ops, offs, lens, end = R.index_records(buf)
        if end != len(buf):
            raise CorruptFileError(f"{name}: {where} has a record cut short")
        is_msg = ops == R.OP_MESSAGE
        others = np.flatnonzero(~is_msg)
        if len(others) == 0:
            on_messages(buf, offs, lens)
            return
        # Schemas and channels may sit between messages: handle the runs in order.
        start = 0
        for i in others:
            if i > start:
                on_messages(buf, offs[start:i], lens[start:i])
            o, n = int(offs[i]), int(lens[i])
            content = buf[o : o + n].tobytes()
            if ops[i] == R.OP_SCHEMA:
                on_schema(content)
            elif ops[i] == R.OP_CHANNEL:
                on_channel(content)
            start = i + 1
        if start < len(ops):
            on_messages(buf, offs[start:], lens[start:])

    # With a summary, the schemas and channels are known before the data, and which chunks hold
    # which channels: chunks of no channel this read wants are stepped over (kept by reference
    # for a writer to copy), and the kept chunks are referenced rather than held.
    skip: dict[int, ChunkRef] = {}
    ranges: dict[int, ChunkRef] = {}
    if summary is not None and summary.chunks:
        for content in summary.schemas:
            on_schema(content)
        for content in summary.channels:
            on_channel(content)
        needed = set(decoders) | set(raw_parts) | set(stamp_parts)
        skip = {c.start: c for c in summary.chunks if c.index_offsets and not set(c.index_offsets) & needed}
        if keep_chunks and path is not None and not hash_input:
            ranges = {c.start: c for c in summary.chunks}

    loose: list[bytes] = []

    def flush_loose() -> None:
        if loose:
            on_run(np.frombuffer(b"".join(loose), np.uint8), "the data section")
            loose.clear()

    # Chunks are decompressed on other threads while the one before them is decoded (lz4 and
    # zstd release the GIL); each is handled in the file's order, before any other record.
    pending: deque = deque()  # (a decompression's future, content, start), at most DECOMPRESS_AHEAD
    ahead = ThreadPoolExecutor(max_workers=DECOMPRESS_AHEAD)

    def take_pending() -> None:
        while pending:
            take_one()

    def take_one() -> None:
        future, content, start = pending.popleft()
        chunk_index.clear()
        try:
            try:
                on_run(future.result(), f"the chunk at byte {start}")
            except ValueError as e:  # a record whose fields run past its end
                raise CorruptFileError(f"{name}: record at byte {start} is malformed ({e})") from None
        except CorruptFileError:
            if not allow_truncated:
                raise
            rec.damaged_chunks += 1
            return
        rec.chunk_count += 1
        if keep_chunks:
            rec.kept_chunks.append(_kept_range(f, path, ranges[start]) if start in ranges
                                   else _kept(content, chunk_index))

    try:
        while True:
            ref = skip.get(stream.pos) if skip else None
            if ref is not None:
                take_pending()
                rec.chunk_count += 1
                if keep_chunks:
                    rec.kept_chunks.append(_kept_range(f, path, ref) if ranges else _kept_read(stream, ref))
                stream.skip_to(ref.start + ref.length + ref.index_length)
                continue
            opcode, content, start = stream.next_record()
            if opcode == R.OP_CHUNK:
                if loose:  # the messages before this chunk, after the chunks before them
                    take_pending()
                    flush_loose()
                pending.append((ahead.submit(_decompress_chunk, content, name, start), content, start))
                if len(pending) > DECOMPRESS_AHEAD:
                    take_one()
                continue
            take_pending()
            if opcode is None:
                raise TruncatedFileError(
                    f"{name} ends without a footer (a recording that was not closed). "
                    f"Run 'armtrack recover {name} -o FIXED.mcap' to keep every complete chunk"
                )
            if opcode == R.OP_MESSAGE:
                take_pending()  # the chunks before this message first
                rec.loose_messages = True
                loose.append(struct.pack("<BQ", opcode, len(content)) + content)
                if len(loose) > 4096:
                    flush_loose()
                continue
            flush_loose()
            try:
                if opcode == R.OP_HEADER:
                    c = R.Cursor(content)
                    rec.profile, rec.library = c.string(), c.string()
                elif opcode == R.OP_SCHEMA:
                    on_schema(content)
                elif opcode == R.OP_CHANNEL:
                    on_channel(content)
                elif opcode == R.OP_METADATA:
                    c = R.Cursor(content)
                    rec.metadata.append((c.string(), c.string_map()))
                elif opcode == R.OP_ATTACHMENT:
                    rec.attachments.append(_attachment(content, name, start))
                elif opcode == R.OP_FOOTER:
                    tail = stream.read_exact(len(R.MAGIC))
                    if tail != R.MAGIC:
                        raise TruncatedFileError(
                            f"{name} is truncated after its footer (the closing magic is missing)"
                        )
                    rec.complete = True
                    break
            except ValueError as e:  # a small record whose fields run past its end
                raise CorruptFileError(f"{name}: record at byte {start} is malformed ({e})") from None
    except (TruncatedFileError, CorruptFileError) as e:
        if not allow_truncated:
            raise
        rec.stopped_at = stream.pos
        rec.stop_reason = str(e)
        take_pending()  # the complete chunks read before the damage (a damaged one is counted there)
        try:
            flush_loose()
        except CorruptFileError:
            loose.clear()
    finally:
        pending.clear()
        ahead.shutdown(wait=True)

    if hasher is not None:
        if rec.complete:  # the file may go on after the footer's magic; hash it whole
            for block in iter(lambda: stream.read_exact(1 << 20), b""):
                pass
        rec.sha256 = hasher.hexdigest()
    for cid, ch in by_id.items():
        if skip and summary.counts is not None and cid not in decoders and cid not in raw_parts \
                and cid not in stamp_parts:
            rec.message_counts[ch.topic] = summary.counts.get(cid, 0)  # some of its chunks were not read
        rec.message_counts.setdefault(ch.topic, 0)
    if require:
        for topic in sorted(required):
            if topic not in rec.channels:
                raise MissingTopicError(_missing(topic, name, rec.channels))
    for cid, d in decoders.items():
        rec.topics[by_id[cid].topic] = d.finish()
    for cid, parts in raw_parts.items():
        rec.raw[by_id[cid].topic] = MessageBlock.concatenate(parts)
    for cid, parts in stamp_parts.items():
        topic = by_id[cid].topic
        lt = [p[0] for p in parts]
        rec.log_times[topic] = np.concatenate(lt) if lt else np.zeros(0, np.int64)
        if stamp_ok[cid]:
            st = [p[1] for p in parts]
            rec.stamps[topic] = np.concatenate(st) if st else np.zeros(0, np.int64)
    return rec


def _kept_range(f, path: str, ref: ChunkRef) -> ChunkRange:
    """A chunk kept by reference (its byte range in ``path``); f's position is restored."""
    pos = f.tell()
    try:
        return ChunkRange(path, ref, chunk_counts(f, ref))
    finally:
        f.seek(pos)


def _kept_read(stream, ref: ChunkRef) -> KeptChunk:
    """A chunk that is not decoded but must be kept in memory (the input is hashed as it is read)."""
    stream.skip_to(ref.start)
    opcode, content, start = stream.next_record()
    buf = _decompress_chunk(content, stream.name, start)
    offs, lens, chan, log_time, stop = R.index_messages(buf)
    if stop != -1:
        ops, offs, lens, _ = R.index_records(buf)
        keep = ops == R.OP_MESSAGE
        offs, lens = offs[keep], lens[keep]
        chan, _, log_time, _ = R.message_fields(buf, offs)
    return _kept(content, [(offs - R.RECORD_PREFIX_SIZE, chan, log_time)])


def _kept(content: bytes, parts: list) -> KeptChunk:
    head = struct.unpack_from("<QQ", content, 0)
    if parts:
        offs, chan, lt = (np.concatenate(x) for x in zip(*parts))
    else:
        offs, chan, lt = np.zeros(0, np.int64), np.zeros(0, np.uint16), np.zeros(0, np.int64)
    return KeptChunk(bytes(content), chan, lt, offs, head[0], head[1])


def _starts_with_stamp(ch: Channel) -> bool:
    """Whether the type's first field is a header or a time (so bytes 4..12 hold the stamp)."""
    if ch.schema is None or ch.schema.encoding != "ros2msg" or ch.message_encoding != "cdr":
        return False
    try:
        defs = parse_schema(ch.schema.name, ch.schema.data.decode("utf-8", "replace"))
    except SchemaError:
        return False
    fields = defs[normalize_type_name(ch.schema.name)].fields
    if not fields:
        return False
    first = fields[0].type
    return first in ("std_msgs/msg/Header", "builtin_interfaces/msg/Time") and fields[0].array_size is None


def _stamps(buf: np.ndarray, starts: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    if (lengths < 12).any():
        raise CorruptFileError("a message is too short to hold its header stamp")
    rows = np.empty((len(starts), 12), np.uint8)
    R.gather_rows(buf, starts, 12, rows)
    sec = rows[:, 4:8].copy().view("<i4")[:, 0].astype(np.int64)
    nsec = rows[:, 8:12].copy().view("<u4")[:, 0].astype(np.int64)
    return sec * 1_000_000_000 + nsec


def _raw_block(buf, starts, lengths, log_time, pub_time, seq) -> MessageBlock:
    out_starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    data = np.empty(int(lengths.sum()), np.uint8)
    R.gather_ranges(buf, starts, lengths, data, out_starts)
    return MessageBlock(data, out_starts, lengths.astype(np.int64), log_time, pub_time, seq)


def _decompress_chunk(content: bytes, name: str, start: int) -> np.ndarray:
    c = R.Cursor(content)
    try:
        c.u64(), c.u64()
        size, crc = c.u64(), c.u32()
        compression = c.string()
        n = c.u64()
    except ValueError:
        raise CorruptFileError(f"{name}: the chunk at byte {start} has a malformed header") from None
    body = memoryview(content)[c.off : c.off + n]
    if len(body) != n:
        raise CorruptFileError(f"{name}: the chunk at byte {start} is shorter than it claims")
    try:
        if compression == "":
            raw = bytes(body)
        elif compression == "zstd":
            import zstandard

            raw = zstandard.ZstdDecompressor().decompress(body, max_output_size=size)
        elif compression == "lz4":
            import lz4.frame

            raw = lz4.frame.decompress(body)
        else:
            raise UnknownSchemaError(f"{name}: chunk compression {compression!r} is not supported")
    except UnknownSchemaError:
        raise
    except Exception as e:
        raise CorruptFileError(f"{name}: the chunk at byte {start} does not decompress ({e})") from None
    if len(raw) != size:
        raise CorruptFileError(f"{name}: the chunk at byte {start} decompresses to the wrong size")
    if crc and not _self_checked(compression, body) and zlib.crc32(raw) != crc:
        raise CorruptFileError(f"{name}: the chunk at byte {start} fails its CRC check")
    return np.frombuffer(raw, np.uint8)


def _self_checked(compression: str, body) -> bool:
    """Whether decompression already verified the chunk: an lz4 frame with a content checksum.

    lz4 checks its xxHash32 faster than zlib computes the CRC-32, and a frame that fails it
    does not decompress, so the CRC would only repeat the check.
    """
    return compression == "lz4" and len(body) > 4 and bool(body[4] & 0x04)


def _attachment(content: bytes, name: str, start: int) -> Attachment:
    c = R.Cursor(content)
    log_time, create_time = c.u64(), c.u64()
    aname, media = c.string(), c.string()
    data = c.bytes64()
    crc = c.u32()
    if crc and zlib.crc32(content[: c.off - 4]) != crc:
        raise CorruptFileError(f"{name}: attachment {aname} at byte {start} fails its CRC check")
    return Attachment(aname, media, data, log_time, create_time)
