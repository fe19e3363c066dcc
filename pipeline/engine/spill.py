"""Blocks kept on disk for a stage's second pass: the smoother's block store in temporary files.

:class:`DiskStore` is a :class:`armtrack.fusion.block_store.BlockStore`: each stream is one
file in a temporary folder that it makes inside the folder the caller names (the output's, so
that the spill lands on the disk the user chose for the output), written as its blocks come
(each column's bytes after the other's) and read back forwards or backwards a block at a time,
only the columns asked for. It holds in memory an index of a few dozen bytes per block.

The folder and everything in it go when the store is closed: on leaving its ``with`` block,
also on an error or Ctrl-C, and, should a store be left open, when it is collected or the
interpreter exits. A write that the disk refuses (full, a quota, a failing medium) closes the
store, so that nothing is left behind, and raises an
:class:`~armtrack.formats.io_faults.IoFaultError` naming the folder and the bytes needed.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import threading
import weakref
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from armtrack.formats.io_faults import IoFaultError, describe, io_fault

#: the temporary folder's name starts so (hidden: an `ls` of the output's folder does not show it)
PREFIX = ".armtrack-spill-"


@dataclass
class _Stream:
    """One stream's file and index: per block, each column's (offset, dtype, shape)."""

    path: str
    file: object
    size: int = 0
    blocks: list[dict[str, tuple[int, str, tuple[int, ...]]]] = field(default_factory=list)


def _megabytes(n: int) -> str:
    return f"{n / 1e6:,.1f} MB"


class DiskStore:
    """A block store in temporary files under ``folder`` (see the module docstring).

    expected_bytes: how much the caller expects to write in all (e.g.
    :func:`armtrack.fusion.smoother_stream.bytes_per_sample` times the samples), for the message
    of a full disk; what: what the files are, in that message.
    """

    def __init__(self, folder, *, expected_bytes: int | None = None, what: str = "the smoother's spill files"):
        self.folder = os.fspath(folder) or "."
        self.expected_bytes = expected_bytes
        self.what = what
        self.written = 0  # bytes written in all
        self.held = 0  # bytes in the files now
        self.peak = 0  # the most they held, bytes
        self._made = 0  # streams made so far (each file's number)
        self._streams: dict[str, _Stream] = {}
        self._lock = threading.Lock()
        try:
            self.path = tempfile.mkdtemp(prefix=PREFIX, dir=self.folder)
        except OSError as e:
            raise io_fault(e, self.folder) from None
        self._cleanup = weakref.finalize(self, _remove, self.path, self._streams)

    # --- BlockStore ----------------------------------------------------------------------------

    def append(self, stream: str, block: Mapping[str, np.ndarray]) -> None:
        s = self._stream(stream)
        arrays = {name: np.ascontiguousarray(v) for name, v in block.items()}
        block_bytes = sum(v.nbytes for v in arrays.values())
        index = {}
        for name, v in arrays.items():
            index[name] = (s.size, v.dtype.str, v.shape)
            self._write(s, memoryview(v.reshape(-1).view(np.uint8)), block_bytes)
        s.blocks.append(index)

    def blocks(self, stream: str, columns: Sequence[str] | None = None, *,
               reverse: bool = False) -> Iterator[dict[str, np.ndarray]]:
        s = self._streams.get(stream)
        if s is None:
            return
        order = range(len(s.blocks) - 1, -1, -1) if reverse else range(len(s.blocks))
        for i in order:
            index = s.blocks[i]
            yield {name: self._read(s, *index[name]) for name in (index if columns is None else columns)}

    def count(self, stream: str) -> int:
        s = self._streams.get(stream)
        return 0 if s is None else len(s.blocks)

    def drop(self, stream: str) -> None:
        with self._lock:
            s = self._streams.pop(stream, None)
            if s is not None:
                self.held -= s.size
        if s is not None:
            _close_and_remove(s)

    def close(self) -> None:
        """Remove the folder and every file in it (again: nothing)."""
        self._cleanup()

    def __enter__(self) -> "DiskStore":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- files ---------------------------------------------------------------------------------

    def _stream(self, stream: str) -> _Stream:
        with self._lock:
            s = self._streams.get(stream)
            if s is not None:
                return s
            if not self._cleanup.alive:
                raise ValueError("the store is closed")
            self._made += 1
            path = os.path.join(self.path, f"{self._made:04d}.blocks")
            try:
                f = open(path, "x+b", buffering=0)
            except OSError as e:
                self._fail(e, path, 0)
            s = self._streams[stream] = _Stream(path, f)
            return s

    def _write(self, s: _Stream, data: memoryview, block_bytes: int) -> None:
        done = 0
        while done < data.nbytes:
            try:
                k = s.file.write(data[done:])
            except OSError as e:
                self._fail(e, s.path, block_bytes)
            done += k
        s.size += done
        with self._lock:
            self.written += done
            self.held += done
            self.peak = max(self.peak, self.held)

    def _read(self, s: _Stream, offset: int, dtype: str, shape: tuple[int, ...]) -> np.ndarray:
        out = np.empty(shape, np.dtype(dtype))
        view = memoryview(out.reshape(-1).view(np.uint8))
        done = 0
        while done < out.nbytes:
            try:
                k = os.preadv(s.file.fileno(), [view[done:]], offset + done)
            except OSError as e:
                raise io_fault(e, s.path, writing=False) from None
            if k == 0:
                raise IoFaultError(f"{s.path} ended early: another program changed {self.what}; run again",
                                   None, s.path)
            done += k
        return out

    def _fail(self, e: OSError, path: str, block_bytes: int):
        """Close the store (nothing left behind) and raise the fault, with the bytes needed."""
        written = self.written
        self.close()
        what, todo = describe(e, self.folder)
        needed = max(block_bytes, (self.expected_bytes or 0) - written)
        more = f"at least {_megabytes(needed)}" if self.expected_bytes is None else _megabytes(needed)
        raise IoFaultError(f"{what}, writing {self.what} ({more} more needed, {_megabytes(written)} written); {todo}",
                           e.errno, self.folder) from None


def _close_and_remove(s: _Stream) -> None:
    try:
        s.file.close()
    except OSError:
        pass
    try:
        os.remove(s.path)
    except OSError:
        pass


def _remove(path: str, streams: dict[str, _Stream]) -> None:
    for s in list(streams.values()):
        try:
            s.file.close()
        except OSError:
            pass
    streams.clear()
    shutil.rmtree(path, ignore_errors=True)


def beside(output, *, expected_bytes: int | None = None, what: str = "the spill files") -> DiskStore:
    """A DiskStore in the output's folder (so that the spill lands on the disk the user chose;
    for stdout, ``-``, the system's temporary folder)."""
    import tempfile

    if not isinstance(output, (str, os.PathLike)) or os.fspath(output) == "-":
        folder = tempfile.gettempdir()
    else:
        folder = os.path.dirname(os.path.abspath(os.fspath(output)))
    return DiskStore(folder, expected_bytes=expected_bytes, what=what)
