"""``armtrack merge``: recordings made apart (one per sensor, each on its own clock) as one.

The first file's clock is the reference (or the clock of ``--reference SEGMENT``'s file). Every
other file's stamps (header stamps, log and publish times) are mapped onto it through a
:class:`~armtrack.timesync.clock.ClockMap`, found by:

- ``tap``: the sync taps at the start and the end, found in both files' accelerometers;
- ``motion``: the correlation of the segments' angular rates where they move together;
- ``none``: the clocks are already one (a shared bus, PTP);
- by hand, ``--offset SEG=S`` and ``--drift SEG=PPM`` (with tap or motion: the drift given is
  kept and the offset fitted).

Samples keep their own times: nothing is resampled. What cannot be determined (no taps, too
little common motion, no overlap) stops with an error that names what would work; a
misaligned file is never written. Segment and topic names must not clash. Metadata and
attachments are kept (one copy of an attachment two files share), and the record
``armtrack.merge`` says which file each topic came from and how its clock was mapped.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field

import numpy as np

from armtrack.errors import ArmtrackError
from armtrack.formats.mcap.blocks import MessageBlock
from armtrack.formats.mcap.provenance import provenance
from armtrack.formats.mcap.reader import _defs_for, read_mcap
from armtrack.formats.mcap.ros2msg import normalize_type_name
from armtrack.formats.mcap.writer import McapWriter
from armtrack.formats.output import atomic_output
from armtrack.pipeline.engine.segments import RECORD, own_layout, resolve_segments, segments_record
from armtrack.pipeline.engine.stage_io import LOG_TOPIC
from armtrack.timesync.clock import ClockMap, fit_clock
from armtrack.timesync.motion import MIN_SPAN_S, MIN_WINDOWS, motion_lags, robust_line, window_weights
from armtrack.timesync.taps import find_taps, tap_residual

SYNC = ("tap", "motion", "none")
MERGE_RECORD = "armtrack.merge"
#: the two tap sequences must agree this well once mapped (a tap missed or an extra knock), s
TAP_MATCH_S = 0.05


@dataclass
class MergedFile:
    """One input: its segments and topics, and how its clock was mapped onto the reference's."""

    source: str
    segments: list[str]
    topics: list[str]
    clock: ClockMap
    method: str  # reference, tap, motion, none, given
    residual_ms: float | None = None  # rms misfit of the events the map was fitted to
    events: int = 0  # taps or windows used
    span_s: float = 0.0  # reference time between the first and last of them
    sha256: str = ""

    def to_text(self) -> str:
        head = f"{self.source}: {', '.join(self.segments)} ({len(self.topics)} topics)"
        if self.method == "reference":
            return f"{head}: the reference clock"
        detail = f"offset {self.clock.offset_s:+.6f} s, drift {self.clock.drift_ppm:+.2f} ppm"
        how = {"tap": f"from {self.events} taps {self.span_s:.1f} s apart",
               "motion": f"from the rates' correlation in {self.events} windows over {self.span_s:.0f} s",
               "none": "clocks taken as one", "given": "as given"}[self.method]
        residual = f"; residual {self.residual_ms:.3f} ms rms" if self.residual_ms is not None else ""
        return f"{head}: {detail} ({how}{residual})"


@dataclass
class MergeReport:
    files: list[MergedFile] = field(default_factory=list)
    shift_s: float = 0.0  # added to every time, so that none falls before the clock's zero

    def to_text(self) -> str:
        lines = [f.to_text() for f in self.files]
        if self.shift_s:
            lines.append(f"every time shifted by +{self.shift_s:g} s, so that none falls before the clock's zero "
                         f"(a file starts before the reference's zero)")
        return "\n".join(lines)


def parse_clock_options(values, what: str, unit: str) -> dict[str, float]:
    """``SEG=VALUE`` options as a dict."""
    out = {}
    for v in values:
        seg, sep, number = v.partition("=")
        try:
            if not sep or not seg:
                raise ValueError
            out[seg] = float(number)
        except ValueError:
            raise ArmtrackError(f"--{what} {v}: give SEGMENT={unit.upper()}, e.g. forearm=2.5") from None
    return out


def _read(path: str):
    rec = read_mcap(path, (), raw=True, hash_input=True, types=["sensor_msgs/msg/Imu"])
    segments = resolve_segments(rec, None, required=True)
    return rec, segments


