"""A topic's samples held as a stage's blocks come, and the sign of a quaternion topic kept
continuous across them: what the stages that bring several topics to one clock share
(:mod:`armtrack.pipeline.kinematics.feed`, :mod:`.joined`)."""

from __future__ import annotations

import numpy as np

from armtrack.formats.mcap.chunk_stream import ALL
from armtrack.fusion.arm import interpolate_rows


class TopicTrack:
    """One topic's samples, kept from the last one at or before what is still to come."""

    def __init__(self, topic: str | None):
        self.topic = topic
        self.t = np.zeros(0, np.int64)
        self.cols: dict[str, np.ndarray] = {}
        self.known = ALL if topic is None else -1

    def push(self, t: np.ndarray, **cols) -> None:
        if self.cols:
            late = len(t) and len(self.t) and t[0] < self.t[-1]
            self.t = np.concatenate([self.t, t])
            self.cols = {k: np.concatenate([v, cols[k]]) for k, v in self.cols.items()}
            if late:  # a chunk read after one that starts later (a file's last chunk may span it all)
                order = np.argsort(self.t, kind="stable")
                self.t, self.cols = self.t[order], {k: v[order] for k, v in self.cols.items()}
        else:
            self.t, self.cols = np.asarray(t, np.int64), dict(cols)

    def covered(self) -> int:
        """Stamps up to here have their samples on both sides (or the topic has ended): the last
        sample held, where every message up to it has come (the step's ``known``)."""
        if self.topic is None or self.known == ALL:
            return ALL
        return min(int(self.t[-1]), int(self.known)) if len(self.t) else -1

    def at(self, t_new: np.ndarray, name: str) -> np.ndarray:
        """The column ``name`` linearly interpolated at t_new (each component; the ends held)."""
        return interpolate_rows(t_new, self.t, self.cols[name])

    def drop_before(self, stamp: int) -> None:
        """Keep the samples from the last one at or before ``stamp``."""
        j = max(0, int(np.searchsorted(self.t, stamp, side="right")) - 1)
        if j:
            self.t = self.t[j:]
            self.cols = {k: v[j:] for k, v in self.cols.items()}


class SignContinuity:
    """Quaternion rows sign-flipped onto one hemisphere, each near the one before, across
    blocks (:func:`armtrack.quaternion.quaternion_continuous` of the whole recording)."""

    def __init__(self):
        self.last: np.ndarray | None = None  # the last row as given
        self.flipped = False  # whether that row was flipped

    def push(self, q: np.ndarray) -> np.ndarray:
        q = np.array(q, float)
        if not len(q):
            return q
        prev = q[:1] if self.last is None else self.last[None, :]
        neg = np.einsum("ij,ij->i", q, np.concatenate([prev, q[:-1]])) < 0
        if self.last is None:
            neg[0] = False
        flip = (np.cumsum(neg) + self.flipped) % 2 == 1
        self.last, self.flipped = q[-1].copy(), bool(flip[-1])
        q[flip] *= -1
        return q
