"""The serial ports of a live capture: one reader per port, each with its protocol's parser.

``--port DEV`` is one port whose frames name their modules (armtrack's receiver of two modules);
``--port SEGMENT=DEV`` is one sensor per port, its samples under that segment, so two sensors on
two ports are one recording (``--port upper_arm=/dev/ttyUSB0 --port forearm=/dev/ttyUSB1``).

A reader notices what a user can get wrong: a port that cannot be opened, a device that went
away, and bytes that arrive but do not decode (a wrong ``--baud`` or ``--protocol``): after
:data:`MISMATCH_S` of bytes and not one sample it says which protocols the bytes do decode as.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace

from armtrack.device.wire_profile import WireProfile
from armtrack.errors import ArmtrackError
from armtrack.formats.wire.protocols import USUAL_BAUD, canonical, identify, make_parser
from armtrack.formats.wire.samples import Samples

#: seconds of bytes without one decoded sample before capture says the protocol or baud is wrong
MISMATCH_S = 2.0
#: a protocol whose stamps follow --rate (WitMotion): after this many seconds of samples, their arrival
#: rate must agree with it to within RATE_TOLERANCE
RATE_CHECK_S = 3.0
RATE_TOLERANCE = 0.2
#: bytes kept from the start of a stream to tell which protocol they are
SNIFF_BYTES = 1 << 14
_SEGMENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


@dataclass(frozen=True)
class PortSpec:
    """A port (a device path, or a recorded file) and the segment it carries (None: the frames' module ids)."""

    path: str
    segment: str | None = None

    @property
    def name(self) -> str:
        return self.path if self.segment is None else f"{self.segment} ({self.path})"


def parse_port_specs(values, what: str = "--port") -> list[PortSpec]:
    """``DEV`` or ``SEGMENT=DEV`` values: one unnamed port, or named ports with distinct segments."""
    specs = []
    for v in values:
        seg, sep, path = v.partition("=")
        if sep and _SEGMENT.match(seg) and path:
            specs.append(PortSpec(path, seg))
        else:
            specs.append(PortSpec(v))
    if len(specs) > 1 and any(s.segment is None for s in specs):
        raise ArmtrackError(f"with several {what} values, name each one's segment: {what} upper_arm=/dev/ttyUSB0 "
                            f"{what} forearm=/dev/ttyUSB1")
    segments = [s.segment for s in specs if s.segment is not None]
    if len(set(segments)) < len(segments):
        raise ArmtrackError(f"{what} names a segment twice ({', '.join(segments)}): one port per segment")
    return specs


def port_wire(specs: list[PortSpec], wire: WireProfile) -> tuple[WireProfile, list[int | None]]:
    """The wire profile whose modules are the ports' segments (ids 1, 2, ...), and each port's id."""
    if all(s.segment is None for s in specs):
        return wire, [None] * len(specs)
    return replace(wire, modules={i + 1: s.segment for i, s in enumerate(specs)}), list(range(1, len(specs) + 1))


def nothing_decoded(where: str, protocol: str, head: bytes, wire: WireProfile, bytes_read: int, rejected: str,
                    damaged: int, baud: int | None = None) -> ArmtrackError:
    """The error for bytes that arrived and never decoded, naming the likely cause."""
    name = canonical(protocol)
    others = [p for p in identify(head, wire) if p != name]
    got = f"{bytes_read} bytes, {damaged} {rejected}"
    if others:
        cause = f"they decode as --protocol {others[0]}: give that"
    elif baud is not None:
        cause = (f"they decode as no protocol, the mark of a wrong --baud (given {baud}; a {name} device usually "
                 f"runs at {USUAL_BAUD[name]})")
    else:
        cause = "they decode as no protocol: check --protocol, and that the bytes were recorded at the device's baud"
    if baud is None:
        return ArmtrackError(f"no valid frame was received: check --protocol and the device profile, and that the "
                             f"device is sending ({where}: {got} as --protocol {name}; {cause})")
    return ArmtrackError(f"bytes arrive on {where} but none decoded as --protocol {name} in {MISMATCH_S:g} s "
                         f"({got}): {cause}")


class PortGone(Exception):
    """The device of a port went away (unplugged, powered off)."""


class PortReader:
    """One serial port: opened at ``baud``, read as bytes arrive, parsed into :class:`Samples`."""

    def __init__(self, spec: PortSpec, baud: int, protocol: str, wire: WireProfile, module: int | None,
                 rate_hz: float | None = None):
        self.spec, self.baud, self.protocol, self.wire = spec, baud, protocol, wire
        self.parser = make_parser(protocol, wire, module, rate_hz)
        self.dev = None
        self.bytes_read = 0
        self.samples = 0
        self.head = bytearray()
        self.first_bytes_at: float | None = None
        self.gone_at: float | None = None  # when the device went away (waiting for it with --reconnect)
        self.tried_at = 0.0  # when capture last tried to open it again
        self.imu_samples = 0
        self.first_sample_at: float | None = None
        self.last_sample_at: float | None = None
        self.gone_why = ""

    def open(self) -> None:
        import serial

        try:
            self.dev = serial.Serial(self.spec.path, self.baud, timeout=0)
        except (serial.SerialException, OSError) as e:
            raise ArmtrackError(f"cannot open {self.spec.path}: {e}; check the cable, the port name "
                                f"(ls /dev/serial/by-id/) and that no other program holds it") from None
        self.gone_at = None

    def fileno(self) -> int:
        return self.dev.fileno()

    def read(self, now: float) -> Samples:
        """What arrived, parsed (raises :class:`PortGone` when the device went away)."""
        import serial

        try:
            chunk = self.dev.read(max(self.dev.in_waiting, 1))
        except (serial.SerialException, OSError) as e:
            raise PortGone(str(e)) from None
        if not chunk:
            return Samples.empty()
        if self.first_bytes_at is None:
            self.first_bytes_at = now
        self.bytes_read += len(chunk)
        if len(self.head) < SNIFF_BYTES:
            self.head += chunk[:SNIFF_BYTES - len(self.head)]
        samples = self.parser.feed(chunk)
        self.samples += len(samples)
        imu = samples.imu_count
        if imu:
            self.imu_samples += imu
            self.first_sample_at = self.first_sample_at or now
            self.last_sample_at = now
        return samples

    def write(self, data: bytes) -> None:
        import serial

        try:
            self.dev.write(data)
            self.dev.flush()
        except (serial.SerialException, OSError) as e:
            raise ArmtrackError(f"cannot write to {self.spec.path} ({e}): is the device plugged in?") from None

    def mismatch(self, now: float) -> ArmtrackError | None:
        """The error when bytes have come for :data:`MISMATCH_S` and not one decoded, or when samples
        arrive at another rate than the one their stamps follow."""
        rate = getattr(self.parser, "rate_hz", None)
        if rate is not None and self.first_sample_at is not None and self.last_sample_at - self.first_sample_at >= RATE_CHECK_S:
            arriving = (self.imu_samples - 1) / (self.last_sample_at - self.first_sample_at)
            self.first_sample_at, self.imu_samples = self.last_sample_at, 1  # the next check, on the next stretch
            if abs(arriving / rate - 1) > RATE_TOLERANCE:
                return ArmtrackError(f"samples arrive on {self.spec.name} at about {arriving:.0f} Hz, but their stamps "
                                     f"follow --rate {rate:g} Hz (a {self.protocol} sample has no time of its own): give "
                                     f"--rate at the device's output rate, or set it with --configure --rate {rate:g}")
        if self.samples or self.first_bytes_at is None or now - self.first_bytes_at < MISMATCH_S:
            return None
        return nothing_decoded(self.spec.name, self.protocol, bytes(self.head), self.wire, self.bytes_read,
                               self.parser.rejected, self.parser.crc_errors, self.baud)

    def gone(self, why: str, now: float) -> None:
        self.close()
        self.gone_at, self.tried_at, self.gone_why = now, now, why

    def close(self) -> None:
        if self.dev is not None:
            self.dev.close()
            self.dev = None