def merge_files(sources: list[str], output: str, *, sync: str | None = None, offsets: dict | None = None,
                drifts: dict | None = None, reference: str | None = None, arguments: dict | None = None,
                names: list[str] | None = None) -> MergeReport:
    """Merge ``sources`` into ``output`` (see the module docstring).

    names: what to call the sources in messages and in the merge record (default: their paths;
    ``import`` of several CSVs names the CSVs, not its temporary files; the record's SHA-256 is
    then the imported recording's, and the import's provenance, carried along, has the CSV's).
    """
    offsets, drifts = dict(offsets or {}), dict(drifts or {})
    if len(sources) < 2:
        raise ArmtrackError("merge takes two recordings or more")
    if sync is not None and sync not in SYNC:
        raise ArmtrackError(f"--sync must be one of {', '.join(SYNC)}")
    if sync is None and not offsets and not drifts:
        raise ArmtrackError("how are the clocks aligned? Give --sync tap (the sensors tapped together at the start and "
                            "the end), --sync motion (the segments moved together for a while), --offset SEG=S "
                            "[--drift SEG=PPM], or --sync none if the recordings share one clock")
    if len({os.path.abspath(s) for s in sources}) != len(sources):
        raise ArmtrackError("the same recording is given twice")
    read = [_read(s) for s in sources]
    if names is not None:
        for (rec, _), name in zip(read, names):
            rec.source = name
        sources = list(names)
    owner: dict[str, str] = {}
    for (rec, segments), source in zip(read, sources):
        for seg in segments:
            if seg in owner:
                raise ArmtrackError(f"segment {seg} is in both {owner[seg]} and {source}: each segment must come from "
                                    f"one recording (import one of them with another --segment name)")
            owner[seg] = source
    topic_owner: dict[str, str] = {}
    for (rec, _), source in zip(read, sources):
        for topic in rec.channels:
            if topic in topic_owner and topic != LOG_TOPIC:
                raise ArmtrackError(f"topic {topic} is in both {topic_owner[topic]} and {source}; merge keeps every "
                                    f"topic of every file, so their names must differ")
            topic_owner.setdefault(topic, source)
    for seg in [*offsets, *drifts]:
        if seg not in owner:
            raise ArmtrackError(f"--offset/--drift {seg}: no such segment (the files have {', '.join(sorted(owner))})")
    ref_index = 0
    if reference is not None:
        if reference not in owner:
            raise ArmtrackError(f"--reference {reference}: no such segment (the files have {', '.join(sorted(owner))})")
        ref_index = sources.index(owner[reference])
    ref_rec, ref_segments = read[ref_index]
    for seg in ref_segments:
        if seg in offsets or seg in drifts:
            raise ArmtrackError(f"--offset/--drift {seg}: {seg} is on the reference clock; give the other file's "
                                f"segments, or choose another --reference")
    ref_seg = sorted(ref_segments)[0]
    ref_imu = ref_rec.topic(ref_segments[ref_seg].imu)
    epoch = int(ref_imu.t[0])
    report = MergeReport()
    maps = []
    for i, ((rec, segments), source) in enumerate(zip(read, sources)):
        if i == ref_index:
            clock, entry = ClockMap.identity(epoch), MergedFile(source, sorted(segments), sorted(rec.channels),
                                                                ClockMap.identity(epoch), "reference")
        else:
            seg = sorted(segments)[0]
            given_offset = next((offsets[s] for s in segments if s in offsets), None)
            given_drift = next((drifts[s] for s in segments if s in drifts), None)
            imu = rec.topic(segments[seg].imu)
            entry = _align(source, sync, ref_rec.source, ref_imu, ref_segments[ref_seg], imu, segments[seg], epoch,
                           given_offset, given_drift)
            entry.segments, entry.topics = sorted(segments), sorted(rec.channels)
            clock = entry.clock
            _check_overlap(ref_rec.source, ref_imu.t, source, clock.to_reference(imu.t), entry)
        entry.sha256 = rec.sha256
        report.files.append(entry)
        maps.append(clock)
    _write(output, read, maps, report, {"sync": sync, "offset": offsets, "drift": drifts, "reference": reference,
                                        **(arguments or {})})
    return report


