"""Per-sample arrays that travel together through a stream: taken, joined, counted as one."""

from __future__ import annotations

import numpy as np


class Rows:
    """Named arrays of one length (the samples' rows); ``None`` values stay ``None``.

    A stream keeps the samples it has not yet passed on as Rows, joins what comes, and takes
    what it can pass on from the front.
    """

    __slots__ = ("columns", "_n")

    def __init__(self, **columns):
        lengths = {len(v) for v in columns.values() if v is not None}
        if len(lengths) > 1:
            raise ValueError(f"rows of different lengths: { {k: len(v) for k, v in columns.items() if v is not None} }")
        self.columns = columns
        self._n = lengths.pop() if lengths else 0

    @classmethod
    def _of(cls, columns: dict, n: int) -> "Rows":
        """Rows of columns known to be ``n`` long (taken or joined from Rows): not checked again,
        since a live view takes and joins a few rows at every push."""
        rows = cls.__new__(cls)
        rows.columns, rows._n = columns, n
        return rows

    def __len__(self) -> int:
        return self._n

    def __getitem__(self, name: str):
        return self.columns[name]

    def take(self, a: int, b: int | None = None) -> "Rows":
        """Rows a..b-1 (views; these rows themselves when that is all of them)."""
        if a == 0 and (b is None or b >= self._n):
            return self
        return Rows._of({k: None if v is None else v[a:b] for k, v in self.columns.items()}, len(range(self._n)[a:b]))

    def join(self, other: "Rows | None") -> "Rows":
        if other is None or not len(other):
            return self
        if not len(self):
            return other
        return Rows._of({k: None if v is None else np.concatenate((v, other.columns[k])) for k, v in self.columns.items()},
                        self._n + other._n)

    @staticmethod
    def joined(parts: "list[Rows | None]") -> "Rows | None":
        """Consecutive rows as one (None for none)."""
        parts = [p for p in parts if p is not None]
        if not parts:
            return None
        out = parts[0]
        for p in parts[1:]:
            out = out.join(p)
        return out

    def with_columns(self, **columns) -> "Rows":
        return Rows(**{**self.columns, **columns})
