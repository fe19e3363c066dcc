"""Writing MCAP files from whole topics.

:class:`McapWriter` collects topics (arrays, encoded once per topic) and writes the file on
:meth:`McapWriter.finish`: compressed chunks of one topic each (small topics share one), in
log-time order within each and in the order of their first message in the file, each chunk
followed by its message indexes, then metadata, attachments and a full summary
(schemas, channels, statistics, chunk/attachment/metadata indexes, summary offsets), with
every CRC filled in. Such files open in Foxglove and PlotJuggler, replay with ``ros2 bag``,
and pass the mcap library's CRC validation.
"""

from __future__ import annotations

import contextlib
import bisect
import errno
import io
import os
import re
import struct
import zlib
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import BinaryIO

import numpy as np

from armtrack import __version__
from armtrack.formats.mcap import records as R
from armtrack.formats.mcap.blocks import MessageBlock
from armtrack.formats.mcap.cdr import compile_layout, encode_message
from armtrack.formats.mcap.schemas import message_defs, schema_text
from armtrack.formats.mcap.summary import ChunkRange
from armtrack.formats.mcap.ros2msg import normalize_type_name

COMPRESSIONS = ("zstd", "lz4", "")


@dataclass(frozen=True)
class WriterSettings:
    """Tuning of the file layout.

    chunk_size: target uncompressed bytes per chunk; 4 MiB, as rosbag2's MCAP plugin uses,
        keeps per-chunk overhead small while Foxglove still seeks quickly.
    compression: ``lz4`` (the default: decodes about 4x faster than zstd), ``zstd``
        (files about a quarter smaller) or ``""`` (none).
    zstd_level: zstd compression level; 1 is several times faster than zstd's default 3
        and only a little larger on sensor data.
    group_topics: each chunk one topic's messages (small topics share one), so that a stage
        decompresses only the chunks of the topics it reads and copies the others as they are;
        False: all topics merged in log-time order, every chunk a stretch of time of all of them
        (a live capture: a file cut short by a fault keeps whole stretches of every sensor).
    """

    chunk_size: int = 4 << 20
    compression: str = "lz4"
    zstd_level: int = 1
    group_topics: bool = True

    def __post_init__(self):
        if self.compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {COMPRESSIONS}, not {self.compression!r}")
        if self.chunk_size < 1024:
            raise ValueError("chunk_size must be at least 1024 bytes")


@dataclass
class _Channel:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict


class _CountingStream:
    """Tracks position and the running CRC of what was written (stdout has no tell())."""

    def __init__(self, stream: BinaryIO):
        self.stream = stream
        self.pos = 0
        self.crc = 0
        self.crc_known = True

    def write(self, b) -> None:
        if self._behind is not None:
            self._behind.put(b)
        else:
            self.stream.write(b)
        self.pos += len(b)
        if self.crc_known:  # after a copied range the data section's CRC is not computed (0)
            self.crc = zlib.crc32(b, self.crc)

    _behind: "_WriteBehind | None" = None

    @contextlib.contextmanager
    def writing_behind(self):
        """Within the block, writes go to the stream from another thread (queued in order), so
        that the caller packs the next chunk while the disk takes the last; all written at the end."""
        self._behind = _WriteBehind(self.stream)
        try:
            yield
        finally:
            behind, self._behind = self._behind, None
            behind.close()

    def copy_from(self, fd: int, offset: int, count: int) -> None:
        """Append ``count`` bytes of the file ``fd`` from ``offset``: in the kernel where it can
        (copy_file_range into a file, sendfile into a pipe), else through a buffer."""
        try:
            out_fd = self.stream.fileno()
        except (AttributeError, OSError, io.UnsupportedOperation):
            out_fd = None
        done = 0
        if out_fd is not None:
            self.stream.flush()
            for copy in (_copy_file_range, _sendfile):
                try:
                    while done < count:
                        n = copy(fd, out_fd, offset + done, count - done)
                        if n <= 0:
                            break
                        done += n
                    if done == count:
                        break
                except OSError as e:
                    if e.errno not in _NO_KERNEL_COPY or done:
                        raise
        while done < count:
            block = os.pread(fd, min(count - done, 1 << 22), offset + done)
            if not block:
                raise OSError(errno.EIO, f"the input ended {count - done} bytes short of a chunk it lists")
            self.stream.write(block)
            done += len(block)
        self.pos += count
        self.crc_known = False


class _WriteBehind:
    """A thread that writes queued byte strings to a stream in order; its error is raised by
    the next put or by close (nothing after a failed write is written)."""

    #: writes queued at most (a chunk and its indexes each)
    DEPTH = 32

    def __init__(self, stream: BinaryIO):
        import queue
        import threading

        self.stream = stream
        self.queue: "queue.Queue" = queue.Queue(self.DEPTH)
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._run, name="armtrack-write-behind", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while (b := self.queue.get()) is not None:
            if self.error is None:
                try:
                    self.stream.write(b)
                except BaseException as e:  # raised in the caller's thread
                    self.error = e

    def put(self, b) -> None:
        if self.error is not None:
            raise self.error
        self.queue.put(b)

    def close(self) -> None:
        self.queue.put(None)
        self.thread.join()
        if self.error is not None:
            raise self.error


#: errnos that say a kernel copy does not apply to these two files (then a buffer copies them)
_NO_KERNEL_COPY = {errno.EXDEV, errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP, errno.EBADF, errno.ESPIPE}


