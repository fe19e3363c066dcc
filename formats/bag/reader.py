"""A ROS 2 bag read as one recording: its files in order, decompressed, topics decoded.

Each data file is read whole (an mcap file with armtrack's MCAP reader, a .db3 file with
:mod:`.sqlite`), its topics as blocks of encoded messages; a file compressed whole (rosbag2's
``file`` mode, ``.mcap.zstd`` / ``.db3.zstd``) is first decompressed into a temporary file; with
``message`` mode every message is a zstd frame of its own and is decompressed first. The blocks
of split files are joined in order, and the topics asked for are decoded from them.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import tempfile
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from armtrack.formats.bag.folder import BagInfo, is_bag_folder, read_bag_info
from armtrack.formats.bag.sqlite import read_db3
from armtrack.formats.errors import CorruptFileError, FormatError, MissingTopicError
from armtrack.formats.io_faults import io_fault
from armtrack.formats.mcap.blocks import MessageBlock
from armtrack.formats.mcap.reader import (Channel, Recording, _defs_for, _missing, _starts_with_stamp, _stamps,
                                          read_mcap)
from armtrack.formats.mcap.ros2msg import normalize_type_name
from armtrack.formats.mcap.topic_decoder import TopicDecoder


def read_bag(source, topics: Iterable[str] | None = (), *, raw=False, stamps: bool = False, require: bool = True,
             hash_input: bool = False, keep_chunks: bool = False, types: Iterable[str] = (),
             info: BagInfo | None = None) -> Recording:
    """Read a bag folder, or a single .db3 / .mcap(.zstd) file of one, as one :class:`Recording`.

    Arguments as :func:`armtrack.formats.mcap.reader.read_mcap`. A bag has no chunks that an
    output could copy as they are: ``keep_chunks`` keeps every topic's raw block instead (the
    writer copies those). The result's ``bag`` is the :class:`BagInfo`.
    """
    path = os.fspath(source)
    if info is None:
        info = read_bag_info(path) if is_bag_folder(path) else _single_file_info(path)
    hasher = hashlib.sha256() if hash_input else None
    channels: dict[str, Channel] = {}
    parts: dict[str, list[MessageBlock]] = {}
    rec = Recording(source=path)
    for f in info.files:
        if hasher is not None:
            _hash_file(f, hasher)  # the files as given
        with _decompressed(f, info) as data_path:
            if info.storage == "sqlite3":
                file_channels, blocks = read_db3(data_path)
            else:
                part = read_mcap(data_path, (), raw=True)
                file_channels, blocks = part.channels, part.raw
                # rosbag2's own record describes the bag's storage, which an output does not share
                rec.metadata += [(n, v) for n, v in part.metadata if n != "rosbag2"]
                rec.attachments += part.attachments
                rec.profile, rec.library = part.profile, part.library
        for topic, ch in file_channels.items():
            known = channels.setdefault(topic, ch)
            if (known.schema and ch.schema and known.schema.name != ch.schema.name):
                raise CorruptFileError(f"{path}: topic {topic} is {known.schema.name} in one file and "
                                       f"{ch.schema.name} in {os.path.basename(f)}")
            parts.setdefault(topic, []).append(blocks.get(topic, MessageBlock.empty()))
    rec.channels = channels
    rec.bag = info
    blocks = {t: MessageBlock.concatenate(p) for t, p in parts.items()}
    if info.compression_mode == "message":
        blocks = {t: _decompress_messages(b, path, t) for t, b in blocks.items()}
    rec.message_counts = {t: len(b) for t, b in blocks.items()}
    if hasher is not None:
        rec.sha256 = hasher.hexdigest()
    if topics is None:
        wanted = set(channels)
    elif callable(topics):
        wanted = {t for t in channels if topics(t)}
    else:
        wanted = set(topics)
        missing = sorted(wanted - set(channels))
        if missing and require:
            raise MissingTopicError(_missing(missing[0], path, channels))
        wanted &= set(channels)
    types = {normalize_type_name(t) for t in types}
    wanted |= {t for t, ch in channels.items() if ch.schema and normalize_type_name(ch.schema.name) in types}
    for topic in sorted(wanted):
        rec.topics[topic] = decode_block(channels[topic], blocks[topic])
    if raw is True or raw or keep_chunks:
        keep = set(channels) if raw is True or keep_chunks else set(raw)
        rec.raw = {t: b for t, b in blocks.items() if t in keep}
    if stamps:
        for topic, b in blocks.items():
            rec.log_times[topic] = b.log_time
            if _starts_with_stamp(channels[topic]) and len(b):
                rec.stamps[topic] = _stamps(b.data, b.offsets, b.lengths)
    return rec


def decode_block(channel: Channel, block: MessageBlock):
    """A block of one channel's encoded messages as decoded columns (a TopicData)."""
    decoder = TopicDecoder(channel.topic, channel.schema.name if channel.schema else "", _defs_for(channel),
                           len(block))
    if len(block):
        decoder.decode(block.data, block.offsets, block.lengths, block.log_time)
    return decoder.finish()


