"""What an MCAP file holds: the library call behind ``armtrack info``."""

from __future__ import annotations

import json
from dataclasses import dataclass, field

from armtrack.formats.mcap.reader import read_mcap
from armtrack.device.timing import SampleTiming, sample_timing


@dataclass
class TopicInfo:
    topic: str
    type_name: str
    message_count: int
    timing: SampleTiming
    time_source: str  # "header" (the sample stamps) or "log_time"


@dataclass
class FileInfo:
    source: str
    profile: str
    library: str
    chunk_count: int
    topics: list[TopicInfo] = field(default_factory=list)
    metadata: list[tuple[str, dict]] = field(default_factory=list)
    attachments: list[tuple[str, str, int]] = field(default_factory=list)  # name, type, bytes

    @property
    def message_count(self) -> int:
        return sum(t.message_count for t in self.topics)

    def to_dict(self) -> dict:
        return {
            "source": self.source,
            "profile": self.profile,
            "library": self.library,
            "chunk_count": self.chunk_count,
            "message_count": self.message_count,
            "topics": [
                {
                    "topic": t.topic,
                    "type": t.type_name,
                    "message_count": t.message_count,
                    "time_source": t.time_source,
                    **t.timing.to_dict(),
                }
                for t in self.topics
            ],
            "metadata": [{"name": n, "values": v} for n, v in self.metadata],
            "attachments": [
                {"name": n, "media_type": m, "bytes": b} for n, m, b in self.attachments
            ],
        }

    def to_json(self) -> str:
        return json.dumps(_finite(self.to_dict()), indent=2, allow_nan=False)

    def to_text(self) -> str:
        lines = [
            f"file:        {self.source}",
            f"written by:  {self.library or 'unknown'} (profile {self.profile or 'none'})",
            f"messages:    {self.message_count} in {len(self.topics)} topics, {self.chunk_count} chunks",
        ]
        if self.topics:
            start = min(t.timing.start_s for t in self.topics if t.timing.count)
            end = max(t.timing.start_s + t.timing.duration_s for t in self.topics if t.timing.count)
            lines.append(f"duration:    {end - start:.3f} s")
        lines.append("topics:")
        width = max((len(t.topic) for t in self.topics), default=5)
        twidth = max((len(t.type_name) for t in self.topics), default=4)
        for t in self.topics:
            tm = t.timing
            rate = f"{tm.rate_hz:9.2f} Hz" if tm.rate_hz == tm.rate_hz else "        - Hz"
            jitter = f"{tm.jitter_s * 1e6:8.1f} us" if tm.jitter_s == tm.jitter_s else "       - us"
            problems = []
            if tm.gaps:
                problems.append(
                    f"{tm.gaps} gaps (~{tm.missing_samples} samples missing, "
                    f"longest {tm.largest_gap_s:.3f} s)"
                )
            if tm.backwards:
                problems.append(f"{tm.backwards} steps back in time")
            if tm.duplicates:
                problems.append(f"{tm.duplicates} duplicate stamps")
            lines.append(
                f"  {t.topic:<{width}}  {t.type_name:<{twidth}}  {t.message_count:>8} msgs  "
                f"{rate}  jitter {jitter}  {tm.duration_s:9.3f} s"
                + ("  " + "; ".join(problems) if problems else "")
            )
        if self.metadata:
            lines.append("metadata:")
            for name, values in self.metadata:
                body = ", ".join(f"{k}={v}" for k, v in values.items())
                lines.append(f"  {name}: {body if len(body) < 200 else body[:197] + '...'}")
        if self.attachments:
            lines.append("attachments:")
            for name, media, size in self.attachments:
                lines.append(f"  {name} ({media}, {size} bytes)")
        return "\n".join(lines)


def _finite(obj):
    """JSON has no NaN: undefined figures (the rate of a single sample) become null."""
    if isinstance(obj, float):
        return obj if obj == obj and abs(obj) != float("inf") else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def describe(source) -> FileInfo:
    """Read a file once and describe its topics, timing, metadata and attachments."""
    rec = read_mcap(source, (), stamps=True)
    info = FileInfo(rec.source, rec.profile, rec.library, rec.chunk_count)
    for topic in sorted(rec.channels):
        ch = rec.channels[topic]
        if topic in rec.stamps:
            t, src = rec.stamps[topic], "header"
        else:
            t, src = rec.log_times.get(topic), "log_time"
        info.topics.append(
            TopicInfo(topic, ch.type_name, rec.message_counts.get(topic, 0), sample_timing(t), src)
        )
    info.metadata = list(rec.metadata)
    info.attachments = [(a.name, a.media_type, len(a.data)) for a in rec.attachments]
    return info
