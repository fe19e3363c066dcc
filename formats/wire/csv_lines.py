"""The CSV line protocol, Arduino style: one line per IMU sample, ``id,seq,t_us,ax,ay,az,gx,gy,gz,mx,my,mz``.

Integers in decimal, counts as in the binary frame (int16), lines ended by ``\\n`` (a ``\\r`` before it
is allowed). A line that does not hold exactly twelve integers in range is rejected and counted
(its bytes are the skipped bytes, each such line one resync); a line cut off at the end of a read
waits for the next. A line has no flag for a new magnetometer sample: it counts as new when the
module's field counts changed (a held field reads the same), so a truly constant field shows as
one sample. The parser is a numba kernel over the bytes, like the binary one, and returns the
same :class:`armtrack.formats.wire.binary.Frames`.
"""

from __future__ import annotations

import io

import numpy as np
from numba import njit

from armtrack.formats.wire.binary import FLAG_MAG_FRESH, Frames
from armtrack.kernel_cache import refresh

FIELDS = 12
_LIMITS = np.array([255, 65535, 2**32 - 1] + [32767] * 9, np.int64)
_LOWER = np.array([0, 0, 0] + [-32768] * 9, np.int64)


def encode_lines(module_id, sequence, t_us, counts) -> bytes:
    """The CSV lines of n samples (vectorized formatting)."""
    n = len(counts)
    table = np.column_stack([np.broadcast_to(np.asarray(module_id, np.int64), n), np.asarray(sequence, np.int64),
                             np.asarray(t_us, np.int64), np.asarray(counts, np.int64)])
    buf = io.StringIO()
    np.savetxt(buf, table, fmt="%d", delimiter=",")
    return buf.getvalue().encode()


@njit(cache=True)
def _parse_lines(buf, lower, upper, module, seq, t_us, counts, stats):
    """Lines in ``buf``; returns (samples, bytes consumed). stats += [bad lines, bytes skipped, resyncs]."""
    n = buf.size
    i = 0
    k = 0
    values = np.empty(FIELDS, np.int64)
    while i < n:
        end = i
        while end < n and buf[end] != 10:
            end += 1
        if end == n:
            break  # no newline yet: the line is cut off
        stop = end - 1 if end > i and buf[end - 1] == 13 else end
        field = 0
        ok = stop > i
        j = i
        while ok and j < stop:
            if field >= FIELDS:
                ok = False
                break
            neg = False
            if buf[j] == 45:  # '-'
                neg = True
                j += 1
            digits = 0
            v = 0
            while j < stop and 48 <= buf[j] <= 57 and digits < 12:
                v = v * 10 + (buf[j] - 48)
                j += 1
                digits += 1
            if digits == 0 or digits == 12:
                ok = False
                break
            v = -v if neg else v
            if v < lower[field] or v > upper[field]:
                ok = False
                break
            values[field] = v
            field += 1
            if j < stop:
                if buf[j] != 44:  # ','
                    ok = False
                    break
                j += 1
                if j == stop:
                    ok = False  # a trailing comma
        if ok and field == FIELDS:
            module[k] = values[0]
            seq[k] = values[1]
            t_us[k] = values[2]
            for c in range(9):
                counts[k, c] = values[3 + c]
            k += 1
        else:
            stats[0] += 1
            stats[1] += end + 1 - i
            stats[2] += 1
        i = end + 1
    return k, i


class LineParser:
    """Streaming CSV parser with the interface of :class:`~armtrack.formats.wire.binary.FrameParser`."""

    def __init__(self):
        self._tail = b""
        self.crc_errors = 0  # bad lines (CSV has no CRC: a line that does not parse)
        self.skipped_bytes = 0
        self.resyncs = 0
        self._last_mag: dict[int, np.ndarray] = {}

    def feed(self, data: bytes) -> Frames:
        buf = np.frombuffer(self._tail + bytes(data), np.uint8)
        cap = int((buf == 10).sum()) + 1
        module, seq = np.empty(cap, np.uint8), np.empty(cap, np.uint16)
        t_us, counts = np.empty(cap, np.uint32), np.empty((cap, 9), np.int16)
        stats = np.zeros(3, np.int64)
        k, used = _parse_lines(buf, _LOWER, _LIMITS, module, seq, t_us, counts, stats)
        self._tail = buf[used:].tobytes()
        self.crc_errors += int(stats[0])
        self.skipped_bytes += int(stats[1])
        self.resyncs += int(stats[2])
        module, seq, t_us, counts = module[:k], seq[:k], t_us[:k], counts[:k]
        flags = np.zeros(k, np.uint8)
        for mid in np.unique(module).tolist():
            sel = np.flatnonzero(module == mid)
            mag = counts[sel, 6:9]
            before = self._last_mag.get(mid)
            prev = np.vstack([before[None, :] if before is not None else mag[:1] - 1, mag[:-1]])
            flags[sel] = np.where((mag != prev).any(axis=1), FLAG_MAG_FRESH, 0)
            self._last_mag[mid] = mag[-1].copy()
        return Frames(module, seq, t_us, flags, counts)

    @property
    def pending(self) -> int:
        return len(self._tail)


refresh(globals())  # numba keys its cache on this file alone (armtrack.kernel_cache)
