"""ROS 2 CDR (XCDR1, little endian) for whole topics at once.

Within one topic, messages almost always share their shape: the same ``frame_id``, the same
joint names, the same number of transforms. Given that shape (a *template*), every field sits
at a fixed byte offset, so a topic is a numpy structured array and encoding or decoding it is
one vectorized copy. :class:`Layout` is that compiled shape; :func:`template_of` reads the
shape off one encoded message. :func:`decode_message` and :func:`encode_message` are the
per-message generic codec, used to read templates and for low-rate topics such as logs.

Alignment follows CDR: a primitive of size s is aligned to s (at most 8) relative to the end
of the 4-byte encapsulation header; strings are a uint32 length (with the NUL) and the bytes.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

import numpy as np

from armtrack.formats.mcap import cdr_kernels as K
from armtrack.formats.errors import CorruptFileError, LayoutError, SchemaError
from armtrack.formats.mcap.ros2msg import PRIMITIVES, MessageDef

ENCAPSULATION_CDR_LE = b"\x00\x01\x00\x00"
_TIME_TYPES = ("builtin_interfaces/msg/Time", "builtin_interfaces/msg/Duration")
NS_PER_S = 1_000_000_000

Template = dict  # path -> str (string), int (sequence count) or list[str] (string sequence)


def _align(offset: int, size: int) -> int:
    size = min(size, 8)
    return (offset + size - 1) // size * size


@dataclass(frozen=True)
class Column:
    """How one user-facing column is assembled from wire fields.

    ``kind`` is ``time`` (sec + nanosec -> int64 ns), ``vector`` (x, y, z -> (n, 3)),
    ``quaternion`` (wire x, y, z, w -> (n, 4) scalar-first w, x, y, z, armtrack's convention),
    or ``plain`` (one field, any fixed shape).
    """

    name: str
    kind: str
    paths: tuple[str, ...]


@dataclass
class Layout:
    """The fixed byte layout of one message shape.

    ``dtype`` is a structured dtype over the whole message (``itemsize`` bytes, encapsulation
    header included) whose fields are the numeric wire fields by path; ``constants`` are the
    byte runs every message of this shape repeats (encapsulation, string lengths and bytes,
    sequence counts); ``strings`` holds the string values by path.
    """

    type_name: str
    itemsize: int
    dtype: np.dtype
    constants: list[tuple[int, bytes]]
    strings: dict[str, object]
    columns: list[Column]
    _const_index: np.ndarray = field(repr=False, default=None)
    _const_bytes: np.ndarray = field(repr=False, default=None)
    _segs: tuple | None = field(repr=False, default=None)

    def __post_init__(self) -> None:
        idx = [np.arange(o, o + len(b)) for o, b in self.constants]
        self._const_index = np.concatenate(idx).astype(np.int64) if idx else np.zeros(0, np.int64)
        self._const_bytes = np.frombuffer(b"".join(b for _, b in self.constants), np.uint8)

    def matches(self, rows: np.ndarray) -> np.ndarray:
        """Which rows of an (n, itemsize) uint8 block have exactly this shape's constants."""
        return np.all(rows[:, self._const_index] == self._const_bytes, axis=1)

    def matches_at(self, buf: np.ndarray, starts: np.ndarray) -> np.ndarray:
        """Which messages starting at ``starts`` in ``buf`` have this shape's constants."""
        return K.match_constants(buf, starts, self._const_index, self._const_bytes)

    # Segments: per column, the byte runs (wire offset, offset in the column's row, length).
    def segments_without(self, skip: frozenset):
        """:meth:`segments` less those of the columns in ``skip`` (cached per set)."""
        if not skip:
            return self.segments()
        cache = self.__dict__.setdefault("_segs_without", {})
        if skip not in cache:
            src, col, dst, length = self.segments()
            dropped = [i for i, c in enumerate(self.columns) if c.name in skip]
            keep = ~np.isin(col, dropped)
            cache[skip] = (src[keep], col[keep], dst[keep], length[keep])
        return cache[skip]

    def segments(self):
        if self._segs is None:
            src, col, dst, length = [], [], [], []
            for ci, c in enumerate(self.columns):
                offsets = [self.dtype.fields[p][1] for p in c.paths]
                if c.kind == "quaternion":  # wire x y z w -> column w x y z
                    runs = [(offsets[0], 8, 24), (offsets[3], 0, 8)]
                elif c.kind == "time":  # sec, nanosec: 8 raw bytes, converted afterwards
                    runs = [(offsets[0], 0, 4), (offsets[1], 4, 4)]
                elif c.kind == "vector":
                    runs = [(offsets[0], 0, 8 * len(offsets))]
                else:
                    runs = [(offsets[0], 0, self.dtype.fields[c.paths[0]][0].itemsize)]
                for s_, d_, n_ in runs:
                    src.append(s_)
                    col.append(ci)
                    dst.append(d_)
                    length.append(n_)
            self._segs = tuple(np.array(v, np.int64) for v in (src, col, dst, length))
        return self._segs

    def empty_columns(self, n: int) -> dict[str, np.ndarray]:
        """Uninitialised columns for n messages of this shape."""
        out = {}
        for col in self.columns:
            if col.kind == "time":
                out[col.name] = np.empty(n, np.int64)
            elif col.kind in ("vector", "quaternion"):
                out[col.name] = np.empty((n, len(col.paths)), np.float64)
            else:
                sub = self.dtype.fields[col.paths[0]][0]
                out[col.name] = np.empty((n,) + sub.shape, sub.base)
        return out

    def decode(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        """Decode an (n, itemsize) uint8 block into columns."""
        rows = np.ascontiguousarray(rows)
        out = self.empty_columns(len(rows))
        starts = np.arange(len(rows), dtype=np.int64) * self.itemsize
        self.decode_at(rows.reshape(-1), starts, out, np.arange(len(rows), dtype=np.int64))
        return out

    def decode_checked(self, buf, starts, out_a, rows_a, out_b, rows_b, names_b=(),
                       convert_stamps=True, skip=frozenset()) -> np.ndarray:
        """Decode the messages at ``starts`` that have this shape, in one pass.

        Columns in ``names_b`` go to ``out_b`` at ``rows_b``, the others to ``out_a`` at
        ``rows_a``; columns in ``skip`` are not decoded (the messages are still checked whole).
        Returns which messages matched this layout's constants; the rows of the others hold
        garbage until they are decoded with their own layout.
        """
        if not self.columns:
            return self.matches_at(buf, starts)
        src, col, dst, length = self.segments_without(skip)
        in_b = np.array([c.name in names_b for c in self.columns], np.bool_)
        views = tuple(_SKIPPED if c.name in skip else _bytes_view((out_b if b else out_a)[c.name])
                      for c, b in zip(self.columns, in_b))
        ok = K.decode_checked(buf, starts, rows_a, rows_b, self._const_index, self._const_bytes,
                              src, col, dst, length, in_b[col], views)
        if convert_stamps:
            for c in self.columns:
                if c.kind == "time" and c.name not in names_b:
                    self.stamps_to_ns(out_a[c.name], rows_a)
        return ok

    @staticmethod
    def stamps_to_ns(col: np.ndarray, rows: np.ndarray) -> None:
        """Rows of a time column hold raw (int32 sec, uint32 nanosec): make them int64 ns."""
        if not len(rows):
            return
        lo, hi = int(rows[0]), int(rows[-1]) + 1
        contiguous = hi - lo == len(rows)
        part = col[lo:hi] if contiguous else col[rows]
        raw = part.view(np.uint32).reshape(-1, 2)
        ns = raw[:, 0].view(np.int32).astype(np.int64) * NS_PER_S + raw[:, 1]
        if contiguous:
            col[lo:hi] = ns
        else:
            col[rows] = ns

    def decode_at(self, buf, starts, out: dict[str, np.ndarray], rows: np.ndarray) -> None:
        """Decode the messages at ``starts`` in ``buf`` (all of this shape) into ``out[name][rows]``."""
        ok = self.decode_checked(buf, starts, out, rows, out, rows)
        if not ok.all():
            raise CorruptFileError(f"{(~ok).sum()} messages do not have the {self.type_name} shape asked for")

    def template_row(self) -> np.ndarray:
        """One message's bytes with every constant in place and every field zero."""
        template = np.zeros(self.itemsize, np.uint8)
        template[self._const_index] = self._const_bytes
        return template

    def encode_inputs(self, columns: dict[str, np.ndarray], n: int, stamps: dict | None = None) -> list[np.ndarray]:
        """The columns as (n, row bytes) uint8 views, in segment order, ready to encode.

        Arrays already of the wire dtype and C-contiguous are viewed, not copied; stamps are
        packed to (sec, nanosec) and missing columns are zeros (identity for quaternions).
        ``stamps``: the caller's memo of packed stamps by column name, (array, packed), for
        topics that share one array of stamps (each topic of a block packed it again).
        """
        ins = []
        for name, kind, inner, dtype in self._column_specs():
            shape = (n, *inner)
            value = columns.get(name)
            if value is None:
                value = np.zeros(shape, dtype)
                if kind == "quaternion":  # a zero quaternion is no rotation at all
                    value[:, 0] = 1.0
            else:
                value = np.asarray(value)
                if value.shape != shape:
                    raise ValueError(
                        f"column {name!r} of {self.type_name} must have shape {shape}, "
                        f"not {value.shape}"
                    )
            if kind == "time":
                known = stamps.get(name) if stamps is not None else None
                if known is not None and known[0] is value:
                    value = known[1]
                else:
                    packed = _wire_stamps(value, name)
                    if stamps is not None:
                        stamps[name] = (value, packed)
                    value = packed
            else:
                value = np.ascontiguousarray(value, dtype=dtype)
            ins.append(_bytes_view(value))
        return ins

    def _column_specs(self) -> list[tuple[str, str, tuple, np.dtype]]:
        """Per column: its name, kind, shape after the row axis, and dtype (made once: a live
        view encodes a few rows at a time, where looking these up per call was most of the cost)."""
        specs = self.__dict__.get("_specs")
        if specs is None:
            specs = []
            for c in self.columns:
                inner, dtype = ((), np.dtype(np.int64)) if c.kind == "time" else ((len(c.paths),), np.dtype(np.float64))
                if c.kind == "plain":
                    sub = self.dtype.fields[c.paths[0]][0]
                    inner, dtype = sub.shape, sub.base
                specs.append((c.name, c.kind, inner, dtype))
            self.__dict__["_specs"] = specs
        return specs

    def encode_plan(self, columns: dict[str, np.ndarray], n: int, stamps: dict | None = None):
        """What encoding n messages takes: (template row, segments, column byte views).

        Columns equal in every row (covariances, usually) are folded into the template, so
        only the columns that change are copied per message. ``stamps``: as :meth:`encode_inputs`.
        """
        template = self.template_row()
        inputs = self.encode_inputs(columns, n, stamps)
        src, col, dst, length = self.segments()
        keep = np.ones(len(inputs), bool)
        for ci, view in enumerate(inputs):
            if n and _constant(view):
                for j in np.flatnonzero(col == ci):
                    template[src[j] : src[j] + length[j]] = view[0, dst[j] : dst[j] + length[j]]
                keep[ci] = False
        renumber = np.cumsum(keep) - 1
        seg = keep[col]
        segments = (src[seg], renumber[col[seg]], dst[seg], length[seg])
        return template, segments, [v for v, k in zip(inputs, keep) if k]

    def encode(self, columns: dict[str, np.ndarray], n: int) -> np.ndarray:
        """Encode columns into an (n, itemsize) uint8 block; missing columns stay zero."""
        template, segments, inputs = self.encode_plan(columns, n)
        out = np.empty((n, self.itemsize), np.uint8)
        out[:] = template
        if inputs:
            K.gather_segments(template, n, *segments, tuple(inputs), out)
        return out


def _wire_stamps(value: np.ndarray, name: str) -> np.ndarray:
    """int64 ns stamps (n,) as the wire's (sec, nanosec) pairs, (n, 2) uint32."""
    sec, nanosec = np.divmod(value.astype(np.int64, copy=False), NS_PER_S)
    if len(sec) and (sec.min() < -(2**31) or sec.max() >= 2**31):
        raise ValueError(f"column {name!r}: time out of the int32 seconds range")
    packed = np.empty((len(sec), 2), np.uint32)
    packed[:, 0] = sec.astype(np.int32).view(np.uint32)
    packed[:, 1] = nanosec
    return packed


#: the view a skipped column's place in the kernel's tuple holds (never written)
_SKIPPED = np.zeros((1, 1), np.uint8)


def _constant(view: np.ndarray) -> bool:
    """Every row of the (n, row bytes) ``view`` is its first; a few rows spread over it are looked
    at first, so that a column that changes (most do) is not compared whole."""
    width = next(w for w in (8, 4, 2, 1) if view.shape[1] % w == 0)
    words = view.view(f"<u{width}")  # the same bits, compared a word at a time (8x fewer for doubles)
    probe = words[:: max(1, len(words) // 8)]
    if not (probe == words[0]).all():
        return False
    # each row equals the one before it: one flat comparison, shifted by a row
    flat, k = words.reshape(-1), words.shape[1]
    return bool((flat[k:] == flat[:-k]).all())


def _bytes_view(a: np.ndarray) -> np.ndarray:
    """A C-contiguous array's bytes as (n, row bytes) uint8."""
    row_bytes = a.itemsize * math.prod(a.shape[1:])
    return a.view(np.uint8).reshape(len(a), row_bytes)


def _is_vector(msg: MessageDef) -> str | None:
    names = tuple(f.name for f in msg.fields)
    if not all(f.type == "float64" and f.array_size is None for f in msg.fields):
        return None
    if names == ("x", "y", "z"):
        return "vector"
    if names == ("x", "y", "z", "w"):
        return "quaternion"
    return None


def _column_name(path: str) -> str:
    # The top-level header is what every sample has: call its parts t and frame_id.
    if path in ("header.stamp", "stamp"):
        return "t"
    return path


class _LayoutBuilder:
    def __init__(self, defs: dict[str, MessageDef], template: Template):
        self.defs = defs
        self.template = template
        self.names: list[str] = []
        self.formats: list = []
        self.offsets: list[int] = []
        self.constants: list[tuple[int, bytes]] = [(0, ENCAPSULATION_CDR_LE)]
        self.strings: dict[str, object] = {}
        self.columns: list[Column] = []

    def _field(self, path: str, fmt, offset: int) -> None:
        self.names.append(path)
        self.formats.append(fmt)
        self.offsets.append(4 + offset)

    def _string(self, value: str, off: int) -> int:
        data = value.encode() + b"\x00"
        off = _align(off, 4)
        self.constants.append((4 + off, struct.pack("<I", len(data)) + data))
        return off + 4 + len(data)

    def walk(self, type_name: str, prefix: str, off: int) -> int:
        try:
            msg = self.defs[type_name]
        except KeyError:
            raise SchemaError(f"type {type_name} is not defined in the schema") from None
        for f in msg.fields:
            path = prefix + f.name
            count = f.array_size
            if f.is_sequence:
                value = self.template.get(path, [] if f.is_string else 0)
                count = len(value) if f.is_string else int(value)
                off = _align(off, 4)
                self.constants.append((4 + off, struct.pack("<I", count)))
                off += 4
            if f.is_primitive:
                fmt, size = PRIMITIVES[f.type]
                if count != 0:  # CDR aligns no elements for an empty sequence
                    off = _align(off, size)
                self._field(path, fmt if count is None else (fmt, (count,)), off)
                self.columns.append(Column(_column_name(path), "plain", (path,)))
                off += size * (1 if count is None else count)
            elif f.is_string:
                if count is None:
                    value = self.template.get(path, "")
                    self.strings["frame_id" if path == "header.frame_id" else path] = value
                    off = self._string(value, off)
                else:
                    values = list(self.template.get(path, [""] * count))
                    if len(values) != count:
                        raise LayoutError(f"{path}: {count} strings expected, got {len(values)}")
                    self.strings[path] = values
                    for v in values:
                        off = self._string(v, off)
            elif count is None:
                off = self._nested(f.type, path, off)
            else:
                for i in range(count):
                    off = self._nested(f.type, f"{path}[{i}]", off)
        return off

    def _nested(self, type_name: str, path: str, off: int) -> int:
        sub = self.defs.get(type_name)
        kind = "time" if type_name in _TIME_TYPES else (_is_vector(sub) if sub else None)
        if kind is None:
            return self.walk(type_name, path + ".", off)
        n_before = len(self.columns)
        off = self.walk(type_name, path + ".", off)
        paths = tuple(c.paths[0] for c in self.columns[n_before:])
        del self.columns[n_before:]
        self.columns.append(Column(_column_name(path), kind, paths))
        return off


def compile_layout(defs: dict[str, MessageDef], type_name: str, template: Template) -> Layout:
    """Compile the fixed layout of ``type_name`` messages shaped like ``template``."""
    b = _LayoutBuilder(defs, template)
    end = b.walk(type_name, "", 0)
    itemsize = 4 + end
    dtype = np.dtype(
        {"names": b.names, "formats": b.formats, "offsets": b.offsets, "itemsize": itemsize}
    )
    return Layout(type_name, itemsize, dtype, b.constants, b.strings, b.columns)


# --- the per-message generic codec ------------------------------------------------------


class _Reader:
    def __init__(self, data: bytes):
        if len(data) < 4:
            raise CorruptFileError("a CDR message shorter than its 4-byte header")
        if data[1] not in (0x01, 0x03):  # CDR_LE, PL_CDR_LE
            raise CorruptFileError(
                f"CDR message with encapsulation {data[:2].hex()}: only little-endian CDR is read"
            )
        self.data = data
        self.off = 0

    def take(self, fmt: str, size: int, count: int = 1):
        self.off = _align(self.off, size)
        start = 4 + self.off
        end = start + size * count
        if end > len(self.data):
            raise CorruptFileError("a CDR message ends before its last field")
        self.off += size * count
        if count == 1:
            return np.frombuffer(self.data, fmt, 1, start)[0].item()
        return np.frombuffer(self.data, fmt, count, start).copy()

    def string(self) -> str:
        n = self.take("<u4", 4)
        start = 4 + self.off
        raw = self.data[start : start + n]
        if len(raw) != n:
            raise CorruptFileError("a CDR string runs past the end of its message")
        self.off += n
        return raw.rstrip(b"\x00").decode("utf-8", "replace")


def _read_value(r: _Reader, defs, f, template: Template, path: str):
    count = f.array_size
    if f.is_sequence:
        count = r.take("<u4", 4)
        if not f.is_string:
            template[path] = count
    if f.is_primitive:
        fmt, size = PRIMITIVES[f.type]
        return r.take(fmt, size, 1 if count is None else count) if count != 0 else np.zeros(0, fmt)
    if f.is_string:
        if count is None:
            template[path] = s = r.string()
            return s
        template[path] = values = [r.string() for _ in range(count)]
        return values
    if count is None:
        return _read_message(r, defs, f.type, template, path + ".")
    return [_read_message(r, defs, f.type, template, f"{path}[{i}].") for i in range(count)]


def _read_message(r: _Reader, defs, type_name: str, template: Template, prefix: str) -> dict:
    msg = defs[type_name]
    return {f.name: _read_value(r, defs, f, template, prefix + f.name) for f in msg.fields}


def decode_message(defs: dict[str, MessageDef], type_name: str, data: bytes) -> dict:
    """Decode one message into nested dicts (slow; for templates and low-rate topics)."""
    return _read_message(_Reader(bytes(data)), defs, type_name, {}, "")


def template_of(defs: dict[str, MessageDef], type_name: str, data: bytes) -> Template:
    """The shape (strings and sequence counts) of one encoded message."""
    template: Template = {}
    _read_message(_Reader(bytes(data)), defs, type_name, template, "")
    return template


class _Writer:
    def __init__(self):
        self.buf = bytearray(ENCAPSULATION_CDR_LE)

    def put(self, fmt: str, size: int, value) -> None:
        pad = _align(len(self.buf) - 4, size) - (len(self.buf) - 4)
        self.buf += b"\x00" * pad
        self.buf += np.asarray(value, fmt).tobytes()

    def string(self, s: str) -> None:
        data = s.encode() + b"\x00"
        self.put("<u4", 4, len(data))
        self.buf += data


def _write_message(w: _Writer, defs, type_name: str, value: dict) -> None:
    for f in defs[type_name].fields:
        v = value.get(f.name)
        count = f.array_size
        if f.is_sequence:
            v = [] if v is None else v
            count = len(v)
            w.put("<u4", 4, count)
        if f.is_primitive:
            fmt, size = PRIMITIVES[f.type]
            if count is None:
                w.put(fmt, size, 0 if v is None else v)
            else:
                arr = np.zeros(count, fmt) if v is None else np.asarray(v, fmt)
                if arr.shape != (count,):
                    raise ValueError(f"field {f.name}: {count} values expected")
                if count:
                    w.put(fmt, size, arr)
        elif f.is_string:
            for s in [v or ""] if count is None else (v or [""] * count):
                w.string(s)
        elif count is None:
            _write_message(w, defs, f.type, v or {})
        else:
            items = v or [{}] * count
            for item in items:
                _write_message(w, defs, f.type, item)


def encode_message(defs: dict[str, MessageDef], type_name: str, value: dict) -> bytes:
    """Encode one message from nested dicts (slow; for low-rate topics such as logs)."""
    w = _Writer()
    _write_message(w, defs, type_name, value)
    return bytes(w.buf)
