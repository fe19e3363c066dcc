"""Topics as the files hold them, encoded for the wire: whole columns in, one CDR payload per row out.

The same columns, strings and types a stage gives :meth:`armtrack.formats.mcap.writer.McapWriter.write_topic`,
encoded by the same compiled layouts (:func:`armtrack.formats.mcap.cdr.compile_layout`,
:meth:`~armtrack.formats.mcap.cdr.Layout.encode`), so what the live view shows is, byte for byte,
what a file would hold. A topic's shape (its frame_id, strings and sequence lengths:
:func:`~armtrack.formats.mcap.writer.topic_template`) is fixed for the whole stream: its layout
is compiled once.
"""

from __future__ import annotations

import numpy as np

from armtrack.formats.mcap.cdr import Layout, compile_layout
from armtrack.formats.mcap.cdr_kernels import gather_segments
from armtrack.formats.mcap.ros2msg import normalize_type_name
from armtrack.formats.mcap.schemas import message_defs
from armtrack.formats.mcap.writer import topic_template


class TopicEncoder:
    """Each topic's compiled layout and template row, made at its first block and kept."""

    def __init__(self):
        self.layouts: dict[str, tuple[str, Layout, np.ndarray]] = {}

    def encode(self, topic: str, type_name: str, columns: dict[str, np.ndarray], frame_id: str = "",
               strings: dict | None = None) -> np.ndarray:
        """The rows as (n, itemsize) uint8, one message each."""
        type_name = normalize_type_name(type_name)
        known = self.layouts.get(topic)
        if known is None or known[0] != type_name:
            template = topic_template(type_name, columns, frame_id, strings)
            layout = compile_layout(message_defs(type_name), type_name, template)
            known = self.layouts[topic] = (type_name, layout, layout.template_row())
        _, layout, template = known
        n = len(next(iter(columns.values())))
        # the layout's own copy, row by row, without its search for columns that never change:
        # a live block's few rows gain nothing from it, and it was half of the encoding's time
        out = np.empty((n, layout.itemsize), np.uint8)
        gather_segments(template, n, *layout.segments(), tuple(layout.encode_inputs(columns, n)), out)
        return out
