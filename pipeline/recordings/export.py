"""``armtrack export``: one topic as a table, a bag's sensors also by their segment's name.

A topic of the file is exported as it is, in log-time order. From an indexed MCAP file (what
armtrack's stages write) only that topic's chunks are read, a chunk at a time, and the table is
written as they come (:func:`armtrack.formats.mcap.topic_blocks.topic_pieces`,
:func:`armtrack.formats.tables.export.write_blocks`): memory holds a block of the table, not the
recording. stdin, a ROS 2 bag, a file without a summary (one that needs ``armtrack recover``)
and a topic whose table changes shape on the way are read whole, and written by the same writer.

``/<segment>/imu`` and ``/<segment>/mag`` of a recording whose sensors have other names (a ROS 2
bag) are the segment's sensors as every stage sees them: mapped by ``--segment`` or found
(:mod:`armtrack.pipeline.engine.segments`), in SI units and in time order.
"""

from __future__ import annotations

from armtrack.formats.bag.reader import mcap_compression_mode
from armtrack.formats.errors import FormatError
from armtrack.formats.mcap.chunk_stream import NotIndexedError
from armtrack.formats.mcap.topic_blocks import in_log_time_order, read_index, topic_pieces
from armtrack.formats.sources import is_bag_path, read_recording
from armtrack.formats.tables.export import FORMATS, NeedsWholeTopic, write_blocks, write_topic_table
from armtrack.pipeline.engine.stage_io import is_stdin, read_input


def export_file(source, topic: str, fmt: str, output, segment_map=()) -> int:
    """Write ``topic`` of ``source`` as CSV or Parquet; returns the number of rows."""
    if fmt not in FORMATS:
        raise FormatError(f"format {fmt!r} is not one of {', '.join(FORMATS)}")
    if not segment_map:
        rec = _indexed(source, topic)
        if rec is not None:
            try:
                return write_blocks(_streamed(rec, topic), fmt, output)
            except (NeedsWholeTopic, _ReadWhole):
                pass  # nothing was written: the whole read writes it, or says what is wrong
        rec = read_recording(source, [topic], require=False)
        if topic in rec.topics or is_stdin(source):  # stdin has no second pass
            return write_topic_table(in_log_time_order(rec.topic(topic)), fmt, output)
    # not a topic of the file: a segment's sensors, under armtrack's names
    rec = read_input(source, lambda t: t == topic, segment_map, required=False)
    return write_topic_table(rec.topic(topic), fmt, output)


class _ReadWhole(Exception):
    """Reading by chunks met what the whole read handles (or names as the user's error)."""


def _indexed(source, topic: str):
    """The structure of ``source`` where ``topic`` can be read chunk by chunk, else None."""
    if is_stdin(source) or is_bag_path(source):
        return None
    try:
        rec = read_index(source)
    except NotIndexedError:
        return None
    if topic not in rec.channels or mcap_compression_mode(rec) == "message":  # rosbag2's own compression
        return None
    return rec


def _streamed(rec, topic: str):
    try:
        yield from topic_pieces(rec, topic)
    except (NotIndexedError, FormatError, OSError) as e:
        raise _ReadWhole(str(e)) from None
