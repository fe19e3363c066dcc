"""x-IMU3 data messages, ASCII and binary (armtrack.device.ximu3), parsed as x-io's receiver does.

A numba kernel splits the bytes at LF. A line beginning ``{`` is a command or its
acknowledgement (kept for ``--configure`` to read); any other is a data message: its byte
stuffing is undone (an invalid escape is damage), then an inertial or magnetometer message is
decoded, ASCII (``I,timestamp,gx,gy,gz,ax,ay,az``, ``M,timestamp,x,y,z``, CR LF) or binary
(0xC9 / 0xCD, uint64 timestamp, float32 arguments, exactly 34 / 22 bytes with the LF). A line
that is neither, whose length is wrong or whose numbers do not parse, is a damaged message:
counted, its bytes skipped. Other data messages (quaternion, temperature, ...) are valid and
left out. A line longer than the receiver's 4096-byte buffer is lost as x-io's receiver loses it.
The protocol has no checksum: a flipped bit inside a number that still parses cannot be caught.

``ximu3`` (x-io's package) decodes the same bytes through a file connection: the tests hold this
decoder to it, message for message and value for value.
"""

from __future__ import annotations

import json
import struct

import numpy as np
from numba import njit

from armtrack.device import ximu3 as xi
from armtrack.formats.wire.samples import Samples
from armtrack.kernel_cache import refresh

#: per first byte (ASCII letter and binary id): float arguments, -1 a string message, -2 no message
_ARGUMENTS = np.full(256, -2, np.int64)
for _c, _n in xi.MESSAGE_ARGUMENTS.items():
    _ARGUMENTS[ord(_c)] = _ARGUMENTS[ord(_c) + xi.BINARY] = -1 if _n is None else _n


def stuff(message: bytes) -> bytes:
    """SLIP byte stuffing with END = LF (the x-IMU3's), without the terminating LF."""
    return message.replace(b"\xdb", b"\xdb\xdd").replace(b"\n", b"\xdb\xdc")


def encode_binary(letter: str, t_us, values) -> list[bytes]:
    """Binary messages of one kind: timestamps (n,) us and float32 arguments (n, k), each with its LF."""
    values = np.asarray(values, "<f4")
    ident = bytes([ord(letter) + xi.BINARY])
    raw = [ident + struct.pack("<Q", int(t)) + v.tobytes() for t, v in zip(np.asarray(t_us, np.uint64), values)]
    return [stuff(m) + b"\n" for m in raw]


def encode_ascii(letter: str, t_us, values) -> list[bytes]:
    """ASCII messages, four decimals as the device writes them, CR LF."""
    rows = np.column_stack([np.asarray(t_us, np.int64), np.asarray(values)])
    return [(f"{letter},{int(r[0])}," + ",".join(f"{v:.4f}" for v in r[1:]) + "\r\n").encode() for r in rows]


@njit(cache=True)
def _number(buf, j, stop, integer):
    """(value, index after it, ok) of the decimal number at buf[j:stop]."""
    neg = False
    if j < stop and (buf[j] == 45 or buf[j] == 43):
        neg = buf[j] == 45
        if neg and integer:
            return 0.0, j, False  # a timestamp is unsigned
        j += 1
    mant = 0
    digits = 0
    scale = 0
    while j < stop and 48 <= buf[j] <= 57:
        if digits < 18:
            mant = mant * 10 + (buf[j] - 48)
            digits += 1
        else:
            scale -= 1
        j += 1
    if j < stop and buf[j] == 46 and not integer:
        j += 1
        while j < stop and 48 <= buf[j] <= 57:
            if digits < 18:
                mant = mant * 10 + (buf[j] - 48)
                digits += 1
                scale += 1
            j += 1
    if digits == 0:
        return 0.0, j, False
    if j < stop and (buf[j] == 101 or buf[j] == 69) and not integer:
        j += 1
        eneg = False
        if j < stop and (buf[j] == 45 or buf[j] == 43):
            eneg = buf[j] == 45
            j += 1
        e = 0
        ed = 0
        while j < stop and 48 <= buf[j] <= 57 and ed < 4:
            e = e * 10 + (buf[j] - 48)
            j += 1
            ed += 1
        if ed == 0:
            return 0.0, j, False
        scale += e if eneg else -e
    if scale > 0:
        v = mant / 10.0 ** scale
    else:
        v = mant * 10.0 ** (-scale)
    return (-v if neg else v), j, True


@njit(cache=True)
def _f32(bits):
    a = np.empty(1, np.uint32)
    a[0] = bits
    return np.float64(a.view(np.float32)[0])