def _copy_at(dst: int, jobs: list[tuple[str, int, int, int]]) -> None:
    """Copy (path, source offset, destination offset, bytes) ranges into the file ``dst`` at
    their offsets (its own position untouched): by copy_file_range, else pread and pwrite."""
    sources: dict[str, int] = {}
    try:
        for path, src_offset, dst_offset, count in jobs:
            if path not in sources:
                sources[path] = os.open(path, os.O_RDONLY)
            fd, done, kernel = sources[path], 0, True
            while done < count:
                n = 0
                if kernel:
                    try:
                        n = os.copy_file_range(fd, dst, min(count - done, 1 << 30), src_offset + done,
                                               dst_offset + done)
                    except OSError as e:
                        if e.errno not in _NO_KERNEL_COPY:
                            raise
                        kernel = False
                if not kernel:
                    block = os.pread(fd, min(count - done, 1 << 22), src_offset + done)
                    n = os.pwrite(dst, block, dst_offset + done) if block else 0
                if n <= 0:
                    raise OSError(errno.EIO, f"{path} ended {count - done} bytes short of a chunk it lists")
                done += n
    finally:
        for fd in sources.values():
            os.close(fd)


def _copy_file_range(src: int, dst: int, offset: int, count: int) -> int:
    return os.copy_file_range(src, dst, min(count, 1 << 30), offset)


def _sendfile(src: int, dst: int, offset: int, count: int) -> int:
    return os.sendfile(dst, src, offset, min(count, 1 << 30))


