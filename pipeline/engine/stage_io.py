"""What every stage does with its input, and what a stage that adds topics does with its output.

A stage reads the topics it needs from an MCAP file or a ROS 2 bag (:func:`read_input`), with
every segment's sensors mapped to armtrack's names (:mod:`armtrack.pipeline.engine.segments`). A stage
that writes a recording keeps the input's chunks (and for stdin, which has no second pass, its
raw messages too), then writes a file with the input's topics carried through and its own
added. The input's chunks are copied as they are, unless the stage rewrites one of the input's
topics (fusing a fused file again, say): then the other topics are copied message by message,
read again from the file. The output records the segment mapping it used, and what reading the
input repaired goes to ``/armtrack/log``.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterable, Iterator

import numpy as np

from armtrack.formats.mcap.log_records import log_record
from armtrack.formats.mcap.writer import McapWriter
from armtrack.formats.output import atomic_output
from armtrack.formats.sources import read_recording
from armtrack.pipeline.engine.segments import (RECORD, SENSOR_TYPES, apply_segments, own_layout, parse_segment_options,
                                        resolve_segments, segments_record)

LOG_TOPIC = "/armtrack/log"
#: metadata that describes the input file itself, not a recording derived from it
NOT_CARRIED = ("rosbag2", RECORD)


def is_stdin(source) -> bool:
    return not isinstance(source, (str, os.PathLike)) or str(source) == "-"


def read_input(source, topics, segments=(), *, required: bool = True, **read_options):
    """The recording with ``topics`` (list, callable or None) and every segment's sensors decoded,
    mapped by ``segments`` (``--segment`` values; empty: found as :func:`resolve_segments` says).

    required: a recording with no IMU to map is an error (else ``rec.segments`` is empty).
    read_options: as :func:`armtrack.formats.sources.read_recording`.
    """
    rec = read_recording(source, topics, types=SENSOR_TYPES, **read_options)
    apply_segments(rec, resolve_segments(rec, parse_segment_options(segments), required=required))
    return rec


def read_stage_input(source, topics, segments=(), *, required: bool = True, hashed: bool = True):
    """:func:`read_input` for a stage that writes a recording: chunks kept, input hashed (unless
    not ``hashed``)."""
    return read_input(source, topics, segments, required=required, raw=is_stdin(source), keep_chunks=True,
                      hash_input=hashed)


@contextlib.contextmanager
def stage_writer(output, source, rec, written: Iterable[str], skip_attachments=()) -> Iterator[McapWriter]:
    """An McapWriter into ``output`` (atomically) that carries ``rec``'s topics through.

    ``written``: the topics the stage writes; input topics of those names are replaced. Add the
    stage's topics, attachments and metadata inside the block; the file is finished at its end.
    """
    written = set(written)
    notes = list(rec.notes)
    log = bool(notes) and LOG_TOPIC not in rec.channels  # else the stage that first read it logged them
    if log:
        written.add(LOG_TOPIC)
    rewrites = written & set(rec.channels)
    mapping = rec.segments
    if rewrites and not is_stdin(source):
        again = read_recording(source, (), raw=True)
        again.sha256 = rec.sha256
        rec = again
    rec.metadata = [(n, v) for n, v in rec.metadata if n not in NOT_CARRIED]
    with atomic_output(output) as f:
        w = McapWriter(f)
        # first: the input's chunks are copied as they are only before any topic is added
        w.copy_recording(rec, skip_topics=rewrites, skip_attachments=skip_attachments)
        if mapping and not own_layout(mapping):
            w.add_metadata(RECORD, segments_record(mapping))
        if log:
            t0 = min((int(d.t[0]) for d in rec.topics.values() if len(d)), default=0)
            w.write_messages(LOG_TOPIC, "rcl_interfaces/msg/Log", [log_record(t0, m, "armtrack") for m in notes],
                             np.full(len(notes), t0, np.int64))
        yield w
        w.finish()