@njit(cache=True)
def _scan(buf, args, kind, stamp, vals, commands, stats):
    """Messages in ``buf``; returns (data messages, commands, bytes consumed).
    stats += [damaged, bytes skipped, other messages]."""
    n = buf.size
    msg = np.empty(4096, np.uint8)
    k = 0
    c = 0
    i = 0
    while i < n:
        end = i
        while end < n and buf[end] != 10 and end - i < 4095:
            end += 1
        if end == n:
            break  # no LF yet
        if buf[end] != 10:  # 4096 bytes and no LF: the receiver's buffer overruns
            stats[0] += 1
            stats[1] += end + 1 - i
            i = end + 1
            continue
        length = end + 1 - i  # with the LF
        if buf[i] == 123:  # '{': a command or its acknowledgement
            commands[c, 0] = i
            commands[c, 1] = end
            c += 1
            i = end + 1
            continue
        # undo the byte stuffing over the whole line, LF included (as x-io's receiver does)
        m = 0
        ok = True
        j = i
        while j <= end:
            b = buf[j]
            if b == 0xDB:
                j += 1
                if j > end or (buf[j] != 0xDC and buf[j] != 0xDD):
                    ok = False
                    break
                b = 10 if buf[j] == 0xDC else 0xDB
            msg[m] = b
            m += 1
            j += 1
        first = msg[0]
        nargs = args[first]
        kd = -1  # 0 inertial, 1 magnetometer: the messages recorded
        if ok and first >= 0x80:  # binary: the id, the timestamp, the arguments, LF
            if nargs == -2 or (nargs >= 0 and m != 1 + 8 + 4 * nargs + 1) or (nargs == -1 and m < 10):
                ok = False
            elif first == 0xC9 or first == 0xCD:
                t = np.uint64(0)
                for q in range(8):
                    t |= np.uint64(msg[1 + q]) << np.uint64(8 * q)
                stamp[k] = t
                for a in range(nargs):
                    p = 9 + 4 * a
                    bits = np.uint32(msg[p]) | (np.uint32(msg[p + 1]) << 8) | (np.uint32(msg[p + 2]) << 16) | (
                        np.uint32(msg[p + 3]) << 24)
                    vals[k, a] = _f32(bits)
                kd = 0 if first == 0xC9 else 1
        elif ok and first == 94:  # '^': a message of a multiplexed connection, not this device's data
            pass
        elif ok and nargs != -2 and m >= 2 and msg[1] == 44:  # ASCII: 'X,timestamp,arguments'
            stop = m - 1
            if stop > 0 and msg[stop - 1] == 13:
                stop -= 1
            tv, j2, good = _number(msg, 2, stop, True)
            good = good and j2 < stop and msg[j2] == 44
            a = 0
            while good and a < nargs:  # the arguments; what follows the last is not read
                v, j2, good = _number(msg, j2 + 1, stop, False)
                if good:
                    if a < 6:
                        vals[k, a] = v
                    a += 1
                    good = a == nargs or (j2 < stop and msg[j2] == 44)
            if nargs == -1:
                good = good and j2 + 1 < stop  # a string message: a string
            for q in range(m):  # x-io's decoder reads ASCII as UTF-8: a lone byte above 0x7F is damage
                if msg[q] >= 0x80:
                    good = False
            if not good:
                ok = False
            elif first == 73 or first == 77:
                stamp[k] = np.uint64(tv)
                kd = 0 if first == 73 else 1
        else:
            ok = False
        if ok and kd < 0:
            stats[2] += 1  # another data message: valid, not recorded
        if kd >= 0:
            kind[k] = kd
            k += 1
        if not ok:
            stats[0] += 1
            stats[1] += length
        i = end + 1
    return k, c, i


_NOTHING = (np.zeros(0, np.int8), np.zeros(0, np.uint64), np.zeros((0, 6)))