class McapWriter:
    """Collects topics, then writes one indexed, chunked MCAP file to ``stream``."""

    def __init__(self, stream: BinaryIO, settings: WriterSettings | None = None, profile="ros2"):
        self._out = _CountingStream(stream)
        self.settings = settings or WriterSettings()
        self._profile = profile
        self._schemas: dict[tuple, int] = {}
        self._schema_records: list[tuple[int, str, str, bytes]] = []
        self._channels: dict[str, _Channel] = {}
        self._sources: list[_Source] = []
        self._layouts: dict[tuple, object] = {}  # (type, template): its compiled cdr.Layout
        self._stamps: dict = {}  # the last stamps packed, by column (the topics of a block share them)
        self._sequence = np.zeros(0, np.uint32)
        self._verbatim: list = []  # reader.KeptChunk, copied as they are
        self._copying: list = []  # futures of kept ranges being copied into the file
        self._metadata: list[tuple[str, dict]] = []
        self._attachments: list[tuple[int, int, str, str, bytes]] = []
        self._finished = False
        # incremental writing (flush): what is on the stream already
        self._started = False
        self._written_schemas = 0
        self._written_channels: dict[str, None] = {}  # in the order written
        self._chunk_indexes: list[bytes] = []
        self._stats = (0, 0, 0, {})
        # after each record group (a schema, a channel, a chunk with its message indexes) is
        # written whole, what a file cut at that byte holds: close_after_fault ends a file there
        self._marks: list[Mark] = []
        self._behind = None  # the future of a flush_behind running
        self._behind_pool = None
        self._compress_pool = None  # the chunks' compressors (_write_chunks), shut down by finish

    @property
    def position(self) -> int:
        """Bytes written to the stream so far."""
        return self._out.pos

    # --- declaring channels ---------------------------------------------------------------

    def _schema_id(self, name: str, encoding: str, data: bytes) -> int:
        key = (name, encoding, data)
        if key not in self._schemas:
            sid = max(self._schemas.values(), default=0) + 1
            self._schemas[key] = sid
            self._schema_records.append((sid, name, encoding, data))
        return self._schemas[key]

    def add_channel(
        self,
        topic: str,
        schema_name: str,
        schema_encoding: str = "ros2msg",
        schema_data: bytes = b"",
        message_encoding: str = "cdr",
        metadata: dict | None = None,
    ) -> int:
        """Declare a topic; returns its channel id. Declaring a topic twice is an error."""
        if topic in self._channels:
            raise ValueError(f"topic {topic} is written twice")
        sid = self._schema_id(schema_name, schema_encoding, schema_data) if schema_name else 0
        cid = max((c.id for c in self._channels.values()), default=0) + 1
        ch = _Channel(cid, sid, topic, message_encoding, dict(metadata or {}))
        self._channels[topic] = ch
        return ch.id

    def _topic_channel(self, topic: str, type_name: str) -> int:
        """The channel of a topic of a known type: declared on first use; later batches of the same
        topic (written between flushes, or all at once) join it."""
        ch = self._channels.get(topic)
        if ch is None:
            return self.add_channel(topic, type_name, schema_data=schema_text(type_name).encode())
        # the channel's own schema by its name (a copied input may hold another schema of that name)
        declared = next((name for (name, _, _), sid in self._schemas.items() if sid == ch.schema_id), None)
        if declared != type_name:
            raise ValueError(f"topic {topic} is written with two types")
        return ch.id

    # --- adding messages ------------------------------------------------------------------

    def write_block(self, channel_id: int, block: MessageBlock) -> None:
        """Add already-encoded messages to a declared channel."""
        if len(block):
            self._sources.append(_Source(channel_id, block.log_time, block.publish_time,
                                         block.sequence, block=block))

    def write_topic(
        self,
        topic: str,
        type_name: str,
        columns: dict[str, np.ndarray],
        *,
        frame_id: str = "",
        strings: dict[str, object] | None = None,
        log_time: np.ndarray | None = None,
    ) -> None:
        """Encode whole columns as one topic of a known ROS 2 type, one message per row.

        ``columns`` uses the names of :meth:`armtrack.formats.mcap.cdr.Layout.decode`: ``t`` (int64
        ns header stamp), vectors as (n, 3), quaternions as (n, 4) scalar first. ``strings``
        gives other string fields and string sequences (e.g. JointState ``name``); sequence
        lengths follow the columns' shapes. ``log_time`` defaults to ``t``.

        Encoding happens in :meth:`finish`, straight into the chunks: arrays that already
        have the wire dtype are referenced, not copied, so do not change them before then.
        """
        type_name = normalize_type_name(type_name)
        defs = message_defs(type_name)
        n = _row_count(columns)
        template = topic_template(type_name, columns, frame_id, strings)
        key = (type_name, _frozen(template))
        layout = self._layouts.get(key)
        if layout is None:  # a stage writes each topic in blocks of one shape: compile it once
            layout = self._layouts[key] = compile_layout(defs, type_name, template)
        plan = layout.encode_plan(columns, n, self._stamps)
        if log_time is None:
            if "t" not in columns:
                raise ValueError(f"topic {topic}: give a 't' column or log_time")
            log_time = columns["t"]
        log_time = np.asarray(log_time, np.int64)
        if log_time.shape != (n,):
            raise ValueError(f"topic {topic}: log_time must have shape ({n},)")
        cid = self._topic_channel(topic, type_name)
        if n:
            if len(self._sequence) < n:  # the sequence numbers 0..n-1, shared read-only by the topics
                self._sequence = np.arange(n, dtype=np.uint32)
            self._sources.append(_Source(cid, log_time, log_time, self._sequence[:n], layout=layout, plan=plan))

    def write_messages(self, topic: str, type_name: str, messages: list[dict], log_time) -> None:
        """Encode messages one by one (for low-rate topics with varying strings, e.g. logs)."""
        type_name = normalize_type_name(type_name)
        defs = message_defs(type_name)
        payloads = [encode_message(defs, type_name, m) for m in messages]
        cid = self._topic_channel(topic, type_name)
        self.write_block(cid, MessageBlock.from_payloads(payloads, log_time))

    def copy_recording(self, rec, skip_topics=(), skip_attachments=()) -> None:
        """Copy a recording's topics, metadata and attachments through unchanged.

        Called before any topic is added, on a recording read with ``keep_chunks``, and with
        none of its topics skipped, the chunks are copied as they are (no decoding, no
        re-encoding, channel ids kept). Otherwise the topics are copied from the recording's
        raw blocks (``read_mcap(..., raw=True)``), leaving out ``skip_topics``.
        """
        verbatim = (rec.kept_chunks is not None and not rec.loose_messages and not self._channels
                    and not set(skip_topics) & set(rec.channels))
        if verbatim:
            for ch in sorted(rec.channels.values(), key=lambda c: c.id):
                sid = 0
                if ch.schema is not None:
                    key = (ch.schema.name, ch.schema.encoding, ch.schema.data)
                    if key not in self._schemas:
                        self._schemas[key] = ch.schema.id
                        self._schema_records.append((ch.schema.id, *key))
                    sid = self._schemas[key]
                self._channels[ch.topic] = _Channel(ch.id, sid, ch.topic, ch.message_encoding, dict(ch.metadata))
            self._verbatim.extend(rec.kept_chunks)
        else:
            for topic, ch in rec.channels.items():
                if topic in skip_topics:
                    continue
                if topic not in rec.raw:
                    raise ValueError(f"topic {topic} was not read raw: read_mcap(..., raw=True) to copy it")
                s = ch.schema
                cid = self.add_channel(
                    topic,
                    s.name if s else "",
                    s.encoding if s else "",
                    s.data if s else b"",
                    ch.message_encoding,
                    ch.metadata,
                )
                self.write_block(cid, rec.raw[topic])
        for name, values in rec.metadata:
            self.add_metadata(name, values)
        for a in rec.attachments:
            if a.name not in skip_attachments:
                self.add_attachment(a.name, a.data, a.media_type, a.log_time, a.create_time)

    def add_metadata(self, name: str, values: dict[str, str]) -> None:
        self._metadata.append((name, {str(k): str(v) for k, v in values.items()}))

    def add_attachment(
        self, name: str, data: bytes, media_type="application/json", log_time=0, create_time=0
    ) -> None:
        self._attachments.append((int(log_time), int(create_time), name, media_type, bytes(data)))

    # --- writing --------------------------------------------------------------------------

    def _write_head(self, channels: list | None = None, schemas: int | None = None) -> None:
        """The magic, the header (once), and every schema and channel not yet on the stream (of
        the ``channels`` and the first ``schemas`` schema records, where given: a flush's own)."""
        out = self._out
        if not self._started:
            out.write(R.MAGIC)
            out.write(R.record(R.OP_HEADER, R.pack_string(self._profile) + R.pack_string(f"armtrack {__version__}")))
            self._started = True
            self._mark()
        for sch in self._schema_records[self._written_schemas:schemas]:
            out.write(self._schema_record(*sch))
            self._written_schemas += 1
            self._mark()
        for topic, c in (list(self._channels.items()) if channels is None else channels):
            if topic not in self._written_channels:
                out.write(self._channel_record(c))
                self._written_channels[topic] = None
                self._mark()

    def _mark(self) -> None:
        self._marks.append(Mark(self._out.pos, self._out.crc, self._written_schemas, len(self._written_channels),
                                len(self._chunk_indexes), self._stats))

    def flush(self) -> None:
        """Write the messages added so far as chunks, now, and flush the stream.

        For long recordings written as they arrive (capture): after a crash, every flushed
        chunk is in the file, and ``armtrack recover`` rewrites it with a summary. Topics may
        be added between flushes; their schema and channel records go before their first chunk.
        """
        if self._finished:
            raise RuntimeError("flush() after finish()")
        self._await_behind()
        self._flush(behind=False)

    def flush_behind(self) -> None:
        """:meth:`flush`, done on another thread while the caller adds the next messages: for a
        stage's output, which is whole or discarded (atomic_output), so that nothing needs to be
        on the disk before :meth:`finish`. One flush runs at a time (the next waits for it); its
        error is raised by the next flush or the finish."""
        if self._finished:
            raise RuntimeError("flush_behind() after finish()")
        self._await_behind()
        from concurrent.futures import ThreadPoolExecutor

        if self._behind_pool is None:
            self._behind_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="armtrack-flush")
        self._behind = self._behind_pool.submit(self._write_taken, self._take(), True)

    def _await_behind(self) -> None:
        if self._behind is not None:
            behind, self._behind = self._behind, None
            behind.result()

    def _take(self) -> tuple:
        """What a flush writes, taken from the writer now (the caller goes on adding): the
        sources, the kept chunks, the channels and how many schema records there are."""
        sources, self._sources = self._sources, []
        verbatim, self._verbatim = self._verbatim, []
        return sources, verbatim, list(self._channels.items()), len(self._schema_records)

    def _write_taken(self, taken: tuple, behind: bool) -> None:
        sources, verbatim, channels, schemas = taken
        self._write_head(channels, schemas)
        self._write_verbatim(verbatim)
        self._write_chunks(behind, sources)
        self._out.stream.flush()

    def _flush(self, behind: bool) -> None:
        self._write_taken(self._take(), behind)

    def finish(self) -> None:
        """Write the whole file (what is left of it, after flushes). The writer cannot be used afterwards."""
        if self._finished:
            raise RuntimeError("finish() called twice")
        # The chunks written from another thread: a file finished in one go is whole or, on an
        # error, discarded (atomic_output); a flushed one (capture) keeps every mark true to the disk.
        self._await_behind()
        if self._behind_pool is not None:
            self._behind_pool.shutdown()
        self._flush(behind=True)
        if self._compress_pool is not None:
            self._compress_pool.shutdown()
        self._finished = True
        self._write_tail(self._out, self._schema_records, list(self._channels.values()), self._chunk_indexes,
                         self._stats, self._metadata, self._attachments)
        for copying in self._copying:  # the kept chunks, in their place
            copying.result()

    # --- ending a file cut short -------------------------------------------------------------

    def last_mark(self, size: int) -> Mark | None:
        """The last point where whole records end at or before byte ``size`` (None: not even the header)."""
        positions = [m.pos for m in self._marks]
        i = bisect.bisect_right(positions, size) - 1
        return self._marks[i] if i >= 0 else None

    def tail_after(self, mark: Mark, metadata: bool = True, summary: bool = True) -> bytes:
        """The bytes that end a file cut at ``mark`` as a valid MCAP file: its metadata (optionally),
        the data end, and a summary of what lies before the cut. Without ``summary``, the 50 bytes
        of the data end and the footer alone (the summary is optional: readers then scan the file)."""
        buf = io.BytesIO()
        out = _CountingStream(buf)
        out.pos, out.crc = mark.pos, mark.crc
        if not summary:
            out.write(R.record(R.OP_DATA_END, struct.pack("<I", out.crc)))
            footer_head = struct.pack("<BQQQ", R.OP_FOOTER, 20, 0, 0)
            out.write(footer_head + struct.pack("<I", 0))
            out.write(R.MAGIC)
            return buf.getvalue()
        channels = [self._channels[t] for t in list(self._written_channels)[:mark.channels]]
        self._write_tail(out, self._schema_records[:mark.schemas], channels, self._chunk_indexes[:mark.chunks],
                         mark.stats, self._metadata if metadata else [], [])
        return buf.getvalue()

    def written(self, mark: Mark | None = None) -> Written:
        """What the chunks written so far (or before ``mark``) hold."""
        n, start, end, counts = (mark.stats if mark is not None else self._stats)
        by_id = {c.id: c.topic for c in self._channels.values()}
        return Written({by_id[cid]: k for cid, k in sorted(counts.items())}, start, end)

    def _write_tail(self, out: _CountingStream, schemas, channels, chunk_indexes, stats, metadata,
                    attachments) -> None:
        """Metadata, attachments, the data end, the summary and the footer, onto ``out``."""
        metadata_index = []
        for name, values in metadata:
            start = out.pos
            rec = R.record(R.OP_METADATA, R.pack_string(name) + R.pack_string_map(values))
            out.write(rec)
            metadata_index.append(struct.pack("<QQ", start, len(rec)) + R.pack_string(name))
        attachment_index = []
        for log_time, create_time, name, media_type, data in attachments:
            body = (
                struct.pack("<QQ", log_time, create_time)
                + R.pack_string(name)
                + R.pack_string(media_type)
                + struct.pack("<Q", len(data))
                + data
            )
            body += struct.pack("<I", zlib.crc32(body))
            start = out.pos
            rec = R.record(R.OP_ATTACHMENT, body)
            out.write(rec)
            attachment_index.append(
                struct.pack("<QQQQQ", start, len(rec), log_time, create_time, len(data))
                + R.pack_string(name)
                + R.pack_string(media_type)
            )
        # the data section's CRC is unknown (0) where chunks were copied by the kernel, unseen
        out.write(R.record(R.OP_DATA_END, struct.pack("<I", out.crc if out.crc_known else 0)))

        # The summary: groups of records, then one summary offset per group, then the footer.
        summary_start = out.pos
        out.crc = 0
        statistics = self._statistics_record(stats, len(schemas), len(channels), len(attachments), len(metadata),
                                             len(chunk_indexes))
        groups = [
            (R.OP_SCHEMA, [self._schema_record(*sch) for sch in schemas]),
            (R.OP_CHANNEL, [self._channel_record(c) for c in channels]),
            (R.OP_STATISTICS, [statistics]),
            (R.OP_CHUNK_INDEX, chunk_indexes),
            (R.OP_ATTACHMENT_INDEX, [R.record(R.OP_ATTACHMENT_INDEX, a) for a in attachment_index]),
            (R.OP_METADATA_INDEX, [R.record(R.OP_METADATA_INDEX, m) for m in metadata_index]),
        ]
        offsets = []
        for opcode, recs in groups:
            if not recs:
                continue
            start = out.pos
            for rec in recs:
                out.write(rec)
            offsets.append(struct.pack("<BQQ", opcode, start, out.pos - start))
        summary_offset_start = out.pos
        for o in offsets:
            out.write(R.record(R.OP_SUMMARY_OFFSET, o))
        footer_head = struct.pack("<BQQQ", R.OP_FOOTER, 20, summary_start, summary_offset_start)
        crc = zlib.crc32(footer_head, out.crc)
        out.write(footer_head + struct.pack("<I", crc))
        out.write(R.MAGIC)

    @staticmethod
    def _schema_record(sid, name, encoding, data) -> bytes:
        return R.record(
            R.OP_SCHEMA,
            struct.pack("<H", sid) + R.pack_string(name) + R.pack_string(encoding) + R.pack_bytes32(data),
        )

    @staticmethod
    def _channel_record(c: _Channel) -> bytes:
        return R.record(
            R.OP_CHANNEL,
            struct.pack("<HH", c.id, c.schema_id)
            + R.pack_string(c.topic)
            + R.pack_string(c.message_encoding)
            + R.pack_string_map(c.metadata),
        )

    @staticmethod
    def _statistics_record(stats, schemas: int, channels: int, attachments: int, metadata: int, chunks: int) -> bytes:
        message_count, start, end, counts = stats
        cmap = b"".join(struct.pack("<HQ", cid, n) for cid, n in sorted(counts.items()))
        body = struct.pack("<QHIIIIQQ", message_count, schemas, channels, attachments, metadata, chunks, start,
                           end) + R.pack_bytes32(cmap)
        return R.record(R.OP_STATISTICS, body)

    def _write_indexed_chunk(self, chunk_record: bytes | list, start_t: int, end_t: int, size: int,
                             compression: str, compressed_size: int, chan, log_time, rec_offs) -> None:
        """Write a chunk record and one message index per channel in it; note its chunk index,
        its messages in the statistics, and a mark after it.

        ``chan``, ``log_time``, ``rec_offs``: per message record of the chunk, its channel, log
        time and offset in the uncompressed chunk.
        """
        out = self._out
        chunk_start = out.pos
        for part in chunk_record if isinstance(chunk_record, list) else [chunk_record]:
            out.write(part)
        chunk_length = out.pos - chunk_start
        index_offsets = {}
        counts = {}
        index_start = out.pos
        single = len(chan) > 0 and bool((chan == chan[0]).all())  # a stage's chunks: one topic each
        for cid in (chan[:1] if single else np.unique(chan)):
            sel = np.arange(len(chan)) if single else np.flatnonzero(chan == cid)
            if (np.diff(log_time[sel]) < 0).any():
                sel = sel[np.argsort(log_time[sel], kind="stable")]  # index entries in log-time order
            pairs = np.empty((len(sel), 2), "<u8")
            pairs[:, 0] = log_time[sel]
            pairs[:, 1] = rec_offs[sel]
            index_offsets[int(cid)] = out.pos
            counts[int(cid)] = len(sel)
            body = struct.pack("<HI", int(cid), pairs.nbytes) + pairs.tobytes()
            out.write(struct.pack("<BQ", R.OP_MESSAGE_INDEX, len(body)))
            out.write(body)
        index_map = b"".join(struct.pack("<HQ", k, v) for k, v in index_offsets.items())
        self._chunk_indexes.append(R.record(
            R.OP_CHUNK_INDEX,
            struct.pack("<QQQQ", start_t, end_t, chunk_start, chunk_length)
            + R.pack_bytes32(index_map)
            + struct.pack("<Q", out.pos - index_start)
            + R.pack_string(compression)
            + struct.pack("<QQ", compressed_size, size),
        ))
        self._stats = _merge_stats(self._stats, (len(chan), start_t, end_t, counts))
        self._mark()

    def _write_verbatim(self, verbatim: list) -> None:
        """Write the kept chunks as they were: a chunk kept by reference (a byte range of its
        file) with its message indexes, copied by the kernel; a chunk kept in memory with fresh
        message indexes.

        Into a file, chunks kept by reference are copied on another thread, each to its place
        (the writer goes on after them), and :meth:`finish` waits for the copy: the kernel's
        copy runs while the stage computes and writes the rest.
        """
        if verbatim and all(isinstance(c, ChunkRange) for c in verbatim) and self._copy_behind(verbatim):
            return
        sources: dict[str, int] = {}
        try:
            for chunk in verbatim:
                if isinstance(chunk, ChunkRange):
                    if chunk.path not in sources:
                        sources[chunk.path] = os.open(chunk.path, os.O_RDONLY)
                    self._copy_range(sources[chunk.path], chunk)
                    continue
                self._write_kept(chunk)
        finally:
            for fd in sources.values():
                os.close(fd)

    def _copy_behind(self, verbatim: list) -> bool:
        """Reserve the kept ranges' place in the file, and copy them into it on another thread
        (False: the stream is no file that allows it)."""
        out = self._out
        try:
            out.stream.flush()
            dst = out.stream.fileno()
            origin = out.stream.tell() - out.pos
        except (AttributeError, OSError, io.UnsupportedOperation):
            return False
        if not out.stream.seekable() or not hasattr(os, "copy_file_range"):
            return False
        jobs = []
        for chunk in verbatim:
            n = chunk.ref.length + chunk.ref.index_length
            jobs.append((chunk.path, chunk.ref.start, origin + out.pos, n))
            self._note_range(chunk, out.pos)
            out.pos += n
        out.crc_known = False
        out.stream.seek(origin + out.pos)
        from concurrent.futures import ThreadPoolExecutor

        pool = ThreadPoolExecutor(max_workers=1)
        self._copying.append(pool.submit(_copy_at, dst, jobs))
        pool.shutdown(wait=False)
        return True

    def _copy_range(self, fd: int, chunk: ChunkRange) -> None:
        start = self._out.pos
        self._out.copy_from(fd, chunk.ref.start, chunk.ref.length + chunk.ref.index_length)
        self._note_range(chunk, start)

    def _note_range(self, chunk: ChunkRange, start: int) -> None:
        """The chunk index and statistics of a range copied to ``start``, and a mark after it."""
        ref = chunk.ref
        shift = start - ref.start
        index_map = b"".join(struct.pack("<HQ", k, v + shift) for k, v in ref.index_offsets.items())
        self._chunk_indexes.append(R.record(
            R.OP_CHUNK_INDEX,
            struct.pack("<QQQQ", ref.start_time, ref.end_time, start, ref.length)
            + R.pack_bytes32(index_map)
            + struct.pack("<Q", ref.index_length)
            + R.pack_string(ref.compression)
            + struct.pack("<QQ", ref.compressed_size, ref.uncompressed_size),
        ))
        self._stats = _merge_stats(self._stats, (sum(chunk.counts.values()), ref.start_time, ref.end_time,
                                                 dict(chunk.counts)))
        self._mark()

    def _write_kept(self, chunk) -> None:
        """A chunk kept in memory (reader.KeptChunk), with message indexes written afresh."""
        head = R.Cursor(chunk.content)
        start_t, end_t, size = head.u64(), head.u64(), head.u64()
        head.u32()  # the chunk's CRC: written again as it was
        compression = head.string()
        compressed_size = head.u64()
        self._write_indexed_chunk(
            R.record(R.OP_CHUNK, chunk.content), start_t, end_t, size, compression, compressed_size,
            chunk.channel, chunk.log_time, chunk.offset,
        )

    def _write_chunk(self, a, b, size, rec_offs, sealed, log_time, chan) -> None:
        """Write one packed chunk (messages a..b of the merged order)."""
        compressed, crc = sealed.result()
        t0, t1 = int(log_time[a]), int(log_time[b - 1])
        head = struct.pack("<QQQI", t0, t1, size, crc)
        head += R.pack_string(self.settings.compression) + struct.pack("<Q", len(compressed))
        record = [struct.pack("<BQ", R.OP_CHUNK, len(head) + len(compressed)), head, compressed]
        self._write_indexed_chunk(record, t0, t1, size, self.settings.compression, len(compressed),
                                  chan[a:b], log_time[a:b], rec_offs)

    def _write_chunks(self, behind: bool, sources: list) -> None:
        """Write every source as chunks, each chunk one topic's messages (a topic too small for
        a chunk of its own shares one with the other small topics), in log-time order within
        it; the chunks go into the file in the order of their first message."""
        if not sources:
            return
        plan = _PackPlan(sources)
        record_size = plan.length + (R.RECORD_PREFIX_SIZE + R.MESSAGE_HEADER_SIZE)
        target = self.settings.chunk_size
        # a stage reads its topics' chunks and copies the rest untouched: one topic per chunk
        if self.settings.group_topics:
            per_channel = np.bincount(plan.chan, weights=record_size)
            own = per_channel >= target // 4
            group = np.where(own[plan.chan], plan.chan.astype(np.int64), -1)
        else:
            group = np.zeros(len(plan.chan), np.int64)
        order = _merge_order(plan, group, [len(src.log_time) for src in sources])
        if order is None:  # each group one source, sorted: the messages as they were added
            msgs = {name: getattr(plan, name) for name in _PackPlan.PER_MESSAGE}
        else:
            msgs = {name: getattr(plan, name)[order] for name in _PackPlan.PER_MESSAGE}
            group = group[order]
        del order
        record_end = np.cumsum(msgs["length"] + (R.RECORD_PREFIX_SIZE + R.MESSAGE_HEADER_SIZE))
        n = len(record_end)
        # chunk bounds: at most ``target`` bytes, never across a group
        group_starts = np.flatnonzero(np.r_[True, group[1:] != group[:-1]])
        bounds = []
        for g0, g1 in zip(group_starts, np.r_[group_starts[1:], n]):
            a = int(g0)
            while a < g1:
                base = record_end[a - 1] if a else 0
                b = int(np.searchsorted(record_end, base + target, side="left")) + 1
                b = min(max(b, a + 1), int(g1))
                bounds.append((a, b))
                a = b
        log_time, chan = msgs["log_time"], msgs["chan"]
        # by first message, then group (as a merged order would put them), then place
        bounds.sort(key=lambda ab: (int(log_time[ab[0]]), int(group[ab[0]]), ab[0]))
        compressor = _compressor(self.settings)

        # An lz4 frame carries the xxHash32 of its content, which every lz4 decoder checks: the
        # chunk's CRC (0: "not computed", as the MCAP spec allows) would check the same bytes again.
        self_checked = self.settings.compression == "lz4"

        def seal(raw: np.ndarray) -> tuple[bytes, int]:
            # runs in a worker thread: zstd, lz4 and zlib release the GIL
            return (compressor(raw) if compressor else raw.tobytes()), 0 if self_checked else zlib.crc32(raw)

        # Pack chunk k+1 (numba, no GIL) while the chunks before it are compressed: compressing
        # takes longer than packing, so two workers, and the main thread's waits give them a core;
        # the disk takes the packed chunks from a third.
        # one pool for the writer's life: two new threads a flush cost more than some flushes' work
        if self._compress_pool is None:
            self._compress_pool = ThreadPoolExecutor(max_workers=COMPRESS_WORKERS,
                                                     thread_name_prefix="armtrack-compress")
        pool = self._compress_pool
        with (self._out.writing_behind() if behind else contextlib.nullcontext()):
            in_flight: deque = deque()
            for a, b in bounds:
                size = int(record_end[b - 1] - (record_end[a - 1] if a else 0))
                buf = np.empty(size, np.uint8)
                rec_offs = R.pack_records(
                    *(msgs[name][a:b] for name in _PackPlan.PER_MESSAGE), *plan.per_source(), buf
                )
                in_flight.append((a, b, size, rec_offs, pool.submit(seal, buf)))
                if len(in_flight) > IN_FLIGHT:  # the workers keep compressing while a write waits for the disk
                    self._write_chunk(*in_flight.popleft(), log_time, chan)
            while in_flight:
                self._write_chunk(*in_flight.popleft(), log_time, chan)