def _align(source, sync, ref_source, ref_imu, ref_topics, imu, topics, epoch, offset, drift) -> MergedFile:
    """How ``source``'s clock reads against the reference's."""
    t_ref = (ref_imu.t - epoch) / 1e9
    t_file = (imu.t - epoch) / 1e9
    if sync in (None, "none"):
        clock = ClockMap(offset or 0.0, drift or 0.0, epoch)
        return MergedFile(source, [], [], clock, "given" if offset is not None or drift is not None else "none")
    if sync == "tap":
        acc_ref = ref_imu["linear_acceleration"] * ref_topics.accel_scale
        acc = imu["linear_acceleration"] * topics.accel_scale
        taps_ref, taps = find_taps(t_ref, acc_ref), find_taps(t_file, acc)
        need = 1 if drift is not None else 2
        for name, found in ((ref_source, taps_ref), (source, taps)):
            if len(found) < need:
                raise ArmtrackError(
                    f"--sync tap: found {len(found)} tap{'s' if len(found) != 1 else ''} in {name}"
                    f"{' (at ' + ', '.join(f'{t:.2f}' for t in found) + ' s)' if len(found) else ''}; tap the "
                    f"sensors together sharply at the start and at the end, or use --sync motion, or give "
                    f"--offset SEG=S and --drift SEG=PPM")
        ref_events, file_events = _match_taps(taps_ref, taps, source, ref_source, drift)
        clock, _ = fit_clock(ref_events, file_events, epoch, drift=drift is None, drift_ppm=drift or 0.0)
        on_ref = clock.reference_s(t_file)
        residual = tap_residual(t_ref, acc_ref, on_ref, acc, ref_events)
        return MergedFile(source, [], [], clock, "tap", float(np.sqrt(np.mean(residual ** 2)) * 1e3),
                          len(ref_events), float(ref_events[-1] - ref_events[0]))
    gyro_ref = ref_imu["angular_velocity"] * ref_topics.gyro_scale
    gyro = imu["angular_velocity"] * topics.gyro_scale
    lags = motion_lags(t_ref, gyro_ref, t_file, gyro)
    keep = robust_line(lags.t_s, lags.lag_s) if len(lags.t_s) >= 2 else np.zeros(len(lags.t_s), bool)
    span = float(np.ptp(lags.t_s[keep])) if keep.sum() > 1 else 0.0
    if keep.sum() < MIN_WINDOWS or span < MIN_SPAN_S:
        raise ArmtrackError(
            f"--sync motion: too little common motion between {ref_source} and {source} ({int(keep.sum())} of "
            f"{lags.windows} windows match, over {span:.0f} s; at least {MIN_WINDOWS} over {MIN_SPAN_S:.0f} s are "
            f"needed); move the segments together for a while (swing the whole arm, the elbow still), or use "
            f"--sync tap, or give --offset SEG=S and --drift SEG=PPM")
    t = lags.t_s[keep]
    clock, residual = fit_clock(t, t + lags.lag_s[keep], epoch, drift=drift is None, drift_ppm=drift or 0.0,
                                weights=window_weights(lags.correlation[keep]))
    return MergedFile(source, [], [], clock, "motion", float(np.sqrt(np.mean(residual ** 2)) * 1e3), int(keep.sum()),
                      span)


def _match_taps(taps_ref: np.ndarray, taps: np.ndarray, source: str, ref_source: str, drift) -> tuple:
    """The taps of the two files that are the same knocks: every tap when the sequences agree,
    else the first and the last of each."""
    if len(taps_ref) == len(taps):
        pairs = (taps_ref, taps)
    elif drift is not None:
        pairs = (taps_ref[:1], taps[:1])
    else:
        pairs = (taps_ref[[0, -1]], taps[[0, -1]])
    ref_events, file_events = pairs
    if len(ref_events) >= 2:
        # the knocks' spacings agree on both clocks up to the drift: a missed or extra tap shows here
        scale = (file_events[-1] - file_events[0]) / (ref_events[-1] - ref_events[0])
        misfit = np.abs((file_events - file_events[0]) - scale * (ref_events - ref_events[0]))
        if abs(scale - 1) > 1e-3 or misfit.max() > TAP_MATCH_S:
            raise ArmtrackError(
                f"--sync tap: the taps of {source} (at {', '.join(f'{t:.2f}' for t in taps)} s) do not match those of "
                f"{ref_source} (at {', '.join(f'{t:.2f}' for t in taps_ref)} s); tap both sensors together, the same "
                f"times in each, or use --sync motion, or give --offset SEG=S and --drift SEG=PPM")
    return ref_events, file_events


def _check_overlap(ref_source, t_ref, source, t_mapped, entry: MergedFile) -> None:
    a0, a1 = int(t_ref[0]), int(t_ref[-1])
    b0, b1 = int(t_mapped[0]), int(t_mapped[-1])
    if min(a1, b1) <= max(a0, b0):
        raise ArmtrackError(
            f"{source} does not overlap {ref_source} in time once aligned (offset {entry.clock.offset_s:+.3f} s): "
            f"{ref_source} covers 0.0 to {(a1 - a0) / 1e9:.1f} s, {source} {(b0 - a0) / 1e9:.1f} to "
            f"{(b1 - a0) / 1e9:.1f} s on the reference clock; check --offset, or the files")


