"""rosbag2's sqlite3 storage (``.db3``), read with Python's own sqlite3 module.

Tables: ``topics`` (id, name, type, serialization_format, offered_qos_profiles, and from Iron on
type_description_hash), ``messages`` (id, topic_id, timestamp, data), and from Iron on
``message_definitions`` (topic_type, encoding, encoded_message_definition). Humble's files hold
no message definitions: the standard types armtrack reads are defined in
:mod:`armtrack.formats.mcap.schemas`; a topic of another type without a definition is kept as
bytes (copied through without a schema), but cannot be decoded.

The messages of a topic are fetched by SQL in windows of rows, each window as three strings
(``group_concat`` of the timestamps, of the lengths and of the hex of the data), so that no
Python object is made per message.
"""

from __future__ import annotations

import sqlite3

import numpy as np

from armtrack.formats.errors import CorruptFileError, FormatError, SchemaError
from armtrack.formats.mcap.blocks import MessageBlock
from armtrack.formats.mcap.reader import Channel, Schema
from armtrack.formats.mcap.schemas import schema_text

#: messages fetched per SQL query
WINDOW = 65536


def read_db3(path: str) -> tuple[dict[str, Channel], dict[str, MessageBlock]]:
    """Every topic of a .db3 file: its channel (with a ros2msg schema where one is known) and its
    messages as one block, in time order."""
    try:
        con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    except sqlite3.Error as e:
        raise FormatError(f"cannot open {path} as an sqlite3 file ({e})") from None
    try:
        return _read(con, path)
    except sqlite3.DatabaseError as e:
        raise CorruptFileError(f"{path} is not a readable sqlite3 database ({e}): is it a rosbag2 .db3 file, "
                               f"and whole?") from None
    finally:
        con.close()


def _read(con: sqlite3.Connection, path: str):
    tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    for needed in ("topics", "messages"):
        if needed not in tables:
            raise FormatError(f"{path} has no '{needed}' table: it is not a rosbag2 sqlite3 bag "
                              f"(it has: {', '.join(sorted(tables)) or 'no tables'})")
    definitions: dict[str, tuple[str, str]] = {}
    if "message_definitions" in tables:
        for topic_type, encoding, text in con.execute(
                "SELECT topic_type, encoding, encoded_message_definition FROM message_definitions"):
            if text:
                definitions[topic_type] = (encoding, text)
    channels: dict[str, Channel] = {}
    blocks: dict[str, MessageBlock] = {}
    for topic_id, name, type_name, serialization in con.execute(
            "SELECT id, name, type, serialization_format FROM topics ORDER BY id"):
        schema = _schema(topic_id, type_name, definitions)
        channels[name] = Channel(topic_id, name, serialization, schema, {})
        blocks[name] = _messages(con, topic_id, path, name)
    return channels, blocks


def _schema(topic_id: int, type_name: str, definitions: dict) -> Schema | None:
    if type_name in definitions:
        encoding, text = definitions[type_name]
        return Schema(topic_id, type_name, encoding, text.encode())
    try:
        return Schema(topic_id, type_name, "ros2msg", schema_text(type_name).encode())
    except (KeyError, SchemaError):
        return None


def _messages(con: sqlite3.Connection, topic_id: int, path: str, topic: str) -> MessageBlock:
    stamps, lengths, data = [], [], []
    last = -1
    while True:
        row = con.execute(
            "SELECT count(*), max(id), group_concat(timestamp), group_concat(length(data)), group_concat(hex(data), '') "
            "FROM (SELECT id, timestamp, data FROM messages WHERE topic_id = ? AND id > ? ORDER BY id LIMIT ?)",
            (topic_id, last, WINDOW)).fetchone()
        count, last_id, ts, ls, hexdata = row
        if not count:
            break
        stamps.append(np.array(ts.split(","), np.int64))
        lengths.append(np.array(ls.split(","), np.int64))
        data.append(np.frombuffer(bytes.fromhex(hexdata), np.uint8))
        if len(stamps[-1]) != count or lengths[-1].sum() != len(data[-1]):
            raise CorruptFileError(f"{path}: topic {topic}'s messages could not be read whole")
        last = last_id
        if count < WINDOW:
            break
    if not stamps:
        return MessageBlock.empty()
    t = np.concatenate(stamps)
    n = np.concatenate(lengths)
    buf = np.concatenate(data) if len(data) > 1 else data[0]
    offsets = np.concatenate([[0], np.cumsum(n)[:-1]]).astype(np.int64)
    order = np.argsort(t, kind="stable")  # rows are written as they arrive: nearly in time order
    if (order != np.arange(len(t))).any():
        t, n, offsets = t[order], n[order], offsets[order]
    return MessageBlock(buf.copy() if not buf.flags.writeable else buf, offsets, n, t, t,
                        np.arange(len(t), dtype=np.uint32))