def _merge_order(plan: "_PackPlan", group: np.ndarray, counts: list[int]) -> np.ndarray | None:
    """The order of the messages by (group, log time), stable; None where each group's messages
    are already contiguous and in time order (the chunks need no more than that).

    A stage that streams adds each topic a block at a time, sorted: when every group's
    messages are one source's, in time order, sorting (and gathering) the whole is not needed.
    """
    starts = np.cumsum([0] + counts[:-1])
    nonempty = [i for i, n in enumerate(counts) if n]
    first = starts[nonempty]
    steps = np.diff(plan.log_time)
    if len(steps):
        steps[first[1:] - 1] = 0  # across sources
    groups = group[first]
    if (steps < 0).any() or len(np.unique(groups)) != len(groups):
        return np.lexsort((plan.log_time, group))
    return None  # each group one source, sorted: contiguous, whatever the groups' order


@dataclass(frozen=True)
class Written:
    """Messages per topic in a file's chunks, and their first and last log time (ns)."""

    topics: dict[str, int]
    start_ns: int
    end_ns: int


@dataclass(frozen=True)
class Mark:
    """What a file cut at byte ``pos`` holds: ``schemas`` and ``channels`` records (in the order
    written), ``chunks`` chunks with their indexes, and their statistics; ``crc`` is the data
    section's CRC up to there."""

    pos: int
    crc: int
    schemas: int
    channels: int
    chunks: int
    stats: tuple


