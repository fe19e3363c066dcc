"""``armtrack export``: one topic as a table, a bag's sensors also by their segment's name.

A topic of the file is exported as it is. ``/<segment>/imu`` and ``/<segment>/mag`` of a
recording whose sensors have other names (a ROS 2 bag) are the segment's sensors as every stage
sees them: mapped by ``--segment`` or found (:mod:`armtrack.pipeline.segments`), in SI units and
in time order.
"""

from __future__ import annotations

from armtrack.formats.errors import FormatError
from armtrack.formats.sources import read_recording
from armtrack.formats.tables.export import FORMATS, write_topic_table
from armtrack.pipeline.stage_io import is_stdin, read_input


def export_file(source, topic: str, fmt: str, output, segment_map=()) -> int:
    """Write ``topic`` of ``source`` as CSV or Parquet; returns the number of rows."""
    if fmt not in FORMATS:
        raise FormatError(f"format {fmt!r} is not one of {', '.join(FORMATS)}")
    if not segment_map:
        rec = read_recording(source, [topic], require=False)
        if topic in rec.topics or is_stdin(source):  # stdin has no second pass
            return write_topic_table(rec.topic(topic), fmt, output)
    # not a topic of the file: a segment's sensors, under armtrack's names
    rec = read_input(source, lambda t: t == topic, segment_map, required=False)
    return write_topic_table(rec.topic(topic), fmt, output)
