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

A chunk may hold a topic's samples from much later than the next chunk's (a writer's last flush
spans the whole recording): each topic's samples wait, sorted, until the step's ``known`` says
every sample before them has come (their log time at or below it), and only then join the
topic, in time order.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from armtrack.errors import ArmtrackError
from armtrack.formats.mcap.chunk_stream import ALL
from armtrack.fusion.arm import interpolate_rows, sample_places
from armtrack.metrics import align_to, unit_quaternions
from armtrack.pipeline.engine.read_ahead import read_ahead
from armtrack.pipeline.engine.tracks import SignContinuity, TopicTrack
from armtrack.quaternion import quaternion_normalize

KINDS = ("rows", "quaternion", "slerp")


@dataclass(frozen=True)
class Follow:
    """A topic followed at the clock's stamps: its column ``column`` interpolated as ``kind``
    (:data:`KINDS`); ``prepare``: the piece (TopicData) -> the values (units turned, a
    calibration applied) instead of the column as read; ``finite_rows``: rows with a non-finite
    value left out; ``unwrap``: the values unwrapped along the topic first."""

    topic: str
    column: str
    kind: str = "rows"
    prepare: Callable | None = None
    finite_rows: bool = False
    unwrap: bool = False


@dataclass
class JoinedBlock:
    """The clock's samples ``t`` (k,) int64 ns at places ``index`` (k,) of the clock topic (in
    time order), its columns ``clock``, each follower's values ``values[key]`` at ``t``, and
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
            out = _unwrap(x)
        else:
            out = _unwrap(np.concatenate([self.last_raw[None], x]))[1:] + (self.last_out - self.last_raw)
        self.last_raw, self.last_out = x[-1].copy(), out[-1].copy()
        return out


def _unwrap(x: np.ndarray) -> np.ndarray:
    """np.unwrap(x, axis=0), to the bit; a block with no step of pi or more (the usual) without
    its corrections' arithmetic (np.unwrap adds their zero sum to every row but the first)."""
    if len(x) > 1 and (np.abs(np.diff(x, axis=0)) < np.pi).all():
        out = x.copy()
        out[1:] += 0.0
        return out
    return np.unwrap(x, axis=0)


class _Waiting:
    """One topic's samples that have come but may not yet join it: sorted by stamp, given on in
    time order once every sample before them has come."""

    def __init__(self, topic: str):
        self.topic = topic
        self.t = np.zeros(0, np.int64)
        self.log = np.zeros(0, np.int64)
        self.cols: dict[str, np.ndarray] = {}
        self.last: int | None = None  # the last stamp given on
        self.first: int | None = None

    def push(self, t: np.ndarray, log: np.ndarray, cols: dict[str, np.ndarray]) -> None:
        t, log = np.asarray(t, np.int64), np.asarray(log, np.int64)
        if not len(t):
            return
        later = len(self.t) and t[0] < self.t[-1]
        if len(self.t):
            self.t, self.log = np.concatenate([self.t, t]), np.concatenate([self.log, log])
            self.cols = {k: np.concatenate([self.cols[k], v]) if k in self.cols else v for k, v in cols.items()}
        else:  # nothing waits (the usual step): the piece's own arrays, not copies (none is written to)
            self.t, self.log, self.cols = t, log, dict(cols)
        if later or np.any(np.diff(t) < 0):
            order = np.argsort(self.t, kind="stable")
            self.t, self.log = self.t[order], self.log[order]
            self.cols = {k: v[order] for k, v in self.cols.items()}

    def take(self, known: int) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """The samples, in time order, up to the first whose log time is past ``known``."""
        if known == ALL:
            n = len(self.t)
        else:
            late = np.flatnonzero(self.log > known)
            n = int(late[0]) if len(late) else len(self.t)
        t, cols = self.t[:n], {k: v[:n] for k, v in self.cols.items()}
        self.t, self.log = self.t[n:], self.log[n:]
        self.cols = {k: v[n:] for k, v in self.cols.items()}
        if n:
            _in_order(self.topic, t, self.last)
            self.first = int(t[0]) if self.first is None else self.first
            self.last = int(t[-1])
        return t, cols


def _in_order(topic: str, t: np.ndarray, last: int | None) -> None:
    """A topic's stamps rise: else no value between its samples is defined."""
    full = t if last is None else np.concatenate([[last], t])
    bad = np.flatnonzero(np.diff(full) <= 0)
    if len(bad):
        raise ArmtrackError(f"{topic} holds the stamp {full[bad[0] + 1] / 1e9:.9f} s twice or out of order "
                            f"(after {full[bad[0]] / 1e9:.9f} s); write the topic again with the stage that made it")


