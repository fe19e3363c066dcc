"""What a recording (an MCAP file or a ROS 2 bag) holds: what ``armtrack info`` prints.

For a bag, first what ``ros2 bag info`` shows (files, size, storage, compression, duration,
start and end, messages, and per topic its type, count and serialization format), then
armtrack's own account of every topic: rate, jitter, gaps. A metadata value that spans several
lines (rosbag2's serialized metadata, a YAML document) is printed on one line.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import re
from dataclasses import dataclass, field

from armtrack.device.timing import SampleTiming, sample_timing
from armtrack.formats.sources import read_recording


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
    bag: object = None  # formats.bag.BagInfo, for a ROS 2 bag
    segments: list[str] = field(default_factory=list)  # how stages map its sensors (set by the pipeline)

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
            **({"bag": self._bag_dict()} if self.bag is not None else {}),
            **({"segments": self.segments} if self.segments else {}),
        }

    def _bag_dict(self) -> dict:
        b = self.bag
        return {"path": b.path, "storage": b.storage, "files": [os.path.basename(f) for f in b.files],
                "bytes": _size(b.files), "compression_mode": b.compression_mode,
                "compression_format": b.compression_format, "ros_distro": b.ros_distro, "version": b.version,
                "start_ns": b.start_ns, "duration_ns": b.duration_ns, "message_count": b.message_count,
                "topics": [{"name": t.name, "type": t.type, "serialization_format": t.serialization_format,
                            "message_count": t.message_count} for t in b.topics]}

    def to_json(self) -> str:
        return json.dumps(_finite(self.to_dict()), indent=2, allow_nan=False)

    def to_text(self) -> str:
        lines = self._bag_lines() if self.bag is not None else [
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
        if self.segments:
            lines.append("segments:")
            lines += [f"  {s}" for s in self.segments]
        if self.metadata:
            lines.append("metadata:")
            for name, values in self.metadata:
                body = ", ".join(f"{k}={one_line(v)}" for k, v in values.items())
                lines.append(f"  {name}: {body if len(body) < 200 else body[:197] + '...'}")
        if self.attachments:
            lines.append("attachments:")
            for name, media, size in self.attachments:
                lines.append(f"  {name} ({media}, {size} bytes)")
        return "\n".join(lines)


    def _bag_lines(self) -> list[str]:
        """What ``ros2 bag info`` prints, in its order."""
        b = self.bag
        counts = {t.topic: t.message_count for t in self.topics}
        start = b.start_ns if b.start_ns is not None else _first_stamp(self.topics)
        duration = b.duration_ns if b.duration_ns is not None else _span_ns(self.topics)
        compression = f"{b.compression_format or 'zstd'} per {b.compression_mode}" if b.compression_mode else "none"
        lines = [f"ROS 2 bag:         {b.path}"]
        lines += [f"Files:             {os.path.basename(f)}" if i == 0 else f"                   {os.path.basename(f)}"
                  for i, f in enumerate(b.files)]
        lines += [
            f"Bag size:          {_mib(_size(b.files))}",
            f"Storage id:        {b.storage}" + (f" (rosbag2 version {b.version}, {b.ros_distro})" if b.version else ""),
            f"Compression:       {compression}",
            f"Duration:          {duration / 1e9:.3f}s" if duration is not None else "Duration:          -",
            f"Start:             {_when(start)}",
            f"End:               {_when(None if start is None or duration is None else start + duration)}",
            f"Messages:          {sum(counts.values())}",
        ]
        formats = {t.name: t.serialization_format for t in b.topics}
        for i, t in enumerate(self.topics):
            head = "Topic information: " if i == 0 else "                   "
            lines.append(f"{head}Topic: {t.topic} | Type: {t.type_name} | Count: {t.message_count} | "
                         f"Serialization Format: {formats.get(t.topic, 'cdr')}")
        lines.append("")
        return lines


def one_line(value: str) -> str:
    """A metadata value on one line: its line breaks and the indents after them as one space."""
    return re.sub(r"\s*\n\s*", " ", str(value)).strip()


def _size(files) -> int:
    return sum(os.path.getsize(f) for f in files if os.path.exists(f))


def _mib(n: int) -> str:
    return f"{n / 2**20:.1f} MiB" if n >= 2**20 else f"{n / 2**10:.1f} KiB"


def _when(t_ns) -> str:
    if t_ns is None:
        return "-"
    moment = _dt.datetime.fromtimestamp(t_ns / 1e9, _dt.timezone.utc)
    return f"{moment.strftime('%b %d %Y %H:%M:%S')}.{moment.microsecond // 1000:03d} UTC ({t_ns / 1e9:.3f})"


def _first_stamp(topics):
    starts = [t.timing.start_s for t in topics if t.timing.count]
    return int(min(starts) * 1e9) if starts else None


def _span_ns(topics):
    have = [t for t in topics if t.timing.count]
    if not have:
        return None
    return int((max(t.timing.start_s + t.timing.duration_s for t in have) - min(t.timing.start_s for t in have)) * 1e9)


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
    """Read a recording once and describe its topics, timing, metadata and attachments."""
    rec = read_recording(source, (), stamps=True)
    info = FileInfo(rec.source, rec.profile, rec.library, rec.chunk_count, bag=rec.bag)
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
