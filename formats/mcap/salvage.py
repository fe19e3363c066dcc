"""Ending an MCAP file that a write fault cut short, keeping everything it holds whole.

When a write fails (a full disk, a quota, a failing medium), the file on disk ends somewhere
inside the record being written. :func:`close_after_fault` cuts it back to the end of the last
whole record (a chunk with its message indexes, a schema, a channel: the writer marks each), then
writes the summary of what lies before the cut, so the file reads as any other MCAP file. Cutting
frees the space the torn chunk took, so there is room for the summary on a full disk as a rule;
where there is not, the file is left cut at the mark, and ``armtrack recover`` completes it.
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass

from armtrack.formats.io_faults import MEDIUM_GONE
from armtrack.formats.mcap.writer import McapWriter, Written


@dataclass
class Salvaged:
    """A file after :func:`close_after_fault`.

    known: the file could be measured; when False (the medium went away) nothing can be said
        of what reached it, and ``kept`` is what was written before the fault.
    valid: it ends with a footer, and reads as any MCAP file; when False it is cut at the last
        whole record, for ``armtrack recover``.
    indexed: valid, with its summary (chunk indexes, statistics); without one, readers scan it.
    """

    path: str
    kept: Written
    known: bool
    valid: bool
    indexed: bool = False


def close_after_fault(writer: McapWriter, file, path: str) -> Salvaged:
    """Close ``file`` (the stream ``writer`` wrote into, at ``path``) after a failed write.

    The writer's metadata is written into the tail when it fits; without it otherwise.
    """
    with contextlib.suppress(OSError):
        file.close()  # whatever is still buffered goes out now, or is dropped
    try:
        size = os.path.getsize(path)
    except OSError:
        return Salvaged(path, writer.written(writer.last_mark(writer.position)), known=False, valid=False)
    mark = writer.last_mark(size)
    if mark is None:
        return Salvaged(path, Written({}, 0, 0), known=True, valid=False)
    kept = writer.written(mark)
    try:
        f = open(path, "r+b", buffering=0)  # unbuffered: a failed write leaves nothing pending
    except OSError:
        return Salvaged(path, kept, known=size == mark.pos, valid=False)
    valid = indexed = medium_gone = False
    try:
        # the whole summary with the metadata; without the metadata; the footer alone (50 bytes)
        for tail in (dict(metadata=True), dict(metadata=False), dict(metadata=False, summary=False)):
            try:
                f.truncate(mark.pos)
                f.seek(mark.pos)
                _write_all(f, writer.tail_after(mark, **tail))
                os.fsync(f.fileno())
                valid, indexed = True, tail.get("summary", True)
                break
            except OSError as e:
                if e.errno in MEDIUM_GONE:
                    medium_gone = True
                    break
        if not valid and not medium_gone:
            with contextlib.suppress(OSError):
                f.truncate(mark.pos)  # no room even for the summary: cut at the mark, for recover
    finally:
        with contextlib.suppress(OSError):
            f.close()
    return Salvaged(path, kept, known=not medium_gone, valid=valid, indexed=indexed)


def _write_all(f, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[f.write(view):]
