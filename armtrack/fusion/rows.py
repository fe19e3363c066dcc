"""Per-sample arrays that travel together through a stream: taken, joined, counted as one."""

from __future__ import annotations

import numpy as np


class Rows:
    """Named arrays of one length (the samples' rows); ``None`` values stay ``None``.

    A stream keeps the samples it has not yet passed on as Rows, joins what comes, and takes
    what it can pass on from the front.
    """

    __slots__ = ("columns",)

    def __init__(self, **columns):
        self.columns = columns
        lengths = {len(v) for v in columns.values() if v is not None}
        if len(lengths) > 1:
            raise ValueError(f"rows of different lengths: { {k: len(v) for k, v in columns.items() if v is not None} }")

    def __len__(self) -> int:
        return next((len(v) for v in self.columns.values() if v is not None), 0)

    def __getitem__(self, name: str):
        return self.columns[name]

    def take(self, a: int, b: int | None = None) -> "Rows":
        """Rows a..b-1 (views)."""
        return Rows(**{k: None if v is None else v[a:b] for k, v in self.columns.items()})

    def join(self, other: "Rows | None") -> "Rows":
        if other is None or not len(other):
            return self
        if not len(self):
            return other
        return Rows(**{k: None if v is None else np.concatenate([v, other.columns[k]]) for k, v in self.columns.items()})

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
