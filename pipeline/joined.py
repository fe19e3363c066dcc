"""Several topics brought to one topic's stamps, a block at a time, as a source's steps come.

:class:`Joined` takes a clock topic and the topics that follow it, each with how it is
interpolated at the clock's stamps; fed the steps of :mod:`armtrack.pipeline.engine.source`, it
hands on :class:`JoinedBlock` blocks of the clock's samples that every follower now brackets
(or that lie past a follower's end, once that has come). The values are those the whole
recording gives, to the bit: a follower keeps its samples from the last one at or before the
stamps still to come, and is interpolated on those as on the whole topic:

- ``rows``: each column linearly (:func:`armtrack.fusion.arm.interpolate_rows`), the ends held;
- ``quaternion``: sign-continuous over the whole topic, then normalized lerp
  (:func:`armtrack.quaternion.quaternion_interpolate`), the ends held;
- ``slerp``: :func:`armtrack.metrics.align_to`, NaN outside the topic's span.

A column may be unwrapped (``np.unwrap`` over the whole topic, carried across blocks) before
it is interpolated.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from armtrack.formats.mcap.chunk_stream import ALL
from armtrack.fusion.arm import interpolate_rows
from armtrack.metrics import align_to
from armtrack.pipeline.kinematics.feed import _Sign, _Track
from armtrack.quaternion import quaternion_normalize

KINDS = ("rows", "quaternion", "slerp")


@dataclass(frozen=True)
class Follow:
    """A topic followed at the clock's stamps: its column ``column`` interpolated as ``kind``
    (:data:`KINDS`); ``prepare``: TopicData -> (t, values) (rows already dropped, units turned),
    instead of the column as read; ``unwrap``: the values unwrapped along the topic first."""

    topic: str
    column: str
    kind: str = "rows"
    prepare: Callable | None = None
    unwrap: bool = False
    fields: frozenset = frozenset()  # the columns read (the column's, unless prepare needs others)


@dataclass
class JoinedBlock:
    """The clock's samples ``t`` (k,) int64 ns at places ``index`` (k,) of the clock topic (as
    read), its columns ``clock``, each follower's values ``values[key]`` at ``t``, and
    ``inside[key]``: where ``t`` lies within the follower's span."""

    t: np.ndarray
    index: np.ndarray
    clock: dict[str, np.ndarray]
    values: dict[str, np.ndarray] = field(default_factory=dict)
    inside: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.t)


class _Unwrap:
    """np.unwrap along axis 0 of a topic given in blocks."""

    def __init__(self):
        self.last_raw: np.ndarray | None = None
        self.last_out: np.ndarray | None = None

    def push(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, float)
        if not len(x):
            return x
        if self.last_raw is None:
            out = np.unwrap(x, axis=0)
        else:
            out = np.unwrap(np.concatenate([self.last_raw[None], x]), axis=0)[1:] + (self.last_out - self.last_raw)
        self.last_raw, self.last_out = x[-1].copy(), out[-1].copy()
        return out


class _Follower:
    def __init__(self, follow: Follow):
        self.follow = follow
        self.track = _Track(follow.topic)
        self.sign = _Sign() if follow.kind == "quaternion" else None
        self.unwrap = _Unwrap() if follow.unwrap else None
        self.first: int | None = None
        self.last: int | None = None
        self.strings: dict | None = None  # the first piece's

    def push(self, piece) -> None:
        f = self.follow
        if self.strings is None:
            self.strings = piece.strings
        t, v = f.prepare(piece) if f.prepare is not None else (piece.t, piece[f.column])
        if not len(t):
            return
        v = np.asarray(v, float)
        if self.sign is not None:
            v = self.sign.push(v)
        if self.unwrap is not None:
            v = self.unwrap.push(v)
        self.track.push(np.asarray(t, np.int64), v=v)
        self.first = int(t[0]) if self.first is None else self.first
        self.last = int(t[-1])

    def at(self, t: np.ndarray) -> np.ndarray:
        tr, kind = self.track, self.follow.kind
        if not len(tr.t):
            return np.full((len(t), 4 if kind != "rows" else 1), np.nan)
        v = tr.cols["v"]
        if kind == "slerp":
            return align_to(tr.t, v, t, np.zeros((len(t), 4)))[0]
        flat = v.ndim == 1
        out = interpolate_rows(t, tr.t, v[:, None] if flat else v)
        if kind == "quaternion":
            return quaternion_normalize(out)
        return out[:, 0] if flat else out

    def inside(self, t: np.ndarray) -> np.ndarray:
        if self.first is None:
            return np.zeros(len(t), bool)
        return (t >= self.first) & (t <= self.last)


