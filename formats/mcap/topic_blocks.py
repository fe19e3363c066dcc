"""Topics of an indexed MCAP file read a chunk at a time, in time order: what the stages that
stream (``fuse``, ``export``) share.

:func:`read_index` reads a file's structure (channels, metadata, attachments, where each chunk
is) without decoding a message, or says the file cannot be streamed. :func:`chunk_steps` runs a
:class:`~armtrack.formats.mcap.chunk_stream.ChunkStream` over some of its topics.
:func:`topic_pieces` gives one topic's messages in log-time order, a chunk's worth at a time,
whatever the order of the chunks in the file or of the messages in a chunk;
:func:`in_log_time_order` puts a whole topic in that same order.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import replace

import numpy as np

from armtrack.formats.errors import FormatError
from armtrack.formats.mcap.chunk_stream import ChunkStream, NotIndexedError, Step
from armtrack.formats.mcap.reader import Recording, _defs_for, read_mcap
from armtrack.formats.mcap.summary import ChunkRange, read_summary
from armtrack.formats.mcap.topic_data import TopicData


def read_index(source) -> Recording:
    """The file's channels, metadata, attachments and chunk ranges (``kept_chunks``), with no
    message decoded; :class:`NotIndexedError` where it cannot be streamed: no summary (a
    recording that was not closed, a cut-off file), messages outside chunks, or unreadable
    (the whole read then says why)."""
    if not isinstance(source, (str, os.PathLike)):
        raise NotIndexedError("a stream, not a file")
    try:
        with open(os.fspath(source), "rb") as f:
            if read_summary(f) is None:  # before the data: without one, every chunk would be held
                raise NotIndexedError("no summary")
        rec = read_mcap(source, (), keep_chunks=True)
    except (FormatError, OSError):
        raise NotIndexedError("not readable by chunks") from None
    if rec.loose_messages or not rec.kept_chunks or not all(isinstance(c, ChunkRange) for c in rec.kept_chunks):
        raise NotIndexedError("no chunk index")
    return rec


def chunk_steps(rec: Recording, topics: list[str], fields: dict[str, set[str]] | None = None,
                pick: dict[str, np.ndarray] | None = None) -> Iterator[Step]:
    """The steps of a :class:`ChunkStream` over ``topics`` (their columns ``fields``, all where
    None; only the messages at ``pick``'s places, where given) of a recording from
    :func:`read_index`. Raises :class:`NotIndexedError` where a chunk cannot be streamed."""
    path = rec.kept_chunks[0].path
    try:
        f = open(path, "rb")
    except OSError as e:
        raise FormatError(f"cannot read {path}: {e.strerror}") from None
    with f:
        stream = ChunkStream(f, rec.source, rec.kept_chunks, rec.channels, topics, _defs_for, fields, pick)
        yield from stream.steps()


def topic_pieces(rec: Recording, topic: str) -> Iterator[TopicData]:
    """Every message of ``topic`` (every column), in log-time order (messages of equal log
    times in the order the chunks are read), a chunk's worth at a time.

    A piece is given once every message up to its last log time has been read: at once where
    the chunks follow each other in time (the usual file), after the chunks that overlap it
    otherwise, so that what is held is the overlap, never the topic.
    """
    held: list[TopicData] = []
    last = np.iinfo(np.int64).min  # log time of the last message given
    for step in chunk_steps(rec, [topic]):
        piece = step.pieces.get(topic)
        if piece is not None and len(piece):
            held.append(piece)
        if not held:
            continue
        known = step.known[topic]
        one = held[0] if len(held) == 1 else None
        lt = one.log_time if one is not None else None
        if one is not None and lt[0] >= last and lt[-1] <= known and (len(lt) < 2 or (np.diff(lt) >= 0).all()):
            held = []
            last = int(lt[-1])
            yield one
            continue
        joined = in_log_time_order(concatenate(held))
        if joined.log_time[0] < last:  # a chunk index that does not span its messages
            raise NotIndexedError(f"{topic}: a chunk holds messages from before its start time")
        k = int(np.searchsorted(joined.log_time, known, side="right"))
        held = [rows(joined, slice(k, None))] if k < len(joined) else []
        if k:
            last = int(joined.log_time[k - 1])
            yield rows(joined, slice(0, k))


def in_log_time_order(data: TopicData) -> TopicData:
    """``data`` with its messages in log-time order (a stable sort: equal times keep their order)."""
    lt = data.log_time
    if len(lt) < 2 or (np.diff(lt) >= 0).all():
        return data
    return rows(data, np.argsort(lt, kind="stable"))


def rows(data: TopicData, index) -> TopicData:
    """The messages of ``data`` at ``index`` (a slice or an integer array); a column that holds one
    value for every message stays one."""
    n = len(data.log_time[index])

    def pick(col):
        return np.broadcast_to(col[0], (n,) + col.shape[1:]) if constant_column(col) and n else col[index]

    return replace(data, log_time=data.log_time[index], columns={k: pick(v) for k, v in data.columns.items()},
                   strings={k: v[index] if isinstance(v, np.ndarray) else v for k, v in data.strings.items()})


def concatenate(parts: list[TopicData]) -> TopicData:
    """Pieces of one topic as one, in order. A column that holds one value in every piece stays
    one; a string that differs between pieces becomes one value per message, as
    :class:`~armtrack.formats.mcap.topic_decoder.TopicDecoder` gives it."""
    if len(parts) == 1:
        return parts[0]
    n = sum(len(p) for p in parts)
    columns = {}
    for name in parts[0].columns:
        cols = [p.columns[name] for p in parts]
        if all(constant_column(c) for c in cols) and all(c[0].tobytes() == cols[0][0].tobytes() for c in cols):
            columns[name] = np.broadcast_to(cols[0][0], (n,) + cols[0].shape[1:])
        else:
            columns[name] = np.concatenate(cols)
    strings: dict[str, object] = {}
    for name, first in parts[0].strings.items():
        values = [p.strings[name] for p in parts]
        if all(isinstance(v, str) and v == first for v in values):
            strings[name] = first
        else:
            strings[name] = np.concatenate([v if isinstance(v, np.ndarray) else np.full(len(p), v, dtype=object)
                                            for v, p in zip(values, parts)])
    return replace(parts[0], log_time=np.concatenate([p.log_time for p in parts]), columns=columns, strings=strings)


def constant_column(col: np.ndarray) -> bool:
    """A column the decoder holds as one value for every message (a read-only broadcast view)."""
    return len(col) > 0 and col.strides[0] == 0
