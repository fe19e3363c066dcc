"""Decoding the messages of many topics, chunk by chunk, into whole-topic columns.

Each decoded channel has a :class:`TopicDecoder`, which owns the channel's layouts (one per
message shape seen, see :mod:`.cdr`) and its growing columns. :func:`decode_messages` hands
one run of message records (a decompressed chunk, mostly) to every decoder at once: a
single kernel pass (:func:`.cdr_kernels.decode_run`) copies each message's fields straight
from the chunk into its topic's columns, in file order. Messages whose shape differs from
their topic's current layout come back as exceptions and are decoded here, layout by layout.

Columns whose value never changes (covariances, mostly) are not stored per message: while
they look constant they are decoded into a small scratch block reused from chunk to chunk
and compared with the first message's value; the topic's column is then one read-only
broadcast row. A column that changes gets real storage from that chunk on.
"""

from __future__ import annotations

import numpy as np

from armtrack.formats.mcap.cdr import Layout, compile_layout, template_of
from armtrack.formats.errors import CorruptFileError, LayoutError
from armtrack.formats.mcap.ros2msg import MessageDef, normalize_type_name
from armtrack.formats.mcap.topic_data import TopicData

MESSAGE_HEADER = 22  # channel id, sequence, log time, publish time


class TopicDecoder:
    """One channel's layouts and decoded columns."""

    def __init__(self, topic: str, type_name: str, defs: dict[str, MessageDef], capacity: int | None,
                 skip: frozenset = frozenset()):
        self.topic = topic
        self.skip = skip  # columns not decoded (a stage that needs only some of a type's fields)
        self.type_name = normalize_type_name(type_name)
        self.defs = defs
        self.capacity = capacity  # from the file's statistics; None: grow in parts
        self.layouts: list[Layout] = []
        self.current: int | None = None  # the layout the kernel tries first
        self.constant: dict[str, np.ndarray] = {}
        self.constant_first: dict[str, np.ndarray] = {}  # every candidate's first value
        self.columns: dict[str, np.ndarray] = {}  # capacity mode: the final arrays
        self.log_time: np.ndarray | None = None
        self.parts: list[tuple[np.ndarray, dict[str, np.ndarray]]] = []  # parts mode
        self.scratch: dict[str, np.ndarray] = {}
        self.layout_ids: list[np.ndarray] = []
        self.n = 0
        # set by prepare() for the run in progress
        self._target: dict[str, np.ndarray] = {}
        self._lt: np.ndarray | None = None
        self._base = 0

    # --- layouts --------------------------------------------------------------------------

    def layout_for(self, payload: bytes) -> int:
        """The id of the layout this payload has, compiling it if it is new."""
        for i, lay in enumerate(self.layouts):
            if lay.itemsize == len(payload) and lay.matches(np.frombuffer(payload, np.uint8)[None, :])[0]:
                return i
        template = template_of(self.defs, self.type_name, payload)
        layout = compile_layout(self.defs, self.type_name, template)
        if self.layouts:
            ref = self.layouts[0]
            same = [(c.name, c.kind, ref.dtype[c.paths[0]].shape) for c in ref.columns] == [
                (c.name, c.kind, layout.dtype[c.paths[0]].shape) for c in layout.columns
            ]
            if not same:
                raise LayoutError(
                    f"topic {self.topic}: messages differ in their sequence lengths (e.g. a "
                    f"varying number of joints), which armtrack's bulk decoder does not read; "
                    f"export the topic with the mcap library's ROS 2 decoder instead"
                )
        self.layouts.append(layout)
        return len(self.layouts) - 1

    def _start(self, buf, payload_start: int, length: int) -> None:
        """First message: its layout becomes current, its values the constant candidates."""
        payload = buf[payload_start : payload_start + length].tobytes()
        self.current = self.layout_for(payload)
        layout = self.layouts[self.current]
        first = layout.decode(np.frombuffer(payload, np.uint8)[None, :])
        for c in layout.columns:
            if c.kind != "time" and c.name not in self.skip:  # stamps always change
                self.constant[c.name] = np.array(first[c.name][0])  # a copy; 0-d for scalars
        self.constant_first = dict(self.constant)
        if self.capacity is not None:
            self.log_time = np.empty(self.capacity, np.int64)
            self.columns = {
                name: col for name, col in layout.empty_columns(self.capacity).items()
                if name not in self.constant and name not in self.skip
            }

    # --- one run --------------------------------------------------------------------------

    def prepare(self, k: int, buf, first_payload: int, first_length: int) -> None:
        """Make room for k more messages of this run."""
        if self.current is None:
            self._start(buf, first_payload, first_length)
        layout = self.layouts[self.current]
        if self.capacity is not None and self.n + k > self.capacity:
            self._grow(self.n + k)
        if self.capacity is not None:
            self._target, self._lt, self._base = self.columns, self.log_time, self.n
        else:
            self._target = {name: col for name, col in layout.empty_columns(k).items()
                            if name not in self.constant and name not in self.skip}
            self._lt = np.empty(k, np.int64)
            self._base = 0
            self.parts.append((self._lt, self._target))
        if self.constant and (not self.scratch or len(next(iter(self.scratch.values()))) < k):
            rows = max(k, 4096)
            self.scratch = {name: col for name, col in layout.empty_columns(rows).items()
                            if name in self.constant}

    def _grow(self, needed: int) -> None:
        """The statistics undercounted: enlarge the arrays (a copy; rare)."""
        new = max(needed, int(self.capacity * 1.25) + 1)
        self.log_time = np.concatenate([self.log_time[: self.n], np.empty(new - self.n, np.int64)])
        for name, col in self.columns.items():
            self.columns[name] = np.concatenate([col[: self.n], np.empty((new - self.n,) + col.shape[1:], col.dtype)])
        self.capacity = new

    def decode(self, buf, starts: np.ndarray, lengths: np.ndarray, log_time: np.ndarray) -> None:
        """Decode this run's messages of the channel (payload starts and lengths)."""
        k = len(starts)
        if (lengths < 0).any():
            raise CorruptFileError(f"topic {self.topic}: a message record is shorter than its header")
        self.prepare(k, buf, int(starts[0]), int(lengths[0]))
        self._lt[self._base : self._base + k] = log_time
        layout = self.layouts[self.current]
        fit = lengths == layout.itemsize  # others would be read past their end: exceptions
        local = np.arange(k, dtype=np.int64) if fit.all() else np.flatnonzero(fit)
        ok = layout.decode_checked(buf, starts[local], self._target, self._base + local, self.scratch,
                                   local, tuple(self.constant), convert_stamps=False, skip=self.skip)
        bad = np.union1d(np.flatnonzero(~fit), local[~ok])
        self.finish_run(buf, k, starts[bad], lengths[bad], bad)

    def finish_run(self, buf, k: int, exc_starts: np.ndarray, exc_lengths: np.ndarray, exc_rows: np.ndarray) -> None:
        """After the kernel: decode the exceptions (payload starts and lengths), fix stamps,
        re-check constants."""
        rows_final = self._base + np.arange(k, dtype=np.int64)
        ids = None
        if len(exc_rows):
            ids = np.full(k, self.current, np.int32)
            for start, length, i in zip(exc_starts.tolist(), exc_lengths.tolist(), exc_rows.tolist()):
                lid = self.layout_for(buf[start : start + length].tobytes())
                ok = self.layouts[lid].decode_checked(
                    buf, np.array([start], np.int64), self._target, np.array([self._base + i], np.int64),
                    self.scratch, np.array([i], np.int64), tuple(self.constant), convert_stamps=False,
                    skip=self.skip,
                )
                if not ok[0]:
                    raise CorruptFileError(f"topic {self.topic}: a message does not match its own layout")
                ids[i] = lid
                self.current = lid  # the newest shape is the likeliest next
        for c in self.layouts[0].columns:  # the kernel copied raw (sec, nanosec) pairs
            if c.kind == "time" and c.name not in self.constant and c.name not in self.skip:
                Layout.stamps_to_ns(self._target[c.name], rows_final)
        self._check_constants(k)
        if len(self.layouts) > 1:
            if ids is None:
                ids = np.full(k, self.current, np.int32)
            if not self.layout_ids and self.n:  # until now there was only layout 0
                self.layout_ids.append(np.zeros(self.n, np.int32))
            self.layout_ids.append(ids)
        self.n += k

    def _check_constants(self, k: int) -> None:
        """Drop the candidates that changed in this run, giving them real storage."""
        for name in list(self.constant):
            got = self.scratch[name][:k]
            value = self.constant[name]
            if _same_bytes(got, value):
                continue
            del self.constant[name]
            if self.capacity is not None:
                col = np.empty((self.capacity,) + value.shape, value.dtype)
                col[: self.n] = value
                col[self.n : self.n + k] = got
                self.columns[name] = col
            else:
                self._target[name] = got.copy()

    # --- the end --------------------------------------------------------------------------

    def finish(self):
        if self.capacity is not None:
            log_time = self.log_time[: self.n] if self.log_time is not None else np.zeros(0, np.int64)
        else:
            log_time = np.concatenate([lt for lt, _ in self.parts]) if self.parts else np.zeros(0, np.int64)
        columns: dict[str, np.ndarray] = {}
        order = [c.name for c in self.layouts[0].columns if c.name not in self.skip] if self.layouts else []
        for name in order:
            if name in self.constant:
                # one value for every message: a read-only view, not n copies
                value = self.constant[name]
                columns[name] = np.broadcast_to(value, (self.n,) + value.shape)
            elif self.capacity is not None:
                columns[name] = self.columns[name][: self.n]
            else:
                first = self.constant_first[name] if name in self.constant_first else None
                columns[name] = np.concatenate([
                    part[name] if name in part else np.broadcast_to(first, (len(lt),) + first.shape)
                    for lt, part in self.parts
                ])
        strings: dict[str, object] = {}
        if self.layouts:
            strings = dict(self.layouts[0].strings)
            if len(self.layouts) > 1:
                ids = np.concatenate(self.layout_ids)
                for key in strings:
                    values = [lay.strings[key] for lay in self.layouts]
                    if any(v != values[0] for v in values):
                        strings[key] = np.array(values, dtype=object)[ids]
        return TopicData(self.topic, self.type_name, log_time, columns, strings)


