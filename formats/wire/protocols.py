"""The wire protocols by name: each a streaming parser that turns bytes into :class:`Samples`.

Every parser has ``feed(bytes) -> Samples``, ``finish() -> Samples`` (what the end of the stream
completes), the counters ``crc_errors`` (damaged frames, packets, lines or messages),
``skipped_bytes``, ``resyncs`` and ``pending``, ``rejected`` (what its damage is called) and
``one_sensor`` (True: one sensor per port, whose segment the port names). Capture has one code
path for all of them: the protocol is only the parser it makes.
"""

from __future__ import annotations

import numpy as np

from armtrack.device import witmotion as wit
from armtrack.device.wire_profile import WireProfile
from armtrack.errors import ArmtrackError
from armtrack.formats.wire.binary import FrameParser
from armtrack.formats.wire.csv_lines import LineParser
from armtrack.formats.wire.samples import Samples, frames_to_samples
from armtrack.formats.wire.witmotion import WitMotionParser
from armtrack.formats.wire.ximu3 import XIMU3Parser

#: the names --protocol takes; "binary" is armtrack's own frame under its first name
PROTOCOLS = ("armtrack", "binary", "csv", "witmotion", "ximu3")
ALIASES = {"binary": "armtrack"}
#: the baud rates a device of each protocol usually runs at (for the mismatch message)
USUAL_BAUD = {"armtrack": "921600", "csv": "115200", "witmotion": "9600 (factory) or 115200",
              "ximu3": "115200 (serial header; USB ignores it)"}

#: the protocols whose magnetic field is in a relative unit, written as recorded (the fusion needs
#: only the field's direction and relative strength), and that unit
RELATIVE_FIELD = {"witmotion": "counts (WitMotion states no unit for the serial protocol)",
                  "ximu3": "a.u. (1 a.u. = the ambient field during the device's calibration, about 50 uT)"}


def canonical(protocol: str) -> str:
    name = ALIASES.get(protocol, protocol)
    if name not in PROTOCOLS:
        raise ArmtrackError(f"unknown protocol {protocol!r}; protocols: {', '.join(PROTOCOLS)}")
    return name


class ArmtrackParser:
    """armtrack's frames (binary, or CSV lines) as :class:`Samples`, counts scaled by the wire profile.

    module: None keeps the frames' module ids (a receiver of several modules); an id puts every
    frame under it (a port named by its segment carries one module)."""

    one_sensor = False

    def __init__(self, wire: WireProfile, csv: bool = False, module: int | None = None):
        self._parser = LineParser() if csv else FrameParser()
        self.rejected = "lines that did not parse" if csv else "CRC errors"
        self.wire, self.module = wire, module

    def feed(self, data: bytes) -> Samples:
        frames = self._parser.feed(data)
        if self.module is not None:
            frames.module = np.full(len(frames), self.module, np.uint8)
        return frames_to_samples(frames, self.wire)

    def finish(self) -> Samples:
        return Samples.empty()

    crc_errors = property(lambda self: self._parser.crc_errors)
    skipped_bytes = property(lambda self: self._parser.skipped_bytes)
    resyncs = property(lambda self: self._parser.resyncs)
    pending = property(lambda self: self._parser.pending)


def make_parser(protocol: str, wire: WireProfile, module: int | None = None, rate_hz: float | None = None):
    """The parser of ``protocol``; module: the id of the port's segment (None: the frames' own ids)."""
    name = canonical(protocol)
    if name in ("armtrack", "csv"):
        return ArmtrackParser(wire, csv=name == "csv", module=module)
    if module is None:
        raise ArmtrackError(f"a {name} stream is one sensor: name its segment, e.g. --port forearm=/dev/ttyUSB0 or "
                            f"--from-file forearm=bytes.bin")
    if name == "witmotion":
        return WitMotionParser(module, rate_hz or wit.DEFAULT_RATE_HZ)
    return XIMU3Parser(module)


def identify(data: bytes, wire: WireProfile) -> list[str]:
    """The protocols ``data`` decodes as (most of its bytes in intact samples), best first."""
    found = []
    for name in ("armtrack", "csv", "witmotion", "ximu3"):
        p = make_parser(name, wire, module=1)
        n = len(p.feed(data)) + len(p.finish())
        if n >= 3 and p.skipped_bytes < 0.5 * len(data):
            found.append((p.skipped_bytes, name))
    return [name for _, name in sorted(found)]
