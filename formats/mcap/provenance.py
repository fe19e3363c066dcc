"""One ``armtrack.provenance`` metadata record per stage: what made this file, from what."""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import platform

from armtrack import __version__
from armtrack.formats.remote import display_name

PROVENANCE = "armtrack.provenance"


def file_sha256(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def provenance(stage: str, arguments: dict, inputs: dict[str, str], *, dated: bool = True) -> dict[str, str]:
    """The record's values: stage, version, arguments and input SHA-256s (JSON strings).

    ``dated`` adds the creation time; stages whose output must be byte-identical for the
    same arguments (simulate) leave it out.
    """
    record = {
        "stage": stage,
        "armtrack_version": __version__,
        "arguments": json.dumps(arguments, sort_keys=True, default=str),
        "inputs": json.dumps({display_name(k): v for k, v in inputs.items()}, sort_keys=True),
        "python": platform.python_version(),
    }
    if dated:
        record["created_utc"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    return record
