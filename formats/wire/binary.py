"""The armtrack binary frame: what a sensor module sends, and a resynchronising parser for it.

One frame per IMU sample, little-endian (docs/wire.md)::

    offset  size  field
    0       2     sync 0xA5 0x5A
    2       1     length = 26, the bytes from module id through the counts
    3       1     module id (the device profile maps ids to segments)
    4       2     sequence number, uint16, +1 per frame of a module (wraps)
    6       4     device time, microseconds, uint32 (wraps after 71.6 min)
    10      1     flags: bit 0 the magnetometer counts are a new sample
    11      18    counts, int16: ax ay az gx gy gz mx my mz
    29      2     CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) of bytes 2..28

The parser is a numba kernel over a byte buffer: it finds the sync bytes, checks the length and
the CRC, and writes the fields of every good frame into column arrays. Bytes that are no frame
are skipped and counted (a resync is one run of skipped bytes); a frame whose CRC fails is
counted and skipped from its second byte, so a frame hidden behind corrupt bytes is still
found. A frame cut off at the end of the buffer is left for the next call (streaming).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from armtrack.kernel_cache import refresh

SYNC = (0xA5, 0x5A)
PAYLOAD = 26
FRAME_SIZE = 2 + 1 + PAYLOAD + 2  # 31
FLAG_MAG_FRESH = 1


def _crc_table() -> np.ndarray:
    table = np.zeros(256, np.uint16)
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
        table[byte] = crc & 0xFFFF
    return table


CRC_TABLE = _crc_table()
#: the table as the parsing kernel takes it (made once: a live capture parses a few frames per read)
_CRC_TABLE_I8 = CRC_TABLE.astype(np.int64)


def crc16_ccitt(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (the check value of b"123456789" is 0x29B1)."""
    crc = 0xFFFF
    for b in data:
        crc = ((crc << 8) & 0xFFFF) ^ int(CRC_TABLE[((crc >> 8) ^ b) & 0xFF])
    return crc


def crc16_rows(rows: np.ndarray) -> np.ndarray:
    """CRC-16/CCITT-FALSE of each row of a (n, k) uint8 array: vectorized over rows."""
    crc = np.full(rows.shape[0], 0xFFFF, np.uint32)
    for j in range(rows.shape[1]):
        crc = ((crc << 8) & 0xFFFF) ^ CRC_TABLE[((crc >> 8) ^ rows[:, j]) & 0xFF].astype(np.uint32)
    return crc.astype(np.uint16)


def encode_frames(module_id, sequence, t_us, flags, counts) -> bytes:
    """The frames of n samples: module_id, sequence, t_us, flags (n,), counts (n, 9) int16."""
    counts = np.asarray(counts)
    n = len(counts)
    frame = np.zeros((n, FRAME_SIZE), np.uint8)
    frame[:, 0], frame[:, 1], frame[:, 2] = SYNC[0], SYNC[1], PAYLOAD
    frame[:, 3] = np.broadcast_to(np.asarray(module_id, np.uint8), n)
    frame[:, 4:6] = np.asarray(sequence, "<u2").reshape(n, 1).view(np.uint8)
    frame[:, 6:10] = np.asarray(t_us, "<u4").reshape(n, 1).view(np.uint8)
    frame[:, 10] = np.broadcast_to(np.asarray(flags, np.uint8), n)
    frame[:, 11:29] = np.ascontiguousarray(counts, "<i2").view(np.uint8).reshape(n, 18)
    frame[:, 29:31] = crc16_rows(frame[:, 2:29]).astype("<u2").reshape(n, 1).view(np.uint8)
    return frame.tobytes()


