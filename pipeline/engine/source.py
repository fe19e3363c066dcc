"""A recording opened for a stage that streams: its structure now, its topics a step at a time.

A stage asks :func:`run_streamed` to run it on a :class:`Source`. The source is, where it can be,
an indexed MCAP file in armtrack's own layout (what ``simulate``, ``capture``, ``import``,
``calibrate`` and every later stage write): nothing decoded up front, the topics read chunk by
chunk in time order (:class:`~armtrack.formats.mcap.chunk_stream.ChunkStream`), so the stage holds
a few chunks, never the recording. Where the file's index cannot serve (stdin, a ROS 2 bag, a
file without a summary, segments under other names, stamps that reading must repair), the
stage raises :class:`NeedsWholeRecording` before it has written anything, and runs again on the
recording read whole (:class:`WholeSource`), whose topics come as one step. The stage's own code
is the same for both: only where its steps come from differs.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator

import numpy as np

from armtrack.formats.mcap.chunk_stream import ALL, NotIndexedError, Step
from armtrack.formats.mcap.reader import Recording
from armtrack.formats.mcap.reader import _hash_in_background as hash_in_background
from armtrack.formats.mcap.topic_blocks import chunk_steps, read_index, rows
from armtrack.formats.sources import is_bag_path
from armtrack.pipeline.engine.segments import own_layout, resolve_segments
from armtrack.pipeline.engine.stage_io import is_stdin, read_stage_input


class NeedsWholeRecording(Exception):
    """Streaming from the file's index cannot give what the whole recording gives: read it whole."""


class IndexedSource:
    """An indexed MCAP file: ``rec`` holds its channels, counts, metadata, attachments, chunk
    ranges and segments, no message; :meth:`steps` reads the topics asked for."""

    indexed = True

    def __init__(self, rec: Recording, hashing):
        self.rec = rec
        self._hashing = hashing

    def sha256(self) -> str:
        if self._hashing is None:
            raise ValueError("the source was opened with hashed=False")
        return self._hashing.result()

    def names(self):
        """The topics the stage may read."""
        return self.rec.channels

    def count(self, topic: str) -> int:
        return self.rec.message_counts.get(topic, 0)

    def derived(self) -> set[str]:
        """Topics that reading made (a bag's device orientations): none here."""
        return set()

    def steps(self, topics, fields: dict[str, set[str]] | None = None,
              pick: dict[str, np.ndarray] | None = None) -> Iterator[Step]:
        """The Steps of ``topics`` (only their columns ``fields``; only the messages at ``pick``'s
        places, where given), chunk by chunk in time order."""
        try:
            yield from chunk_steps(self.rec, list(topics), fields, pick)
        except NotIndexedError as e:
            raise NeedsWholeRecording(str(e)) from None


class WholeSource:
    """A recording read whole (stdin, a bag, a file that needs repair): its topics in ``rec``,
    mapped to armtrack's names, given as one step."""

    indexed = False

    def __init__(self, rec: Recording):
        self.rec = rec

    def sha256(self) -> str:
        return self.rec.sha256

    def names(self):
        return self.rec.topics

    def count(self, topic: str) -> int:
        return len(self.rec.topics[topic]) if topic in self.rec.topics else 0

    def derived(self) -> set[str]:
        return set(self.rec.topics) - set(self.rec.channels)

    def steps(self, topics, fields: dict[str, set[str]] | None = None,
              pick: dict[str, np.ndarray] | None = None) -> Iterator[Step]:
        topics = list(topics)
        pieces = {t: self.rec.topics[t] if t not in (pick or {}) else rows(self.rec.topics[t], np.asarray(pick[t]))
                  for t in topics if t in self.rec.topics}
        yield Step(pieces, dict.fromkeys(topics, ALL))


def open_indexed(source, segment_map=(), *, required: bool = True, hashed: bool = True) -> IndexedSource:
    """``source`` as an indexed file in armtrack's own layout, its SHA-256 taken on another core
    meanwhile where ``hashed`` (a stage that writes the input's hash into its output's provenance);
    NeedsWholeRecording where it is not one."""
    if segment_map or is_stdin(source) or is_bag_path(source):
        raise NeedsWholeRecording("not a plain indexed MCAP file")
    # on another core while the structure is read; a stage that records no provenance (report,
    # evaluate) spares the file's second read (1.5 GB for an hour's kinematics file)
    hashing = hash_in_background(os.fspath(source)) if hashed else None
    try:
        rec = read_index(source)
    except NotIndexedError as e:  # the whole read names what is wrong, or reads it another way
        raise NeedsWholeRecording(str(e)) from None
    try:
        mapping = resolve_segments(rec, {}, required=required)
    except Exception:  # noqa: BLE001 - the whole read gives the error, or maps from the data
        raise NeedsWholeRecording("segments mapped from the data") from None
    if mapping and not own_layout(mapping):
        raise NeedsWholeRecording("segments under other names")
    rec.segments = mapping
    return IndexedSource(rec, hashing)


def open_whole(source, topics, segment_map=(), *, required: bool = True, hashed: bool = True) -> WholeSource:
    """``source`` read whole: ``topics`` (callable or list) and every segment's sensors decoded,
    its chunks kept for the copy, its bytes hashed where ``hashed``."""
    return WholeSource(read_stage_input(source, topics, segment_map, required=required, hashed=hashed))


def run_streamed(stage: Callable, source, topics, segment_map=(), *, required: bool = True, hashed: bool = True):
    """``stage(src)`` on ``source``'s index, or on the whole recording where the index cannot serve
    (the stage raised :class:`NeedsWholeRecording` before writing anything). hashed: the source's
    SHA-256 is wanted (``src.sha256()``)."""
    try:
        indexed = open_indexed(source, segment_map, required=required, hashed=hashed)
    except NeedsWholeRecording:
        indexed = None
    if indexed is not None:
        try:
            return stage(indexed)
        except NeedsWholeRecording:
            pass  # nothing was written: an output appears only when complete
    return stage(open_whole(source, topics, segment_map, required=required, hashed=hashed))