def _stamp_words(block: MessageBlock, topic: str) -> np.ndarray:
    """Each payload's header stamp as (n, 2) little-endian uint32 words, sec and nanosec (bytes
    4-12, after the CDR encapsulation header): a view into ``block.data`` where the payloads are
    of one size and back to back (the usual case), else a copy (write it back with
    :func:`_put_stamp_words`)."""
    if not len(block):
        return np.zeros((0, 2), "<u4")
    if not np.isin(block.data[block.offsets + 1], (1, 3)).all():
        raise ArmtrackError(f"topic {topic}: big-endian CDR messages; merge maps little-endian ones only")
    if (block.lengths < 12).any():
        raise ArmtrackError(f"topic {topic}: a message too short to hold its header stamp")
    size = int(block.lengths[0])
    regular = (block.offsets[0] == 0 and (block.lengths == size).all()
               and (block.offsets == np.arange(len(block), dtype=np.int64) * size).all()
               and len(block.data) >= size * len(block))
    if regular:
        rows = block.data[:size * len(block)].reshape(len(block), size)
        return rows[:, 4:12].view("<u4")
    return block.data[block.offsets[:, None] + 4 + np.arange(8)].view("<u4").reshape(-1, 2)


def _put_stamp_words(block: MessageBlock, words: np.ndarray) -> None:
    if not np.shares_memory(words, block.data):
        block.data[block.offsets[:, None] + 4 + np.arange(8)] = words.view(np.uint8).reshape(-1, 8)


def header_stamps(block: MessageBlock, topic: str) -> np.ndarray:
    """The header stamps of a block's messages, int64 ns."""
    words = _stamp_words(block, topic)
    return words[:, 0].astype(np.int32).astype(np.int64) * 1_000_000_000 + words[:, 1]


def map_block(block: MessageBlock, clock: ClockMap, stamps: np.ndarray | None, topic: str,
              shift_ns: int = 0) -> MessageBlock:
    """``block``'s times on the reference clock (plus ``shift_ns``), in place: log and publish
    times, and the header stamp inside each payload (``stamps``: those stamps, or None for a
    topic without one)."""
    if stamps is not None and len(block):
        if not block.data.flags.writeable:
            block = MessageBlock(block.data.copy(), block.offsets, block.lengths, block.log_time,
                                 block.publish_time, block.sequence)
        mapped = clock.to_reference(stamps) + shift_ns
        sec, nsec = np.divmod(mapped, 1_000_000_000)
        words = _stamp_words(block, topic)
        words[:, 0] = sec.astype(np.int32).view(np.uint32)
        words[:, 1] = nsec
        _put_stamp_words(block, words)
    return MessageBlock(block.data, block.offsets, block.lengths, clock.to_reference(block.log_time) + shift_ns,
                        clock.to_reference(block.publish_time) + shift_ns, block.sequence)


