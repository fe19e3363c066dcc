"""Parsing of ``ros2msg`` schema text into message definitions.

A ROS 2 MCAP schema holds the main ``.msg`` definition followed by the definitions it
depends on, each introduced by a line of ``=`` and ``MSG: pkg/Name``. This module turns that
text into :class:`MessageDef` objects; it knows nothing of bytes (see :mod:`.cdr`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from armtrack.formats.errors import SchemaError

#: ROS 2 primitive type -> (numpy dtype string, size in bytes). ``byte`` and ``char`` are
#: octets in ROS 2 (unlike ROS 1).
PRIMITIVES: dict[str, tuple[str, int]] = {
    "bool": ("?", 1),
    "byte": ("u1", 1),
    "char": ("u1", 1),
    "int8": ("i1", 1),
    "uint8": ("u1", 1),
    "int16": ("<i2", 2),
    "uint16": ("<u2", 2),
    "int32": ("<i4", 4),
    "uint32": ("<u4", 4),
    "int64": ("<i8", 8),
    "uint64": ("<u8", 8),
    "float32": ("<f4", 4),
    "float64": ("<f8", 8),
}
STRING_TYPES = ("string", "wstring")

_SEPARATOR = re.compile(r"^=+\s*$", re.MULTILINE)
_FIELD = re.compile(
    r"^(?P<type>[A-Za-z_][\w/]*)(?:<=\d+)?"  # type, optional bounded string
    r"(?P<array>\[(?P<size><=)?(?P<n>\d*)\])?"  # [] [N] [<=N]
    r"\s+(?P<name>[A-Za-z_]\w*)"
    r"(?P<rest>.*)$"
)


@dataclass(frozen=True)
class FieldDef:
    """One field of a message definition.

    ``array_size`` is None for a scalar, an int for a fixed array ``T[N]``, and -1 for a
    sequence ``T[]`` or ``T[<=N]`` (counted on the wire).
    """

    name: str
    type: str
    array_size: int | None = None

    @property
    def is_primitive(self) -> bool:
        return self.type in PRIMITIVES

    @property
    def is_string(self) -> bool:
        return self.type in STRING_TYPES

    @property
    def is_sequence(self) -> bool:
        return self.array_size == -1


@dataclass(frozen=True)
class MessageDef:
    """A message type: its full name (``pkg/msg/Name``) and its fields, in wire order."""

    name: str
    fields: tuple[FieldDef, ...]


def normalize_type_name(name: str) -> str:
    """``pkg/Name`` and ``pkg/msg/Name`` both become ``pkg/msg/Name``."""
    parts = name.split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return name


def _resolve(type_name: str, package: str) -> str:
    if type_name in PRIMITIVES or type_name in STRING_TYPES:
        return type_name
    if type_name == "Header":
        return "std_msgs/msg/Header"
    if "/" not in type_name:
        return f"{package}/msg/{type_name}"
    return normalize_type_name(type_name)


def parse_message_text(name: str, text: str) -> MessageDef:
    """Parse one ``.msg`` body; constants and comments are dropped, defaults ignored."""
    name = normalize_type_name(name)
    package = name.split("/")[0]
    fields = []
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        m = _FIELD.match(line)
        if m is None:
            raise SchemaError(f"cannot parse line {raw.strip()!r} of schema {name}")
        rest = m.group("rest").strip()
        if rest.startswith("="):  # a constant, not on the wire
            continue
        if m.group("array") is None:
            size = None
        elif m.group("size") or not m.group("n"):
            size = -1
        else:
            size = int(m.group("n"))
        fields.append(FieldDef(m.group("name"), _resolve(m.group("type"), package), size))
    return MessageDef(name, tuple(fields))


def parse_schema(name: str, text: str) -> dict[str, MessageDef]:
    """Parse a full ``ros2msg`` schema (main definition plus dependencies).

    Returns every definition by full name; the main one is under ``normalize_type_name(name)``.
    """
    defs: dict[str, MessageDef] = {}
    blocks = _SEPARATOR.split(text)
    main = parse_message_text(name, blocks[0])
    defs[main.name] = main
    for block in blocks[1:]:
        block = block.strip("\n")
        if not block.strip():
            continue
        first, _, body = block.partition("\n")
        first = first.strip()
        if not first.startswith("MSG:"):
            raise SchemaError(f"schema {name}: dependency block without 'MSG:' line ({first!r})")
        dep = parse_message_text(first[4:].strip(), body)
        defs[dep.name] = dep
    for d in list(defs.values()):
        for f in d.fields:
            if not (f.is_primitive or f.is_string) and f.type not in defs and f.type not in BUILTIN_DEFS:
                raise SchemaError(f"schema {name}: type {f.type} used by {d.name} is not defined")
    for k, v in BUILTIN_DEFS.items():
        defs.setdefault(k, v)
    return defs


#: Definitions that ROS 2 tools treat as built in, and that schemas may omit.
BUILTIN_DEFS: dict[str, MessageDef] = {
    "builtin_interfaces/msg/Time": MessageDef(
        "builtin_interfaces/msg/Time", (FieldDef("sec", "int32"), FieldDef("nanosec", "uint32"))
    ),
    "builtin_interfaces/msg/Duration": MessageDef(
        "builtin_interfaces/msg/Duration", (FieldDef("sec", "int32"), FieldDef("nanosec", "uint32"))
    ),
}
