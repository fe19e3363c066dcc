"""One child frame's transforms out of a ``tf2_msgs/msg/TFMessage`` topic (``/tf``).

A TFMessage holds a varying number of transforms, each naming its frames in strings, so it has
no fixed layout for the bulk decoder. A motion-capture bridge publishes every tracked body on
``/tf``; a reference is one of them, picked by its ``child_frame_id``. One compiled pass walks
the CDR of every message (little-endian, as ROS 2 writes it) and copies out the transforms of
that child frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from armtrack.formats.errors import CorruptFileError
from armtrack.kernel_cache import refresh

#: what the kernel reports per message
_OK, _SHORT, _BIG_ENDIAN = 0, 1, 2


@dataclass(frozen=True)
class Transforms:
    """One child frame's transforms, in message order.

    t: (n,) int64 header stamps, ns; translation: (n, 3) m; rotation: (n, 4) [w, x, y, z]
    (``q_parent<-child``); parent: the header's frame_id of the first (``""`` if none).
    """

    t: np.ndarray
    translation: np.ndarray
    rotation: np.ndarray
    parent: str


def child_frames(data: np.ndarray, offsets: np.ndarray, lengths: np.ndarray) -> dict[str, int]:
    """Every child frame on the topic, with its count of transforms."""
    names: dict[str, int] = {}
    starts, ends, status = _child_names(data, offsets, lengths)
    _check(status, "")
    for s, e in zip(starts.tolist(), ends.tolist()):  # one per transform: for the error message only
        name = bytes(data[s:e]).decode("utf-8", "replace")
        names[name] = names.get(name, 0) + 1
    return names


def transforms_of(data: np.ndarray, offsets: np.ndarray, lengths: np.ndarray, child: str,
                  topic: str = "/tf") -> Transforms:
    """The transforms whose ``child_frame_id`` is ``child``, from a block of TFMessage payloads."""
    want = np.frombuffer(child.encode(), np.uint8)
    t, xyz, q, parent_at, status = _select(data, offsets, lengths, want)
    _check(status, topic)
    parent = ""
    if len(parent_at):
        s, e = parent_at[0]
        parent = bytes(data[s:e]).decode("utf-8", "replace")
    return Transforms(t, xyz, q[:, [3, 0, 1, 2]], parent)


def _check(status: np.ndarray, topic: str) -> None:
    bad = np.flatnonzero(status != _OK)
    if len(bad):
        i = int(bad[0])
        why = ("is big-endian CDR, which ROS 2 does not write" if status[i] == _BIG_ENDIAN
               else "ends inside a transform")
        raise CorruptFileError(f"topic {topic}: TFMessage {i} {why}")


@njit(cache=True)
def _u32(data, p):
    return np.uint32(data[p]) | (np.uint32(data[p + 1]) << 8) | (np.uint32(data[p + 2]) << 16) | \
        (np.uint32(data[p + 3]) << 24)


@njit(cache=True)
def _align(pos, base, n):
    return base + ((pos - base + n - 1) // n) * n


@njit(cache=True)
def _walk(data, off, length, want, collect, t_out, xyz_out, q_out, parent_out, name_out, count):
    """Walk one message; for each transform (of child ``want``, unless ``collect`` is False)
    append its fields at ``count``. Returns (count, status)."""
    end = off + length
    if length < 8:
        return count, 1
    if data[off + 1] != 1:
        return count, 2
    base = off + 4
    p = base
    n = _u32(data, p)
    p += 4
    for _ in range(n):
        p = _align(p, base, 4)
        if p + 12 > end:
            return count, 1
        sec = np.int32(_u32(data, p))
        nsec = _u32(data, p + 4)
        flen = _u32(data, p + 8)
        fstart = p + 12
        p = fstart + flen
        p = _align(p, base, 4)
        if p + 4 > end:
            return count, 1
        clen = _u32(data, p)
        cstart = p + 4
        p = cstart + clen
        p = _align(p, base, 8)
        if p + 56 > end:
            return count, 1
        # the names' lengths count their terminating NUL
        cname_len = clen - 1 if clen > 0 else 0
        match = True
        if collect:
            if cname_len != want.size:
                match = False
            else:
                for j in range(want.size):
                    if data[cstart + j] != want[j]:
                        match = False
                        break
        if match:
            if collect:
                t_out[count] = np.int64(sec) * 1_000_000_000 + np.int64(nsec)
                for j in range(3):
                    xyz_out[count, j] = data[p + 8 * j: p + 8 * j + 8].view(np.float64)[0]
                for j in range(4):
                    q_out[count, j] = data[p + 24 + 8 * j: p + 32 + 8 * j].view(np.float64)[0]
                parent_out[count, 0] = fstart
                parent_out[count, 1] = fstart + (flen - 1 if flen > 0 else 0)
            else:
                name_out[count, 0] = cstart
                name_out[count, 1] = cstart + cname_len
            count += 1
        p += 56
    return count, 0


@njit(cache=True)
def _count(data, offsets, lengths):
    """Transforms in all messages (an upper bound for one child's), for the output arrays."""
    total = 0
    for k in range(offsets.size):
        off = offsets[k]
        if lengths[k] >= 8 and data[off + 1] == 1:
            total += _u32(data, off + 4)
    return total


def _select(data, offsets, lengths, want):
    data = np.ascontiguousarray(data, np.uint8)
    cap = int(_count(data, offsets, lengths)) if len(offsets) else 0
    cap = min(cap, int(np.sum(lengths)) // 60 + 1)  # a transform takes at least 60 bytes
    t = np.empty(cap, np.int64)
    xyz = np.empty((cap, 3))
    q = np.empty((cap, 4))
    parent = np.empty((cap, 2), np.int64)
    names = np.empty((1, 2), np.int64)
    n, status = _select_kernel(data, offsets, lengths, want, t, xyz, q, parent, names)
    return t[:n], xyz[:n], q[:n], parent[:n], status


@njit(cache=True)
def _select_kernel(data, offsets, lengths, want, t, xyz, q, parent, names):
    status = np.zeros(offsets.size, np.int8)
    count = 0
    for k in range(offsets.size):
        count, status[k] = _walk(data, offsets[k], lengths[k], want, True, t, xyz, q, parent, names, count)
    return count, status


@njit(cache=True)
def _names_kernel(data, offsets, lengths, names, want):
    status = np.zeros(offsets.size, np.int8)
    t = np.empty(1, np.int64)
    xyz = np.empty((1, 3))
    q = np.empty((1, 4))
    parent = np.empty((1, 2), np.int64)
    count = 0
    for k in range(offsets.size):
        count, status[k] = _walk(data, offsets[k], lengths[k], want, False, t, xyz, q, parent, names, count)
    return count, status


def _child_names(data, offsets, lengths):
    data = np.ascontiguousarray(data, np.uint8)
    cap = min(int(_count(data, offsets, lengths)) if len(offsets) else 0, int(np.sum(lengths)) // 60 + 1)
    names = np.empty((cap, 2), np.int64)
    n, status = _names_kernel(data, offsets, lengths, names, np.empty(0, np.uint8))
    return names[:n, 0], names[:n, 1], status


refresh(globals())  # numba keys its cache on this file alone (armtrack.kernel_cache)
