"""A ROS 2 bag folder: its metadata.yaml, the storage, the files in order, the compression.

rosbag2 writes ``metadata.yaml`` beside the data files (``rosbag2_bagfile_information``:
``storage_identifier`` mcap or sqlite3, ``relative_file_paths`` in recording order, one per split,
``compression_mode`` file or message with ``compression_format`` zstd, the topics with their
types and counts, start and duration). A folder of .db3 files without one is still read, its
files ordered by their split index (``name_0.db3``, ``name_1.db3``, ...).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from armtrack.formats.errors import FormatError

METADATA = "metadata.yaml"
STORAGES = {".mcap": "mcap", ".db3": "sqlite3"}


@dataclass(frozen=True)
class BagTopic:
    name: str
    type: str
    serialization_format: str
    message_count: int


@dataclass(frozen=True)
class BagInfo:
    """What a bag's metadata.yaml says (or what its files show, without one).

    files: the data files, in order, as paths; storage: ``mcap`` or ``sqlite3``; compression_mode:
    ``""``, ``file`` or ``message``; compression_format: ``""`` or ``zstd``.
    """

    path: str
    storage: str
    files: list[str]
    compression_mode: str = ""
    compression_format: str = ""
    ros_distro: str = ""
    version: int | None = None
    start_ns: int | None = None
    duration_ns: int | None = None
    message_count: int | None = None
    topics: list[BagTopic] = field(default_factory=list)


def is_bag_folder(path) -> bool:
    """A folder with a metadata.yaml, or with files only a bag holds (.db3, .mcap.zstd, .db3.zstd).

    A folder of plain .mcap files and no metadata.yaml is a batch of recordings, not a bag.
    """
    p = Path(os.fspath(path))
    return p.is_dir() and ((p / METADATA).exists() or any(
        q.name.endswith((".db3", ".mcap.zstd", ".db3.zstd")) for q in p.iterdir()))


def read_bag_info(folder) -> BagInfo:
    """The bag's metadata, from metadata.yaml, or from its file names."""
    p = Path(os.fspath(folder))
    meta = p / METADATA
    if meta.exists():
        return _from_yaml(p, meta)
    files = sorted((q for q in p.iterdir() if _storage_of(q.name)), key=_split_index)
    if not files:
        raise FormatError(f"{p} is a folder with neither a ROS 2 bag's metadata.yaml nor .mcap/.db3 files")
    storages = {_storage_of(q.name) for q in files}
    if len(storages) > 1:
        raise FormatError(f"{p} holds both .mcap and .db3 files and no metadata.yaml to say which are the bag")
    zstd = files[0].name.endswith(".zstd")
    return BagInfo(str(p), storages.pop(), [str(q) for q in files], "file" if zstd else "", "zstd" if zstd else "")


def _from_yaml(folder: Path, meta: Path) -> BagInfo:
    import yaml

    try:
        doc = yaml.safe_load(meta.read_text())
        info = doc["rosbag2_bagfile_information"]
        storage = str(info["storage_identifier"])
        rel = list(info.get("relative_file_paths") or [])
    except (OSError, yaml.YAMLError, KeyError, TypeError) as e:
        raise FormatError(f"{meta} is not a rosbag2 metadata file ({type(e).__name__}: {e}); "
                          f"remove it to read the bag's files as they are") from None
    if storage not in STORAGES.values():
        raise FormatError(f"{meta}: storage {storage!r} is not one armtrack reads (mcap, sqlite3)")
    files = [str(folder / r) for r in rel]
    missing = [f for f in files if not os.path.exists(f)]
    if missing:
        raise FormatError(f"{meta} lists {', '.join(os.path.basename(m) for m in missing)}, which is not in "
                          f"{folder}: the bag is incomplete")
    topics = []
    for entry in info.get("topics_with_message_count") or []:
        tm = entry.get("topic_metadata", {})
        topics.append(BagTopic(str(tm.get("name", "")), str(tm.get("type", "")),
                               str(tm.get("serialization_format", "")), int(entry.get("message_count", 0))))
    return BagInfo(
        path=str(folder), storage=storage, files=files,
        compression_mode=str(info.get("compression_mode") or ""),
        compression_format=str(info.get("compression_format") or ""),
        ros_distro=str(info.get("ros_distro") or ""), version=info.get("version"),
        start_ns=_nanoseconds(info.get("starting_time"), "nanoseconds_since_epoch"),
        duration_ns=_nanoseconds(info.get("duration"), "nanoseconds"),
        message_count=info.get("message_count"), topics=topics,
    )


def _nanoseconds(value, key: str) -> int | None:
    if isinstance(value, dict) and key in value:
        return int(value[key])
    return None


def _storage_of(name: str) -> str | None:
    stem = name[:-5] if name.endswith(".zstd") else name
    return STORAGES.get(os.path.splitext(stem)[1])


def _split_index(path: Path) -> tuple:
    m = re.search(r"_(\d+)\.(mcap|db3)(\.zstd)?$", path.name)
    return (int(m.group(1)) if m else -1, path.name)
