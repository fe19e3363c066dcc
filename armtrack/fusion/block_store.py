"""Where a stage keeps what it needs again, a block at a time: the block store.

An offline pass (the smoother's) must see every sample more than once: the statistics over the
whole recording first, then the filter forwards, then backwards. What it keeps per sample goes
to a :class:`BlockStore`, in named streams of blocks; each block is a few named arrays (a
block's columns: per-sample arrays of one length, as a rule). A stream is written once, in
order, and read back forwards or backwards as often as needed, a block at a time, so that the
reader holds one block whatever the recording's length.

:class:`MemoryStore` keeps the blocks in memory (tests, short recordings, the whole-recording
calls); ``armtrack.pipeline.engine.spill.DiskStore`` keeps them in temporary files.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from typing import Protocol

import numpy as np


class BlockStore(Protocol):
    """Named streams of blocks of named arrays, written in order, read in either direction."""

    def append(self, stream: str, block: Mapping[str, np.ndarray]) -> None:
        """Add a block at the end of ``stream`` (a new name starts a stream). The store may keep
        the arrays themselves: the caller does not change them afterwards."""

    def blocks(self, stream: str, columns: Sequence[str] | None = None, *,
               reverse: bool = False) -> Iterator[dict[str, np.ndarray]]:
        """The blocks of ``stream`` in the order written (``reverse``: last first), each as a dict
        of the ``columns`` asked for (default: all). Read-only: do not write into them."""

    def count(self, stream: str) -> int:
        """How many blocks ``stream`` holds (0 for a stream never written)."""

    def drop(self, stream: str) -> None:
        """Forget ``stream`` and give back what it held."""

    def close(self) -> None:
        """Forget every stream."""


class MemoryStore:
    """A :class:`BlockStore` in memory: the blocks kept as given."""

    def __init__(self):
        self._streams: dict[str, list[dict[str, np.ndarray]]] = {}

    def append(self, stream: str, block: Mapping[str, np.ndarray]) -> None:
        self._streams.setdefault(stream, []).append(dict(block))

    def blocks(self, stream: str, columns: Sequence[str] | None = None, *,
               reverse: bool = False) -> Iterator[dict[str, np.ndarray]]:
        held = self._streams.get(stream, [])
        for block in (reversed(held) if reverse else held):
            yield dict(block) if columns is None else {name: block[name] for name in columns}

    def count(self, stream: str) -> int:
        return len(self._streams.get(stream, ()))

    def drop(self, stream: str) -> None:
        self._streams.pop(stream, None)

    def close(self) -> None:
        self._streams.clear()

    def __enter__(self) -> "MemoryStore":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
