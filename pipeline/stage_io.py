"""What every stage that adds topics to a recording does with its input and output.

A stage reads the topics it needs (keeping the input's chunks, and for stdin, which has no second
pass, its raw messages too), then writes a file with the input's topics carried through and its
own added. The input's chunks are copied as they are, unless the stage rewrites one of the
input's topics (fusing a fused file again, say): then the other topics are copied message by
message, read again from the file.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterable, Iterator

from armtrack.formats.output import atomic_output
from armtrack.formats.mcap.reader import read_mcap
from armtrack.formats.mcap.writer import McapWriter


def is_stdin(source) -> bool:
    return not isinstance(source, (str, os.PathLike)) or str(source) == "-"


def read_stage_input(source, topics):
    """The recording with ``topics`` (list, callable or None) decoded, its chunks kept, hashed."""
    return read_mcap(source, topics, raw=is_stdin(source), keep_chunks=True, hash_input=True)


@contextlib.contextmanager
def stage_writer(output, source, rec, written: Iterable[str], skip_attachments=()) -> Iterator[McapWriter]:
    """An McapWriter into ``output`` (atomically) that carries ``rec``'s topics through.

    ``written``: the topics the stage writes; input topics of those names are replaced. Add the
    stage's topics, attachments and metadata inside the block; the file is finished at its end.
    """
    written = set(written)
    rewrites = written & set(rec.channels)
    if rewrites and not is_stdin(source):
        again = read_mcap(source, (), raw=True)
        again.sha256 = rec.sha256
        rec = again
    with atomic_output(output) as f:
        w = McapWriter(f)
        # first: the input's chunks are copied as they are only before any topic is added
        w.copy_recording(rec, skip_topics=rewrites, skip_attachments=skip_attachments)
        yield w
        w.finish()