@dataclass
class _Source:
    """Messages of one channel waiting for finish(): encoded lazily, or already encoded."""

    channel_id: int
    log_time: np.ndarray
    publish_time: np.ndarray
    sequence: np.ndarray
    layout: object = None  # cdr.Layout, with plan: Layout.encode_plan's template, segments, views
    plan: tuple | None = None
    block: MessageBlock | None = None


class _PackPlan:
    """The flat arrays :func:`records.pack_records` takes, built from the sources."""

    PER_MESSAGE = ("src", "row", "length", "chan", "seq", "log_time", "pub_time")

    def __init__(self, sources: list[_Source]):
        def per_msg(fn, dtype):
            return np.concatenate([np.asarray(fn(i, s), dtype) for i, s in enumerate(sources)])

        counts = [len(s.log_time) for s in sources]
        self.src = np.concatenate([np.full(n, i, np.int64) for i, n in enumerate(counts)])
        self.row = per_msg(lambda i, s: s.block.offsets if s.block else np.arange(counts[i]), np.int64)
        self.length = per_msg(
            lambda i, s: s.block.lengths if s.block else np.full(counts[i], s.layout.itemsize), np.int64
        )
        self.chan = per_msg(lambda i, s: np.full(counts[i], s.channel_id), np.uint16)
        self.seq = per_msg(lambda i, s: s.sequence, np.uint32)
        self.log_time = per_msg(lambda i, s: s.log_time, np.int64)
        self.pub_time = per_msg(lambda i, s: s.publish_time, np.int64)

        n_src = len(sources)
        self.kind = np.array([0 if s.layout is not None else 1 for s in sources], np.int64)
        templates, tmpl_off = [], np.zeros(n_src, np.int64)
        seg_begin, seg_end = np.zeros(n_src, np.int64), np.zeros(n_src, np.int64)
        raw_index = np.zeros(n_src, np.int64)
        segs = [[], [], [], []]
        cols: list[np.ndarray] = []  # kept alive here: pack_records reads them by address
        raws: list[np.ndarray] = []
        offset = n_segs = 0
        for i, s in enumerate(sources):
            if s.layout is None:
                raw_index[i] = len(raws)
                raws.append(np.ascontiguousarray(s.block.data))
                continue
            t, (src, col, dst, ln), inputs = s.plan
            templates.append(t)
            tmpl_off[i] = offset
            offset += len(t)
            seg_begin[i] = n_segs
            n_segs += len(src)
            segs[0].append(src)
            segs[1].append(col + len(cols))
            segs[2].append(dst)
            segs[3].append(ln)
            seg_end[i] = n_segs
            for view in inputs:
                cols.append(np.ascontiguousarray(view))
        self._keep_alive = (cols, raws)
        empty = np.zeros(0, np.int64)
        self._per_source = (
            self.kind,
            np.concatenate(templates) if templates else np.zeros(1, np.uint8),
            tmpl_off,
            seg_begin,
            seg_end,
            raw_index,
            *(np.concatenate(x).astype(np.int64) if x else empty for x in segs),
            np.array([a.ctypes.data for a in cols], np.int64),
            np.array([a.strides[0] for a in cols], np.int64),
            np.array([a.ctypes.data for a in raws], np.int64),
        )

    def per_source(self) -> tuple:
        return self._per_source


