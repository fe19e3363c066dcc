"""The serial framings: armtrack's binary frame and CSV lines, WitMotion's standard protocol and the
x-IMU3's messages, each a streaming parser chosen by name (:mod:`armtrack.formats.wire.protocols`)
that yields :class:`~armtrack.formats.wire.samples.Samples` in SI.
"""

from armtrack.formats.wire.binary import FrameParser, Frames, encode_frames
from armtrack.formats.wire.csv_lines import LineParser, encode_lines
from armtrack.formats.wire.protocols import PROTOCOLS, make_parser
from armtrack.formats.wire.samples import Samples
from armtrack.formats.wire.witmotion import WitMotionParser
from armtrack.formats.wire.ximu3 import XIMU3Parser

__all__ = ["FrameParser", "Frames", "encode_frames", "LineParser", "encode_lines", "PROTOCOLS", "make_parser", "Samples",
           "WitMotionParser", "XIMU3Parser"]