@njit(cache=True)
def _parse(buf, table, module, seq, t_us, flags, counts, stats):
    """Frames in ``buf``; returns (frames, bytes consumed). stats += [crc errors, bytes skipped, resyncs]."""
    n = buf.size
    i = 0
    k = 0
    skipping = False
    while i + 1 < n:
        if buf[i] == 0xA5 and buf[i + 1] == 0x5A:
            if i + FRAME_SIZE > n:
                break  # a frame cut off: wait for more bytes
            if buf[i + 2] == PAYLOAD:
                crc = 0xFFFF
                for j in range(i + 2, i + 29):
                    crc = ((crc << 8) & 0xFFFF) ^ table[((crc >> 8) ^ buf[j]) & 0xFF]
                if crc == (buf[i + 29] | (buf[i + 30] << 8)):
                    skipping = False
                    module[k] = buf[i + 3]
                    seq[k] = buf[i + 4] | (buf[i + 5] << 8)
                    t_us[k] = (np.uint32(buf[i + 6]) | (np.uint32(buf[i + 7]) << 8) | (np.uint32(buf[i + 8]) << 16)
                               | (np.uint32(buf[i + 9]) << 24))
                    flags[k] = buf[i + 10]
                    for c in range(9):
                        v = buf[i + 11 + 2 * c] | (buf[i + 12 + 2 * c] << 8)
                        counts[k, c] = v - 65536 if v >= 32768 else v
                    k += 1
                    i += FRAME_SIZE
                    continue
                stats[0] += 1  # a frame's shape, but its CRC fails
        # no frame starts here: skip one byte (a run of skipped bytes is one resync)
        if not skipping:
            stats[2] += 1
            skipping = True
        stats[1] += 1
        i += 1
    if i + 1 == n and buf[i] != 0xA5:  # a last lone byte that cannot start a frame
        if not skipping:
            stats[2] += 1
        stats[1] += 1
        i += 1
    return k, i


@dataclass
class Frames:
    """Parsed frames, columns: module (n,) uint8, sequence (n,) uint16, t_us (n,) uint32, flags (n,)
    uint8, counts (n, 9) int16."""

    module: np.ndarray
    sequence: np.ndarray
    t_us: np.ndarray
    flags: np.ndarray
    counts: np.ndarray

    def __len__(self) -> int:
        return len(self.module)

    @classmethod
    def concatenate(cls, parts: list["Frames"]) -> "Frames":
        if not parts:
            return cls(np.zeros(0, np.uint8), np.zeros(0, np.uint16), np.zeros(0, np.uint32), np.zeros(0, np.uint8),
                       np.zeros((0, 9), np.int16))
        return cls(*(np.concatenate([getattr(p, f) for p in parts]) for f in ("module", "sequence", "t_us", "flags", "counts")))


class FrameParser:
    """Streaming parser: feed bytes as they come; it keeps a cut-off frame for the next feed.

    crc_errors, skipped_bytes and resyncs count what was rejected so far.
    """

    def __init__(self):
        self._tail = b""
        self.crc_errors = 0
        self.skipped_bytes = 0
        self.resyncs = 0

    def feed(self, data: bytes) -> Frames:
        buf = np.frombuffer(self._tail + bytes(data), np.uint8)
        cap = buf.size // FRAME_SIZE + 1
        out = Frames(np.empty(cap, np.uint8), np.empty(cap, np.uint16), np.empty(cap, np.uint32),
                     np.empty(cap, np.uint8), np.empty((cap, 9), np.int16))
        stats = np.zeros(3, np.int64)
        k, used = _parse(buf, _CRC_TABLE_I8, out.module, out.sequence, out.t_us, out.flags, out.counts, stats)
        self._tail = buf[used:].tobytes()
        self.crc_errors += int(stats[0])
        self.skipped_bytes += int(stats[1])
        self.resyncs += int(stats[2])
        return Frames(out.module[:k], out.sequence[:k], out.t_us[:k], out.flags[:k], out.counts[:k])

    @property
    def pending(self) -> int:
        """Bytes kept for the next feed (a frame not yet complete)."""
        return len(self._tail)


refresh(globals())  # numba keys its cache on this file alone (armtrack.kernel_cache)