def _merge_stats(a, b):
    """Statistics (count, start, end, per-channel counts) of two sets of chunks."""
    if not a[0]:
        return b
    if not b[0]:
        return a
    counts = dict(a[3])
    for k, v in b[3].items():
        counts[k] = counts.get(k, 0) + v
    return a[0] + b[0], min(a[1], b[1]), max(a[2], b[2]), counts


#: chunks compressed at once, each on its own thread (the compressors release the GIL)
COMPRESS_WORKERS = 2
#: chunks packed ahead of the one being written (at most this many chunks' bytes held twice)
IN_FLIGHT = 8


def _compressor(settings: WriterSettings):
    if settings.compression == "zstd":
        import zstandard

        import threading

        local = threading.local()  # a ZstdCompressor serves one thread at a time

        def compress(raw) -> bytes:
            if not hasattr(local, "c"):
                local.c = zstandard.ZstdCompressor(level=settings.zstd_level, write_content_size=True)
            return local.c.compress(raw)

        return compress
    if settings.compression == "lz4":
        import lz4.frame

        # The frame's own xxHash32 lets readers check the chunk faster than with its CRC.
        return lambda raw: lz4.frame.compress(raw, content_checksum=True)
    return None


def topic_template(type_name: str, columns: dict, frame_id: str = "", strings: dict | None = None) -> dict:
    """The template (strings, sequence lengths) of a topic given as columns (as
    :meth:`McapWriter.write_topic` takes them): a numeric sequence's length from its column's
    width, a sequence of messages' (TFMessage transforms) from the highest element the columns
    and strings name, e.g. ``transforms[3].transform.rotation``."""
    type_name = normalize_type_name(type_name)
    template: dict = {"header.frame_id": frame_id, **(strings or {})}
    for field in message_defs(type_name)[type_name].fields:
        if field.is_sequence and not field.is_string and field.name in columns:
            template[field.name] = np.asarray(columns[field.name]).shape[1]
        elif field.is_sequence and not field.is_primitive and not field.is_string and field.name not in template:
            element = re.compile(rf"{re.escape(field.name)}\[(\d+)\]\.")
            found = [element.match(k) for k in (*columns, *template)]
            template[field.name] = max((int(m.group(1)) + 1 for m in found if m), default=0)
    return template


def _frozen(value):
    """A template (dict, lists of strings, numbers) as a hashable key."""
    if isinstance(value, dict):
        return tuple(sorted((k, _frozen(v)) for k, v in value.items()))
    if isinstance(value, (list, tuple, np.ndarray)):
        return tuple(_frozen(v) for v in value)
    return value


def _row_count(columns: dict) -> int:
    lengths = {k: len(np.asarray(v)) for k, v in columns.items()}
    if not lengths:
        raise ValueError("no columns to write")
    n = set(lengths.values())
    if len(n) != 1:
        raise ValueError(f"columns differ in length: {lengths}")
    return n.pop()
