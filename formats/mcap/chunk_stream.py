"""Some topics of an indexed MCAP file, decoded chunk by chunk in time order, in bounded memory.

A file with a summary says where each chunk is, which channels it holds and the log times it
spans. :class:`ChunkStream` reads only the chunks that hold the topics asked for, in the order
of their first log time (whatever their order in the file), and gives each one's messages as
:class:`~armtrack.formats.mcap.topic_data.TopicData` pieces. With every piece it says, per
topic, up to which log time the topic is now known whole (:attr:`Step.known`): messages up to
there have all been given. A stage that streams takes from its buffers what every topic it
joins covers, and so holds a few chunks, never the recording.

The layouts (see :mod:`.cdr`) of a topic are compiled once and kept from chunk to chunk.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from armtrack.formats.errors import CorruptFileError, TruncatedFileError
from armtrack.formats.mcap import records as R
from armtrack.formats.mcap.summary import ChunkRange, ChunkRef
from armtrack.formats.mcap.topic_data import TopicData
from armtrack.formats.mcap.topic_decoder import MESSAGE_HEADER, TopicDecoder, decode_messages

#: ``known`` of a topic with no chunk left: every message has been given
ALL = np.iinfo(np.int64).max


class NotIndexedError(Exception):
    """The chunks cannot be streamed (records other than messages inside a chunk, say); read
    the file whole instead."""


@dataclass
class Step:
    """One chunk's worth: its topics' messages, and how far each topic asked for is known whole."""

    pieces: dict[str, TopicData]
    known: dict[str, int]  # topic -> log time (ns) up to which every message has been given


class ChunkStream:
    """The topics ``topics`` of ``channels`` (topic -> reader Channel), from the chunks ``chunks``
    (ChunkRange, as :func:`read_mcap` keeps them with ``keep_chunks``) of the file ``f``.

    defs_for: channel -> message definitions (the reader's ``_defs_for``); fields: topic -> the
    columns a stage needs of it (the header stamp ``t`` always; the others are not decoded), or
    None for all.
    """

    def __init__(self, f, name: str, chunks: list[ChunkRange], channels: dict, topics, defs_for,
                 fields: dict[str, set[str]] | None = None, pick: dict[str, np.ndarray] | None = None):
        self.f = f
        self.name = name
        wanted = {channels[t].id: channels[t] for t in topics if t in channels}
        self.channels = wanted
        self.defs = {cid: defs_for(ch) for cid, ch in wanted.items()}
        self.chunks = sorted((c for c in chunks if set(c.ref.index_offsets) & set(wanted)),
                             key=lambda c: (c.ref.start_time, c.ref.start))
        self.layouts: dict[int, list] = {cid: [] for cid in wanted}
        self.fields = {cid: None if fields is None or ch.topic not in fields else {"t", *fields[ch.topic]}
                       for cid, ch in wanted.items()}
        self.skip: dict[int, frozenset] = {}  # per channel, once its layout is known
        # per channel, the start times of its chunks not yet read (in reading order)
        self.starts = {cid: [c.ref.start_time for c in self.chunks if cid in c.ref.index_offsets]
                       for cid in wanted}
        self.read = {cid: 0 for cid in wanted}
        # pick: topic -> the places (in the topic's order, increasing) of the only messages decoded
        self.pick = {channels[t].id: np.asarray(v, np.int64) for t, v in (pick or {}).items() if t in channels}
        self.given = {cid: 0 for cid in self.pick}  # messages of a picked channel met so far

    def steps(self) -> Iterator[Step]:
        """A Step per chunk read; a topic with no chunk is known whole from the first step."""
        if not self.chunks:
            yield Step({}, {ch.topic: ALL for ch in self.channels.values()})
            return
        for chunk in self.chunks:
            pieces = self._decode(chunk)
            for cid in self.channels:
                if cid in chunk.ref.index_offsets:
                    self.read[cid] += 1
            yield Step(pieces, {ch.topic: self._known(cid) for cid, ch in self.channels.items()})

    def _known(self, cid: int) -> int:
        i, starts = self.read[cid], self.starts[cid]
        return ALL if i >= len(starts) else int(starts[i]) - 1

    def _decode(self, chunk: ChunkRange) -> dict[str, TopicData]:
        from armtrack.formats.mcap.reader import _decompress_chunk

        ref: ChunkRef = chunk.ref
        self.f.seek(ref.start)
        record = self.f.read(ref.length)
        if len(record) != ref.length:
            raise TruncatedFileError(f"{self.name} ends inside the chunk at byte {ref.start}")
        opcode, length = struct.unpack_from("<BQ", record, 0)
        if opcode != R.OP_CHUNK or length != ref.length - R.RECORD_PREFIX_SIZE:
            raise CorruptFileError(f"{self.name}: the summary points at byte {ref.start}, where no chunk is")
        buf = _decompress_chunk(memoryview(record)[R.RECORD_PREFIX_SIZE:], self.name, ref.start)  # no copy
        offs, lens, chan, log_time, stop = R.index_messages(buf)
        if stop != -1:
            raise NotIndexedError(f"the chunk at byte {ref.start} holds records other than messages")
        counts = dict(chunk.counts)
        if self.pick:
            keep = np.ones(len(chan), bool)
            for cid, places in self.pick.items():
                mine = np.flatnonzero(chan == cid)
                first = self.given[cid]
                self.given[cid] += len(mine)
                wanted = places[(places >= first) & (places < first + len(mine))] - first
                keep[mine] = False
                keep[mine[wanted]] = True
                counts[cid] = len(wanted)
            offs, lens, chan, log_time = offs[keep], lens[keep], chan[keep], log_time[keep]
        decoders = {}
        for cid, ch in self.channels.items():
            count = counts.get(cid, 0)
            if not count:
                continue
            d = TopicDecoder(ch.topic, ch.schema.name if ch.schema else "", self.defs[cid], count,
                             self.skip.get(cid, frozenset()))
            d.layouts = self.layouts[cid]  # shared: a shape compiled once serves every chunk
            decoders[cid] = d
        if decoders:
            # a chunk of one channel (a writer's usual) needs no sort to say so
            present = chan[:1] if len(chan) and chan.min() == chan.max() else np.unique(chan)
            for cid in present.tolist():
                if cid in self.channels and cid not in decoders:
                    raise CorruptFileError(f"{self.name}: the chunk at byte {ref.start} holds messages "
                                           f"its message index does not count")
            for cid, d in decoders.items():
                if cid not in self.skip and self.fields[cid] is not None:  # known from the first message
                    sel = np.flatnonzero(chan == cid)[:1]
                    if len(sel):
                        start = int(offs[sel[0]]) + MESSAGE_HEADER
                        layout = d.layouts[d.layout_for(buf[start:int(offs[sel[0]] + lens[sel[0]])].tobytes())]
                        d.skip = self.skip[cid] = frozenset(c.name for c in layout.columns) - self.fields[cid]
            decode_messages(buf, offs, lens, chan, log_time, decoders)
        return {self.channels[cid].topic: d.finish() for cid, d in decoders.items()}
