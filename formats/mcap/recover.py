"""Rewriting a truncated or unfinished MCAP file: the library call behind ``armtrack recover``.

A recording cut off by a crash or power loss has no summary and may end inside a chunk.
Every complete chunk (whose CRC checks) is kept, with every schema, channel, metadata record
and attachment before the cut, and written out as a new, fully indexed file.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from armtrack.formats.errors import FormatError
from armtrack.formats.output import atomic_output
from armtrack.formats.mcap.provenance import PROVENANCE, provenance
from armtrack.formats.mcap.reader import read_mcap
from armtrack.formats.mcap.writer import McapWriter


@dataclass
class RecoverReport:
    messages: int
    chunks: int
    damaged_chunks: int
    complete: bool  # the input already had its footer
    stopped_at: int | None  # byte where the readable data ended
    reason: str
    topics: dict[str, int] = field(default_factory=dict)

    def to_text(self) -> str:
        lines = [
            f"kept {self.messages} messages in {len(self.topics)} topics "
            f"from {self.chunks} complete chunks"
        ]
        if self.damaged_chunks:
            lines.append(f"skipped {self.damaged_chunks} damaged chunks (bad CRC or undecodable)")
        if self.complete:
            lines.append("the input was complete; it was rewritten unchanged in content")
        elif self.stopped_at is not None:
            lines.append(f"the input's readable data ends at byte {self.stopped_at}")
        for topic, n in sorted(self.topics.items()):
            lines.append(f"  {topic}: {n}")
        return "\n".join(lines)


def recover(source, output) -> RecoverReport:
    """Copy everything readable from ``source`` into a complete file at ``output``."""
    rec = read_mcap(source, (), raw=True, allow_truncated=True, hash_input=True)
    if not rec.channels and not rec.metadata and not rec.attachments:
        raise FormatError(
            f"nothing could be recovered from {rec.source}: no schema, channel, metadata or "
            f"attachment precedes the damage ({rec.stop_reason or 'no records'})"
        )
    report = RecoverReport(
        messages=sum(len(b) for b in rec.raw.values()),
        chunks=rec.chunk_count,
        damaged_chunks=rec.damaged_chunks,
        complete=rec.complete,
        stopped_at=rec.stopped_at,
        reason=rec.stop_reason,
        topics={t: len(b) for t, b in rec.raw.items()},
    )
    with atomic_output(output) as f:
        w = McapWriter(f)
        w.copy_recording(rec)
        w.add_metadata(
            PROVENANCE,
            provenance(
                "recover",
                {"messages": report.messages, "damaged_chunks": report.damaged_chunks,
                 "stopped_at": report.stopped_at},
                {rec.source: rec.sha256},
            ),
        )
        w.finish()
    return report
