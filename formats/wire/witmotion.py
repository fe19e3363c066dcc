"""WitMotion's standard protocol: 11-byte packets ``0x55 TYPE D0..D7 SUM`` (armtrack.device.witmotion).

A numba kernel scans the bytes for packets: a header, a known type and a sum that matches; a
packet whose sum fails is counted (a checksum error) and the scan goes on from its second byte,
so a packet behind damaged bytes is still found; other bytes are skipped and counted (a run of
them is one resync). A packet cut off at the end of the buffer waits for the next feed.

Packets are grouped into samples in numpy: the device sends one packet of each type per output
period in increasing type order, so a type not above the one before starts a new sample. A sample
with an intact acceleration and angular-rate packet is an IMU sample (its magnetic packet, if
intact, its field); a sample that lost one of the two to damage is counted as lost (a gap in the
sequence, which numbers the samples as they come). The standard packets carry no sample time:
``t_us`` is the sample count over the output rate (``rate_hz``); live, capture maps that clock
to the host's arrival times as for any device clock (offset and drift). The time packet (0x50,
milliseconds of the device's clock) is recognised and not used for the stamps; the angles (0x53)
are the device's own estimate, decoded by :func:`decode_packets` but not recorded. An 8-bit sum
lets about one in 256 random headers through: junk on the line can, rarely, pass for a packet.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from armtrack.device import witmotion as wit
from armtrack.formats.wire.samples import Samples, counts_to_samples
from armtrack.device.wire_profile import WireProfile
from armtrack.kernel_cache import refresh

_KNOWN = np.zeros(256, np.bool_)
_KNOWN[list(wit.KNOWN_TYPES)] = True

#: the wire profile of the WitMotion scales (one module per port, id given by the port)
WIRE = WireProfile(wit.GYRO_LSB, wit.ACC_LSB, wit.MAG_LSB, {})


def encode_packets(types, values) -> bytes:
    """Packets of types (n,) and four int16 values each (n, 4), with their sums."""
    values = np.asarray(values)
    n = len(values)
    p = np.zeros((n, wit.PACKET_SIZE), np.uint8)
    p[:, 0] = wit.HEADER
    p[:, 1] = np.asarray(types, np.uint8)
    p[:, 2:10] = np.ascontiguousarray(values, "<i2").view(np.uint8).reshape(n, 8)
    p[:, 10] = (p[:, :10].astype(np.int64).sum(axis=1) & 0xFF).astype(np.uint8)
    return p.tobytes()


@njit(cache=True)
def _scan(buf, known, types, data, stats):
    """Packets in ``buf``; returns (packets, bytes consumed). stats += [sum errors, bytes skipped, resyncs]."""
    n = buf.size
    i = 0
    k = 0
    skipping = False
    while i < n:
        if buf[i] == 0x55:
            if i + 11 > n:
                break  # cut off: wait for more bytes
            if known[buf[i + 1]]:
                s = 0
                for j in range(i, i + 10):
                    s += buf[j]
                if (s & 0xFF) == buf[i + 10]:
                    skipping = False
                    types[k] = buf[i + 1]
                    for j in range(8):
                        data[k, j] = buf[i + 2 + j]
                    k += 1
                    i += 11
                    continue
                stats[0] += 1
        if not skipping:
            stats[2] += 1
            skipping = True
        stats[1] += 1
        i += 1
    return k, i


def scan_packets(buf: np.ndarray):
    """(types (k,) uint8, data (k, 8) uint8, stats [sum errors, skipped, resyncs], bytes used)."""
    cap = buf.size // wit.PACKET_SIZE + 1
    types, data = np.empty(cap, np.uint8), np.empty((cap, 8), np.uint8)
    stats = np.zeros(3, np.int64)
    k, used = _scan(buf, _KNOWN, types, data, stats)
    return types[:k], data[:k], stats, used


def decode_packets(types: np.ndarray, data: np.ndarray) -> dict:
    """Each quantity's packets in SI: {"acceleration": (n, 3) m/s^2, "angular_rate": rad/s, "angles": rad,
    "magnetic": counts, "temperature": degC per 0x51..0x54 packet}."""
    v = np.ascontiguousarray(data).view("<i2").astype(np.float64)
    pick = {"acceleration": (wit.ACCELERATION, wit.ACC_LSB), "angular_rate": (wit.ANGULAR_RATE, wit.GYRO_LSB),
            "angles": (wit.ANGLES, wit.ANGLE_RANGE / wit.FULL_SCALE), "magnetic": (wit.MAGNETIC, wit.MAG_LSB)}
    out = {name: v[types == t, :3] * lsb for name, (t, lsb) in pick.items()}
    out["temperature"] = v[(types >= wit.ACCELERATION) & (types <= wit.MAGNETIC), 3] * wit.TEMPERATURE_LSB
    return out


class WitMotionParser:
    """Streaming parser of one WitMotion sensor: feed bytes as they come, get :class:`Samples`.

    module: the id its samples carry (the port's segment); rate_hz: the output rate the stamps follow.
    crc_errors counts packets whose sum failed; skipped_bytes and resyncs the bytes that were no packet;
    incomplete the samples lost because their acceleration or angular-rate packet was damaged.
    """

    rejected = "checksum errors"
    one_sensor = True

    def __init__(self, module: int = 1, rate_hz: float = wit.DEFAULT_RATE_HZ):
        if rate_hz <= 0:
            raise ValueError("rate_hz must be positive")
        self.module, self.rate_hz = int(module), float(rate_hz)
        self._tail = b""
        self._open_types = np.zeros(0, np.uint8)  # the packets of the sample still coming
        self._open_data = np.zeros((0, 8), np.uint8)
        self._samples = 0  # samples begun so far (the sequence and the clock count them)
        self.crc_errors = self.skipped_bytes = self.resyncs = 0
        self.incomplete = 0

    def feed(self, data: bytes) -> Samples:
        buf = np.frombuffer(self._tail + bytes(data), np.uint8)
        types, packets, stats, used = scan_packets(buf)
        self._tail = buf[used:].tobytes()
        self.crc_errors += int(stats[0])
        self.skipped_bytes += int(stats[1])
        self.resyncs += int(stats[2])
        return self._group(np.concatenate([self._open_types, types]), np.concatenate([self._open_data, packets]),
                           final=False)

    def finish(self) -> Samples:
        """The last sample (it ends with the stream)."""
        return self._group(self._open_types, self._open_data, final=True)

    def _group(self, types: np.ndarray, data: np.ndarray, final: bool) -> Samples:
        # a type not above the one before it begins the next sample
        starts = np.r_[True, types[1:] <= types[:-1]] if len(types) else np.zeros(0, bool)
        group = np.cumsum(starts) - 1
        n_groups = int(group[-1]) + 1 if len(group) else 0
        closed = n_groups if final else max(n_groups - 1, 0)
        keep = group < closed
        self._open_types, self._open_data = types[~keep], data[~keep]
        types, data, group = types[keep], data[keep], group[keep]
        values = np.ascontiguousarray(data).view("<i2").reshape(-1, 4)
        counts = np.zeros((closed, 9), np.int16)
        present = {}
        for t, col in ((wit.ACCELERATION, 0), (wit.ANGULAR_RATE, 3), (wit.MAGNETIC, 6)):
            rows = types == t
            counts[group[rows], col:col + 3] = values[rows, :3]
            present[t] = np.zeros(closed, bool)
            present[t][group[rows]] = True
        imu = present[wit.ACCELERATION] & present[wit.ANGULAR_RATE]
        has_any_data = imu | present[wit.MAGNETIC] | present[wit.ACCELERATION] | present[wit.ANGULAR_RATE]
        self.incomplete += int((has_any_data & ~imu).sum())
        index = self._samples + np.arange(closed)
        self._samples += closed
        rows = imu | present[wit.MAGNETIC]  # a sample that kept nothing to record is left out (a gap)
        t_us = np.rint(index * (1e6 / self.rate_hz)).astype(np.int64) % 2**32
        return counts_to_samples(np.full(int(rows.sum()), self.module), index[rows] % 65536, t_us[rows], imu[rows],
                                 present[wit.MAGNETIC][rows], counts[rows], WIRE)

    @property
    def pending(self) -> int:
        return len(self._tail)


refresh(globals())  # numba keys its cache on this file alone (armtrack.kernel_cache)