def _same_bytes(rows: np.ndarray, value: np.ndarray) -> bool:
    """Whether every row holds exactly ``value``'s bytes (so NaN equals the same NaN)."""
    width = value.nbytes
    word = next(w for w in (8, 4, 2, 1) if width % w == 0 and rows.itemsize % w == 0)
    kind = {8: np.uint64, 4: np.uint32, 2: np.uint16, 1: np.uint8}[word]
    return bool((rows.reshape(len(rows), -1).view(kind) == value.reshape(1, -1).view(kind)).all())


def decode_messages(buf: np.ndarray, offs: np.ndarray, lens: np.ndarray, chan: np.ndarray,
                    log_time: np.ndarray, decoders: dict[int, TopicDecoder]) -> None:
    """Decode a run of message records (content offsets, lengths, channels) for all decoders.

    One kernel pass per decoded channel: a numba kernel over a tuple of that channel's
    column views runs several times faster than one pass over all channels through a typed
    list of views (whose every access pays reference counting).
    """
    if not decoders or not len(offs):
        return
    several = bool((chan != chan[0]).any())  # a run of one channel needs no selection
    for cid, d in decoders.items():
        sel = np.flatnonzero(chan == cid) if several else (slice(None) if chan[0] == cid else [])
        starts = offs[sel] + MESSAGE_HEADER
        if not len(starts):
            continue
        d.decode(buf, starts, lens[sel] - MESSAGE_HEADER, log_time[sel])