class Joined:
    """The clock topic ``clock`` (its columns ``columns``) and the followers ``follows`` (key ->
    :class:`Follow`; a follower whose topic the source lacks is left out by the caller)."""

    def __init__(self, clock: str, columns, follows: dict[str, Follow]):
        self.clock = clock
        self.columns = tuple(columns)
        self.followers = {key: _Follower(f) for key, f in follows.items()}
        self.t = np.zeros(0, np.int64)
        self.cols: dict[str, np.ndarray] = {}
        self.given = 0  # clock samples handed on
        self.strings: dict | None = None  # the clock's first piece's
        self.first: int | None = None  # the clock's first and last stamps so far
        self.last: int | None = None

    def topics(self) -> dict[str, set[str]]:
        """Topic -> the columns read of it."""
        out: dict[str, set[str]] = {self.clock: set(self.columns)}
        for fl in self.followers.values():
            f = fl.follow
            out.setdefault(f.topic, set()).update(f.fields or {f.column})
        return out

    def push(self, pieces: dict, known: dict[str, int]) -> JoinedBlock | None:
        p = pieces.get(self.clock)
        if p is not None and len(p):
            if self.strings is None:
                self.strings, self.first = p.strings, int(p.t[0])
            self.last = int(p.t[-1])
            new = {c: p[c] for c in self.columns if c in p.columns}
            if len(self.t):
                self.t = np.concatenate([self.t, p.t])
                self.cols = {c: np.concatenate([self.cols[c], new[c]]) for c in self.columns}
            else:
                self.t, self.cols = np.asarray(p.t, np.int64), new
        for fl in self.followers.values():
            q = pieces.get(fl.follow.topic)
            if q is not None and len(q):
                fl.push(q)
            fl.track.known = known.get(fl.follow.topic, fl.track.known)
        return self._take(final=False)

    def finish(self) -> JoinedBlock | None:
        for fl in self.followers.values():
            fl.track.known = ALL
        return self._take(final=True)

    def _take(self, final: bool) -> JoinedBlock | None:
        if not len(self.t):
            return None
        limit = ALL if final else min((fl.track.covered() for fl in self.followers.values()), default=ALL)
        stop = len(self.t) if limit == ALL else int(np.searchsorted(self.t, limit, side="right"))
        if stop == 0:
            return None
        t = self.t[:stop]
        block = JoinedBlock(t, np.arange(self.given, self.given + stop), {c: v[:stop] for c, v in self.cols.items()})
        for key, fl in self.followers.items():
            block.values[key] = fl.at(t)
            block.inside[key] = fl.inside(t)
            fl.track.drop_before(int(t[-1]))
        self.t = self.t[stop:]
        self.cols = {c: v[stop:] for c, v in self.cols.items()}
        self.given += stop
        return block


def run_joined(steps, joins: list) -> None:
    """Feed every step of ``steps`` to each of ``joins``: (Joined, consume(JoinedBlock)) pairs."""
    for step in steps:
        for joined, consume in joins:
            b = joined.push(step.pieces, step.known)
            if b is not None:
                consume(b)
    for joined, consume in joins:
        b = joined.finish()
        if b is not None:
            consume(b)


def topics_of(joins: list) -> dict[str, set[str]]:
    """The topics (and their columns) that ``joins`` read."""
    out: dict[str, set[str]] = {}
    for joined, _ in joins:
        for topic, cols in joined.topics().items():
            out.setdefault(topic, set()).update(cols)
    return out
