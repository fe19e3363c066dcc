"""Every recording armtrack reads, by what it is: an MCAP file, or a ROS 2 bag.

:func:`read_recording` is what every stage calls. An MCAP file (or stdin) goes to the MCAP
reader as it is; a bag folder (``metadata.yaml`` and its files), a ``.db3`` file, a file that
rosbag2 compressed whole (``.mcap.zstd``, ``.db3.zstd``), and an MCAP file whose messages
rosbag2 compressed one by one (its ``rosbag2`` metadata says so) go to the bag reader. Both
give a :class:`~armtrack.formats.mcap.reader.Recording`.
"""

from __future__ import annotations

import os

from armtrack.formats.bag.folder import is_bag_folder
from armtrack.formats.bag.reader import mcap_compression_mode, read_bag
from armtrack.formats.errors import CorruptFileError
from armtrack.formats.mcap.reader import STDIO, Recording, read_mcap

BAG_SUFFIXES = (".db3", ".db3.zstd", ".mcap.zstd")


def read_recording(source, topics=(), *, raw=False, stamps: bool = False, require: bool = True,
                   hash_input: bool = False, keep_chunks: bool = False, allow_truncated: bool = False,
                   types=()) -> Recording:
    """Read ``source`` (a path, ``-`` for stdin, or a binary stream) with the reader it needs.

    Arguments as :func:`armtrack.formats.mcap.reader.read_mcap`. A bag's topics are copied
    through as message blocks: with ``keep_chunks``, a bag keeps them all raw.
    """
    bag_options = dict(raw=raw, stamps=stamps, require=require, hash_input=hash_input, keep_chunks=keep_chunks,
                       types=types)
    if is_bag_path(source):
        return read_bag(source, topics, **bag_options)
    try:
        rec = read_mcap(source, topics, raw=raw, stamps=stamps, require=require, hash_input=hash_input,
                        keep_chunks=keep_chunks, allow_truncated=allow_truncated, types=types)
    except CorruptFileError:
        if not _messages_compressed(source):
            raise
        rec = None
    if rec is None or (rec.metadata_records("rosbag2") and mcap_compression_mode(rec) == "message"):
        # rosbag2 compressed each message (zstd frames, not CDR): read the file as a bag
        return read_bag(source, topics, **bag_options)
    return rec


def _messages_compressed(source) -> bool:
    if not isinstance(source, (str, os.PathLike)) or os.fspath(source) == STDIO:
        return False
    return mcap_compression_mode(read_mcap(source, ())) == "message"


def is_bag_path(source) -> bool:
    """A bag folder, or a file of a bag's own storage (a .db3, or a file rosbag2 compressed)."""
    if not isinstance(source, (str, os.PathLike)) or os.fspath(source) == STDIO:
        return False
    path = os.fspath(source)
    return is_bag_folder(path) or path.endswith(BAG_SUFFIXES)