class XIMU3Parser:
    """Streaming parser of one x-IMU3: feed bytes as they come, get :class:`Samples`.

    module: the id its samples carry (the port's segment). crc_errors counts damaged messages,
    skipped_bytes their bytes (resyncs: the same count); other_messages the valid data messages
    capture does not record; commands the JSON lines the device sent (acknowledgements). A message
    whose stamp jumps away from both its neighbours (more than 1 s) while they agree is left out
    and counted (``implausible``): with no checksum, that is a flipped bit in the stamp, and a
    stamp far ahead would move every stamp after it. Each message is given out with the next feed
    (its neighbour decides), the last one by :meth:`finish`.
    """

    rejected = "damaged messages"
    one_sensor = True

    def __init__(self, module: int = 1):
        self.module = int(module)
        self._tail = b""
        self._inertial = 0  # inertial messages so far (the sequence counts them)
        self.crc_errors = self.skipped_bytes = self.resyncs = 0
        self.other_messages = 0
        self.commands: list[dict] = []
        self._held = _NOTHING  # the last message decoded, not yet given out
        self._last_stamp: int | None = None
        self.implausible = 0  # messages whose stamp jumped away and back

    def decode(self, data: bytes):
        """The messages in the bytes as x-io's receiver reads them: kind (k,) 0 inertial / 1 magnetometer,
        timestamp (k,) uint64 us, arguments (k, 6) (inertial: deg/s, g; magnetometer: a.u. in the first 3)."""
        buf = np.frombuffer(self._tail + bytes(data), np.uint8)
        cap = int(np.count_nonzero(buf == 10)) + 1
        kind, stamp = np.empty(cap, np.int8), np.empty(cap, np.uint64)
        vals = np.zeros((cap, 6))
        commands = np.empty((cap, 2), np.int64)
        stats = np.zeros(3, np.int64)
        k, c, used = _scan(buf, _ARGUMENTS, kind, stamp, vals, commands, stats)
        for start, end in commands[:c]:
            try:
                self.commands.append(json.loads(bytes(buf[start:end + 1]).decode()))
            except (UnicodeDecodeError, ValueError):
                stats[0] += 1
                stats[1] += end + 1 - start
        self._tail = buf[used:].tobytes()
        self.crc_errors += int(stats[0])
        self.resyncs += int(stats[0])
        self.skipped_bytes += int(stats[1])
        self.other_messages += int(stats[2])
        return kind[:k], stamp[:k], vals[:k]

    def feed(self, data: bytes) -> Samples:
        kind, stamp, vals = self.decode(data)
        kind, stamp, vals = (np.concatenate([a, b]) for a, b in zip(self._held, (kind, stamp, vals)))
        # the last message waits for the next: whether its stamp is plausible depends on its neighbours
        self._held = (kind[-1:], stamp[-1:], vals[-1:])
        return self._samples(kind[:-1], stamp[:-1], vals[:-1], stamp[-1:])

    def finish(self) -> Samples:
        held, self._held = self._held, _NOTHING
        return self._samples(*held, np.zeros(0, np.uint64))

    def _plausible(self, stamp: np.ndarray, after: np.ndarray) -> np.ndarray:
        """False for a stamp more than MAX_STAMP_JUMP_US from both the message before it and the one after
        while those two are close: a flipped bit in the stamp, which no checksum catches."""
        t = stamp.astype(np.int64)
        ok = np.ones(len(t), bool)
        if len(t):
            before = np.r_[t[0] if self._last_stamp is None else self._last_stamp, t[:-1]]
            following = np.r_[t[1:], after.astype(np.int64) if len(after) else t[-1:]]
            far = xi.MAX_STAMP_JUMP_US
            ok = ~((np.abs(t - before) > far) & (np.abs(following - t) > far) & (np.abs(following - before) <= far))
            self._last_stamp = int(t[-1])
        return ok

    def _samples(self, kind, stamp, vals, after) -> Samples:
        ok = self._plausible(stamp, after)
        self.implausible += int((~ok).sum())
        kind, stamp, vals = kind[ok], stamp[ok], vals[ok]
        order = np.argsort(stamp, kind="stable")  # the two kinds in time order
        kind, stamp, vals = kind[order], stamp[order], vals[order]
        imu = kind == 0
        n = len(kind)
        seq = self._inertial + np.cumsum(imu) - 1
        self._inertial += int(imu.sum())
        gyro = np.where(imu[:, None], vals[:, 0:3] * xi.GYRO_UNIT, 0.0)
        acc = np.where(imu[:, None], vals[:, 3:6] * xi.ACC_UNIT, 0.0)
        mag = np.where(imu[:, None], 0.0, vals[:, 0:3] * xi.MAG_UNIT)
        return Samples(np.full(n, self.module, np.uint8), (seq % 65536).astype(np.uint16),
                       (stamp % np.uint64(2**32)).astype(np.uint32), imu, ~imu, gyro, acc, mag, np.zeros(n, bool))

    @property
    def pending(self) -> int:
        return len(self._tail)


refresh(globals())  # numba keys its cache on this file alone (armtrack.kernel_cache)