class _Follower:
    def __init__(self, follow: Follow):
        self.follow = follow
        self.waiting = _Waiting(follow.topic)
        self.track = TopicTrack(follow.topic)
        self.sign = SignContinuity() if follow.kind == "quaternion" else None
        self.unwrap = _Unwrap() if follow.unwrap else None
        self.strings: dict | None = None  # the first piece's

    def span(self) -> tuple[int | None, int | None]:
        """The first and last stamps joined so far (None, None: none)."""
        return self.waiting.first, self.waiting.last

    def push(self, piece) -> None:
        f = self.follow
        if self.strings is None:
            self.strings = piece.strings
        v = np.asarray(f.prepare(piece) if f.prepare is not None else piece[f.column], float)
        t, log = piece.t, piece.log_time
        if f.finite_rows:
            good = np.isfinite(v.reshape(len(v), -1)).all(axis=1)
            t, log, v = t[good], log[good], v[good]
        self.waiting.push(t, log, {"v": v})

    def settle(self, known: int) -> None:
        """Samples that every one before has come join the track, in order."""
        self.track.known = known
        t, cols = self.waiting.take(known)
        if not len(t):
            return
        v = cols["v"]
        if self.sign is not None:
            v = self.sign.push(v)
        if self.unwrap is not None:
            v = self.unwrap.push(v)
        self.track.push(t, v=v)

    def at(self, t: np.ndarray) -> np.ndarray:
        tr, kind = self.track, self.follow.kind
        if not len(tr.t):
            return np.full((len(t), 4 if kind != "rows" else 1), np.nan)
        v = tr.cols["v"]
        at = sample_places(t, tr.t)
        if at is not None:
            # sampled alike (a simulation's topics): what the interpolation gives at its samples, to the bit
            hit = v[at]
            return unit_quaternions(hit) if kind == "slerp" else quaternion_normalize(hit) if kind == "quaternion" \
                else np.array(hit, float)
        if kind == "slerp":
            return align_to(tr.t, v, t, np.zeros((len(t), 4)))[0]
        flat = v.ndim == 1
        out = interpolate_rows(t, tr.t, v[:, None] if flat else v)
        if kind == "quaternion":
            return quaternion_normalize(out)
        return out[:, 0] if flat else out

    def inside(self, t: np.ndarray) -> np.ndarray:
        first, last = self.span()
        if first is None:
            return np.zeros(len(t), bool)
        return (t >= first) & (t <= last)


class Joined:
    """The clock topic ``clock`` (its columns ``columns``, those it has) and the followers
    ``follows`` (key -> :class:`Follow`; a follower whose topic the source lacks is left out by
    the caller). every: only the clock's samples at places ``index % every == 0`` are given,
    the followers interpolated there alone (a figure's samples: the values are those of every
    sample's join at those places, to the bit)."""

    def __init__(self, clock: str, columns, follows: dict[str, Follow], every: int = 1):
        self.clock = clock
        self.columns = tuple(columns)
        self.every = every
        self.followers = {key: _Follower(f) for key, f in follows.items()}
        self.waiting = _Waiting(clock)
        self.t = np.zeros(0, np.int64)
        self.cols: dict[str, np.ndarray] = {}
        self.given = 0  # clock samples handed on
        self.strings: dict | None = None  # the clock's first piece's

    def span(self) -> tuple[int | None, int | None]:
        return self.waiting.first, self.waiting.last

    def topics(self) -> dict[str, set[str]]:
        """Topic -> the columns read of it."""
        out: dict[str, set[str]] = {self.clock: set(self.columns)}
        for fl in self.followers.values():
            out.setdefault(fl.follow.topic, set()).add(fl.follow.column)
        return out

    def push(self, pieces: dict, known: dict[str, int]) -> JoinedBlock | None:
        p = pieces.get(self.clock)
        if p is not None and len(p):
            if self.strings is None:
                self.strings = p.strings
            self.waiting.push(p.t, p.log_time, {c: p[c] for c in self.columns if c in p.columns})
        for fl in self.followers.values():
            q = pieces.get(fl.follow.topic)
            if q is not None and len(q):
                fl.push(q)
        return self._take(known)

    def finish(self) -> JoinedBlock | None:
        return self._take(None)

    def _take(self, known: dict[str, int] | None) -> JoinedBlock | None:
        def known_of(topic):
            return ALL if known is None else known.get(topic, -1)

        t, cols = self.waiting.take(known_of(self.clock))
        if len(t):
            self.t = np.concatenate([self.t, t]) if len(self.t) else t
            self.cols = {c: np.concatenate([self.cols[c], v]) for c, v in cols.items()} if self.cols else cols
        for fl in self.followers.values():
            fl.settle(known_of(fl.follow.topic))
        if not len(self.t):
            return None
        limit = min((fl.track.covered() for fl in self.followers.values()), default=ALL)
        stop = len(self.t) if limit == ALL else int(np.searchsorted(self.t, limit, side="right"))
        if stop == 0:
            return None
        last = int(self.t[stop - 1])
        index = np.arange(self.given, self.given + stop)
        keep = slice(None) if self.every == 1 else index % self.every == 0
        t = self.t[:stop][keep]
        block = JoinedBlock(t, index[keep], {c: v[:stop][keep] for c, v in self.cols.items()})
        for key, fl in self.followers.items():
            if len(t):
                block.values[key] = fl.at(t)
                block.inside[key] = fl.inside(t)
            fl.track.drop_before(last)
        self.t = self.t[stop:]
        self.cols = {c: v[stop:] for c, v in self.cols.items()}
        self.given += stop
        return block if len(t) else None


def run_pass(src, joins: list) -> None:
    """One pass over ``src`` (:mod:`armtrack.pipeline.engine.source`): the topics ``joins``
    ((Joined, consume(JoinedBlock)) pairs) read, a step ahead on another thread, and each
    Joined's blocks given to its consume."""
    topics = _topics_of(joins)
    for step in read_ahead(src.steps(sorted(topics), topics)):
        for joined, consume in joins:
            b = joined.push(step.pieces, step.known)
            if b is not None:
                consume(b)
    for joined, consume in joins:
        b = joined.finish()
        if b is not None:
            consume(b)


def _topics_of(joins: list) -> dict[str, set[str]]:
    """The topics (and their columns) that ``joins`` read."""
    out: dict[str, set[str]] = {}
    for joined, _ in joins:
        for topic, cols in joined.topics().items():
            out.setdefault(topic, set()).update(cols)
    return out
