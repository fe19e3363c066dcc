"""The sensor modules' serial framings: armtrack's binary frame and Arduino-style CSV lines.
"""

from armtrack.formats.wire.binary import FrameParser, Frames, encode_frames
from armtrack.formats.wire.csv_lines import LineParser, encode_lines

__all__ = ["FrameParser", "Frames", "encode_frames", "LineParser", "encode_lines"]