def needed_shift(read, maps, stamps) -> int:
    """Whole seconds to add to every time so that none falls before the clock's zero (0 unless
    a file starts before the reference and the reference's clock starts near its zero)."""
    earliest = 0
    for (rec, _), clock in zip(read, maps):
        for topic, block in rec.raw.items():
            if not len(block):
                continue
            first = [int(block.log_time.min()), int(block.publish_time.min())]
            if stamps.get(topic) is not None:
                first.append(int(stamps[topic].min()))
            earliest = min(earliest, int(clock.to_reference(np.asarray(first)).min()))
    return 0 if earliest >= 0 else -(earliest // 1_000_000_000) * 1_000_000_000


#: the types that hold a stamp (sec int32, nanosec uint32) where they start
TIME_TYPES = {"std_msgs/msg/Header", "builtin_interfaces/msg/Time"}


def stamp_kind(channel) -> str:
    """Where a topic's messages hold their time: ``first`` (a Header or a Time as the first
    field: its stamp at bytes 4-12), ``nested`` (stamps further in, e.g. /tf's transforms),
    or ``none`` (only the log time)."""
    try:
        defs = _defs_for(channel)
    except ArmtrackError:
        return "none"
    main = defs.get(normalize_type_name(channel.schema.name))
    if main is None:
        return "none"
    types = [normalize_type_name(f.type) for f in main.fields]
    if types and types[0] in TIME_TYPES and main.fields[0].array_size is None:
        return "first"
    return "nested" if any(normalize_type_name(name) in TIME_TYPES for name in defs if name != main.name) else "none"


def _write(output, read, maps, report: MergeReport, options: dict) -> None:
    mapping = {seg: s for _, segments in read for seg, s in segments.items()}
    kinds = {topic: stamp_kind(ch) for rec, _ in read for topic, ch in rec.channels.items()}
    stamps = {topic: header_stamps(rec.raw[topic], topic) if kinds[topic] == "first" else None
              for rec, _ in read for topic in rec.channels}
    report.shift_s = needed_shift(read, maps, stamps) / 1e9
    shift = int(round(report.shift_s * 1e9))
    for (rec, _), entry in zip(read, report.files):
        nested = [t for t in rec.channels if kinds[t] == "nested"]
        if nested and (entry.method != "reference" or shift):
            raise ArmtrackError(f"topic {nested[0]} of {entry.source} holds its stamps inside its messages "
                                f"({rec.channels[nested[0]].schema.name}); merge cannot map those: leave the topic "
                                f"out, or make its file the --reference")
    with atomic_output(output) as f:
        w = McapWriter(f)
        seen_attachments: dict[str, bytes] = {}
        logs = []
        for (rec, _), clock, entry in zip(read, maps, report.files):
            for topic, ch in rec.channels.items():
                block = rec.raw[topic]
                if entry.method != "reference" or shift:
                    block = map_block(block, clock, stamps[topic], topic, shift)
                if topic == LOG_TOPIC:
                    logs.append((ch, block))
                    continue
                s = ch.schema
                cid = w.add_channel(topic, s.name if s else "", s.encoding if s else "", s.data if s else b"",
                                    ch.message_encoding, ch.metadata)
                w.write_block(cid, block)
            for name, values in rec.metadata:
                if name != RECORD:  # one mapping for the merged file, below
                    w.add_metadata(name, values)
            stem = os.path.splitext(os.path.basename(entry.source))[0]
            for a in rec.attachments:
                if a.name in seen_attachments and seen_attachments[a.name] != a.data:
                    w.add_attachment(f"{stem}/{a.name}", a.data, a.media_type, a.log_time, a.create_time)
                elif a.name not in seen_attachments:
                    seen_attachments[a.name] = a.data
                    w.add_attachment(a.name, a.data, a.media_type, a.log_time, a.create_time)
        if logs:
            ch = logs[0][0]
            s = ch.schema
            cid = w.add_channel(LOG_TOPIC, s.name if s else "", s.encoding if s else "", s.data if s else b"",
                                ch.message_encoding, ch.metadata)
            w.write_block(cid, MessageBlock.concatenate([b for _, b in logs]))
        if not own_layout(mapping):
            w.add_metadata(RECORD, segments_record(mapping))
        w.add_metadata(MERGE_RECORD, {
            "reference": next(e.source for e in report.files if e.method == "reference"),
            "shift_s": str(report.shift_s),
            "files": json.dumps([{"source": e.source, "sha256": e.sha256, "segments": e.segments, "topics": e.topics,
                                  "method": e.method, "offset_s": e.clock.offset_s, "drift_ppm": e.clock.drift_ppm,
                                  "epoch_ns": e.clock.epoch_ns, "residual_ms": e.residual_ms, "events": e.events}
                                 for e in report.files]),
        })
        w.add_metadata("armtrack.provenance", provenance("merge", options, {e.source: e.sha256 for e in report.files}))
        w.finish()


def import_and_merge(sources: list[list], segments: list[str], output: str, repeated_stamps: str = "error",
                     **sync) -> tuple[list, MergeReport]:
    """Several CSV recordings, one per segment (``sources``: each one's (file, mapping) pairs, as
    :func:`~armtrack.formats.tables.presets.export_sources` gives them), imported (``repeated_stamps``
    as import_sources takes it) and merged into ``output`` with ``sync`` (merge_files' keywords).
    Returns the import reports and the merge's."""
    import tempfile

    from armtrack.formats.tables.csv_import import import_sources

    if len(sources) != len(segments):
        raise ArmtrackError(f"{len(sources)} recordings and {len(segments)} --segment: give one --segment per "
                            f"recording, in the same order")
    with tempfile.TemporaryDirectory(prefix="armtrack-import-") as scratch:
        paths, reports = [], []
        for pairs, seg in zip(sources, segments):
            paths.append(os.path.join(scratch, f"{seg}.mcap"))
            reports.append(import_sources(pairs, seg, paths[-1], repeated_stamps))
        names = [str(pairs[0][0]) for pairs in sources]
        return reports, merge_files(paths, output, names=names, **sync)