def _single_file_info(path: str) -> BagInfo:
    name = path[:-5] if path.endswith(".zstd") else path
    storage = "sqlite3" if name.endswith(".db3") else "mcap"
    zstd = path.endswith(".zstd")
    info = BagInfo(str(Path(path).parent), storage, [path], "file" if zstd else "", "zstd" if zstd else "")
    if storage == "mcap" and not zstd:
        mode = mcap_compression_mode(read_mcap(path, ()))
        info = BagInfo(info.path, storage, [path], mode, "zstd" if mode else "")
    return info


def mcap_compression_mode(rec: Recording) -> str:
    """rosbag2's compression mode from an MCAP file's own ``rosbag2`` metadata record ("" if none)."""
    import yaml

    for values in rec.metadata_records("rosbag2"):
        try:
            doc = yaml.safe_load(values.get("serialized_metadata", "")) or {}
        except yaml.YAMLError:
            continue
        info = doc.get("rosbag2_bagfile_information", doc) if isinstance(doc, dict) else {}
        mode = str(info.get("compression_mode") or "") if isinstance(info, dict) else ""
        if mode:
            return mode
    return ""


@contextlib.contextmanager
def _decompressed(path: str, info: BagInfo):
    """The file itself, or (rosbag2's file compression) a temporary decompressed copy of it."""
    if not (info.compression_mode == "file" or path.endswith(".zstd")):
        yield path
        return
    if info.compression_format not in ("zstd", "") or not path.endswith(".zstd"):
        raise FormatError(f"{path}: file compression {info.compression_format!r} is not one armtrack reads (zstd)")
    import zstandard

    suffix = os.path.splitext(path[:-5])[1]
    fd, tmp = tempfile.mkstemp(prefix=".armtrack-bag-", suffix=suffix)
    try:
        try:
            with open(path, "rb") as src, os.fdopen(fd, "wb") as dst:
                with zstandard.ZstdDecompressor().stream_reader(src) as reader:
                    shutil.copyfileobj(reader, dst, 1 << 22)
        except zstandard.ZstdError as e:
            raise CorruptFileError(f"{path} does not decompress as zstd ({e})") from None
        except OSError as e:
            raise io_fault(e, tmp) from None
        yield tmp
    finally:
        with contextlib.suppress(OSError):
            os.unlink(tmp)


def _decompress_messages(block: MessageBlock, path: str, topic: str) -> MessageBlock:
    """rosbag2's message compression: every payload is a zstd frame of its own."""
    if not len(block):
        return block
    import zstandard

    frames = zstandard.BufferWithSegments(block.data.tobytes(), np.stack(
        [block.offsets, block.lengths], axis=1).astype("<u8").tobytes())
    try:
        out = zstandard.ZstdDecompressor().multi_decompress_to_buffer(frames, threads=-1)
    except zstandard.ZstdError as e:
        raise CorruptFileError(f"{path}: a message of {topic} does not decompress ({e})") from None
    # one bytes object per message here: each is a frame of its own, which no bulk call joins
    payloads = [segment.tobytes() for segment in out]
    lengths = np.fromiter((len(p) for p in payloads), np.int64, len(payloads))
    return MessageBlock(np.frombuffer(b"".join(payloads), np.uint8).copy(),
                        np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64), lengths,
                        block.log_time, block.publish_time, block.sequence)


def _hash_file(path: str, hasher) -> None:
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            hasher.update(chunk)
