"""Per-sample errors kept on disk between two steps of a stage (evaluate's offset-free figures).

An offset-free figure needs every error again once the mean error is known. Reading and
interpolating the recording a second time costs as much as the first pass; the errors
themselves are a few numbers a sample (evaluate: 8 bytes per joint angle and 32 per relative
orientation pair; with ten angles and three pairs at 200 Hz, about 125 MB an hour), so they
are written to a temporary file as they are made and read back in order, a block at a time. The file is unlinked from the start (it
goes when closed, or when the process ends however it ends).
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterator

import numpy as np

from armtrack.formats.io_faults import io_fault


class ErrorStore:
    """Float64 blocks under keys, written in order and given back in that order."""

    def __init__(self):
        self._file = None
        self._blocks: list[tuple[object, tuple[int, ...]]] = []  # per block: key, shape

    def put(self, key, values: np.ndarray) -> None:
        values = np.ascontiguousarray(values, float)
        try:
            if self._file is None:
                self._file = tempfile.TemporaryFile(prefix="armtrack-errors-")
            self._file.write(values.tobytes())
        except OSError as e:
            raise io_fault(e, tempfile.gettempdir()) from None
        self._blocks.append((key, values.shape))

    def replay(self) -> Iterator[tuple[object, np.ndarray]]:
        """(key, values) of every block put, in order."""
        if self._file is None:
            return
        try:
            self._file.flush()
            self._file.seek(0)
            for key, shape in self._blocks:
                n = int(np.prod(shape)) * 8
                yield key, np.frombuffer(self._file.read(n), float).reshape(shape)
        except OSError as e:
            raise io_fault(e, tempfile.gettempdir(), writing=False) from None

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None
        self._blocks = []
