"""``armtrack fuse`` in bounded memory: read, fuse and write a recording a few chunks at a time.

On an indexed MCAP file in armtrack's own layout (what ``simulate``, ``capture``, ``import`` and
``calibrate`` write), the sensor topics' chunks are read in time order
(:class:`~armtrack.formats.mcap.chunk_stream.ChunkStream`), each segment's inputs assembled
(:class:`~armtrack.pipeline.fuse_feed.SegmentFeed`), the forward filters fed
(:class:`~armtrack.fusion.arm_stream.ArmStream`, :class:`~armtrack.fusion.arm_stream.SegmentStream`),
and their output written as it comes, while the input's chunks are copied through as byte
ranges. Memory holds a few chunks of each topic, whatever the recording's length.

The filters of one block run on both cores: each free IMU, each uncompensated segment, and
the compensated arm's two halves (the forearm's half of a block beside the upper arm's half of
the next).

Everything else (a bag, stdin, a file without a summary, the smoother, and what
:class:`~armtrack.pipeline.fuse_feed.NeedsWholeRecording` names) is fused from the whole
recording by :func:`armtrack.pipeline.fuse.fuse_file`, with the same result.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from armtrack.arm import ArmGeometry
from armtrack.calibration.field_check import evenly_spread
from armtrack.formats.mcap.chunk_stream import NotIndexedError
from armtrack.formats.mcap.reader import _hash_in_background as hash_in_background
from armtrack.formats.mcap.topic_blocks import chunk_steps, read_index
from armtrack.formats.sources import is_bag_path
from armtrack.fusion.arm import SegmentInput
from armtrack.fusion.arm_stream import ArmStream, SegmentStream, StreamOutput, samples
from armtrack.fusion.settings import FusionSettings
from armtrack.pipeline.fuse_feed import NeedsWholeRecording, SegmentFeed, field_samples, sensor_topics
from armtrack.pipeline.segments import own_layout, resolve_segments
from armtrack.pipeline.stage_io import is_stdin

#: new messages the writer holds before it writes them as chunks (about 20 MB of them)
FLUSH_MESSAGES = 200_000
#: the arm's two segments
ARM_SEGMENTS = ("upper_arm", "forearm")
#: samples of a segment handed to the filters at a time (about 2.7 min at 200 Hz): per-block costs
#: vanish beside the samples', and a block's arrays stay a few MB
BLOCK_SAMPLES = 1 << 15


@dataclass
class FuseJob:
    """What fuse_file settled before reading the data: which filters, with which settings."""

    modes: tuple[str, ...]  # "on", "off"
    settings: FusionSettings  # the compensated arm's
    free_settings: FusionSettings  # an IMU with no lever arm known
    geometry: ArmGeometry | None
    arm_free_settings: FusionSettings | None = None  # an arm segment's with no lever arm known (else free_settings)

    @property
    def off_settings(self) -> FusionSettings:
        """The arm's segments without lever-arm compensation."""
        return self.settings.uncompensated()

    def arm_free(self, seg: str, segments) -> bool:
        """Is ``seg``, fused as a free IMU among ``segments``, an arm segment: both arm segments
        there (two sensors on an arm, no geometry known)? Else it is a hand-held IMU (one sensor,
        whatever its name)."""
        return self.arm_free_settings is not None and seg in ARM_SEGMENTS and set(ARM_SEGMENTS) <= set(segments)

    def free_for(self, seg: str, segments) -> FusionSettings:
        """The settings of ``seg`` fused as a free IMU among ``segments`` (:meth:`arm_free`)."""
        return self.arm_free_settings if self.arm_free(seg, segments) else self.free_settings


def read_structure(source, segment_map, smoother: bool):
    """The recording's channels, metadata, attachments and chunk ranges, with no message
    decoded, and its segments; raises NeedsWholeRecording where streaming does not apply.

    Returns the recording and a future of its SHA-256, which another core computes meanwhile.
    """
    if smoother or segment_map or is_stdin(source) or is_bag_path(source):
        raise NeedsWholeRecording("not a plain indexed MCAP file")
    # the hash first: it runs on another core while the structure is read and numba loads
    hashing = hash_in_background(os.fspath(source))
    try:
        rec = read_index(source)  # the whole read names what is wrong, or reads it another way
    except NotIndexedError as e:
        raise NeedsWholeRecording(str(e)) from None
    try:
        mapping = resolve_segments(rec, {}, required=True)
    except Exception:  # noqa: BLE001 - the whole read gives the error, or maps from the data
        raise NeedsWholeRecording("segments mapped from the data") from None
    if not own_layout(mapping):
        raise NeedsWholeRecording("segments under other names")
    rec.segments = mapping
    return rec, hashing


def segment_topics(rec, seg: str, cal: dict | None) -> tuple[SegmentFeed, bool]:
    """A segment's feed, and whether it has a field (as fuse_file's whole read decides)."""
    counts = rec.message_counts
    imu, raw, mag, sat = sensor_topics(rec.channels, seg)
    if counts.get(imu, 0) < 2:
        raise NeedsWholeRecording("too few samples")
    calibrated = imu != f"/{seg}/imu"
    mag = mag if counts.get(mag, 0) >= 2 else None
    seg_cal = None if calibrated or cal is None else cal.get("segments", {}).get(seg)
    return SegmentFeed(imu, raw if raw != imu else None, mag, sat, seg_cal), mag is not None


def read_fields(rec, feeds: dict[str, SegmentFeed]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per segment with a field, the samples its judgement takes (the messages at
    :func:`armtrack.calibration.field_check.evenly_spread` of the topic's count; stamps and values
    as the filter takes them, :func:`armtrack.pipeline.fuse_feed.field_samples`): a first pass over
    the field topics' chunks alone (a few % of a recording), decoding only those messages, before
    the filters start."""
    topics = sorted({feed.topics["mag"] for feed in feeds.values() if feed.topics["mag"]})

    def read(topic: str) -> tuple[np.ndarray, np.ndarray]:
        picks = {topic: evenly_spread(rec.message_counts.get(topic, 0))}
        got = [(p.t, p["magnetic_field"]) for step in _chunk_steps(rec, [topic], {topic: {"magnetic_field"}}, picks)
               for p in step.pieces.values()]
        t = np.concatenate([g[0] for g in got]) if got else np.zeros(0, np.int64)
        if (np.diff(t) <= 0).any():  # the whole read judges the field as it repairs it
            raise NeedsWholeRecording("field stamps out of order")
        return t, (np.concatenate([g[1] for g in got]) if got else np.zeros((0, 3)))

    # lz4 and the decoding kernels release the GIL: a topic per core
    with ThreadPoolExecutor(max_workers=max(1, min(len(topics), 2, os.cpu_count() or 1))) as pool:
        picked = dict(zip(topics, pool.map(read, topics)))
    return {seg: field_samples(feed.topics["mag"], *picked[feed.topics["mag"]], feed.cal)
            for seg, feed in feeds.items() if feed.topics["mag"]}


def _chunk_steps(rec, topics: list[str], fields: dict[str, set[str]], pick: dict[str, np.ndarray] | None = None):
    """:func:`~armtrack.formats.mcap.topic_blocks.chunk_steps`; a chunk that cannot be streamed
    means the whole read."""
    try:
        yield from chunk_steps(rec, topics, fields, pick)
    except NotIndexedError as e:
        raise NeedsWholeRecording(str(e)) from None


def _rows(x: SegmentInput):
    return samples(x.t_s, x.gyro, x.acc, x.mag, x.acc_ok, x.mag_ok, x.gyro_saturated)


class FilterBank:
    """Every forward filter of the stage, fed a block of each segment at a time.

    Outputs are keyed (segment, kind), kind ``free``, ``compensated`` or ``uncompensated``.
    """

    def __init__(self, segments: list[str], has_mag: dict[str, bool], job: FuseJob):
        arm = job.geometry is not None and {"upper_arm", "forearm"} <= set(segments)
        self.free = {seg: SegmentStream(job.free_for(seg, segments), has_mag=has_mag[seg]) for seg in segments
                     if not (arm and seg in ARM_SEGMENTS)}
        self.arm = (ArmStream(job.geometry, job.settings, upper_mag=has_mag["upper_arm"],
                              forearm_mag=has_mag["forearm"]) if arm and "on" in job.modes else None)
        self.off = ({seg: SegmentStream(job.off_settings, has_mag=has_mag[seg]) for seg in ("upper_arm", "forearm")}
                    if arm and "off" in job.modes else {})
        self.upper_out: StreamOutput | None = None  # the upper arm's half done, the forearm's not
        self.forearm_rows = None
        self.running: dict = {}  # the filters' futures of the last push
        self.pool = ThreadPoolExecutor(max_workers=min(2, os.cpu_count() or 1))

    def kinds(self) -> dict[str, list[str]]:
        out: dict[str, list[str]] = {}
        for seg in self.free:
            out.setdefault(seg, []).append("free")
        if self.arm is not None:
            for seg in ("upper_arm", "forearm"):
                out.setdefault(seg, []).append("compensated")
        for seg in self.off:
            out.setdefault(seg, []).append("uncompensated")
        return out

    def push(self, blocks: dict[str, SegmentInput | None]) -> dict[tuple[str, str], StreamOutput]:
        """Start filtering a block of each segment; returns what the filters finished of the
        blocks before (they run on while the caller reads and writes)."""
        done = self._collect()
        rows = {seg: _rows(b) for seg, b in blocks.items() if b is not None}
        tasks = {}
        if self.arm is not None:
            if self.upper_out is not None or self.forearm_rows is not None:
                tasks["forearm", "compensated"] = self.pool.submit(self.arm.push_forearm, self.upper_out,
                                                                   self.forearm_rows)
            if "upper_arm" in rows:
                tasks["upper_arm", "compensated"] = self.pool.submit(self.arm.push_upper, rows["upper_arm"])
            self.upper_out, self.forearm_rows = None, rows.get("forearm")
        for seg, stream in self.free.items():
            if seg in rows:
                tasks[seg, "free"] = self.pool.submit(stream.push, rows[seg])
        for seg, stream in self.off.items():
            if seg in rows:
                tasks[seg, "uncompensated"] = self.pool.submit(stream.push, rows[seg])
        self.running = tasks
        return done

    def _collect(self) -> dict[tuple[str, str], StreamOutput]:
        done = {key: future.result() for key, future in self.running.items()}
        self.running = {}
        if ("upper_arm", "compensated") in done:
            self.upper_out = done["upper_arm", "compensated"]  # for the forearm's half, next
        return done

    def finish(self) -> list[dict[tuple[str, str], StreamOutput]]:
        """What every filter still holds: a list of outputs dicts, in order."""
        out = [self._collect()]
        if self.arm is not None and (self.upper_out is not None or self.forearm_rows is not None):
            out.append({("forearm", "compensated"): self.arm.push_forearm(self.upper_out, self.forearm_rows)})
        last = {}
        tasks = {(seg, "free"): self.pool.submit(s.finish) for seg, s in self.free.items()}
        tasks.update({(seg, "uncompensated"): self.pool.submit(s.finish) for seg, s in self.off.items()})
        if self.arm is not None:
            up = self.arm.finish_upper()
            last["upper_arm", "compensated"] = up
            last["forearm", "compensated"] = self.arm.finish_forearm(up)
        last.update({key: future.result() for key, future in tasks.items()})
        self.pool.shutdown()
        return out + [last]


def read_ahead(blocks, depth: int = 2):
    """The items of the iterator ``blocks``, made on another thread up to ``depth`` ahead (lz4 and
    the decoding kernels release the GIL), so that reading overlaps filtering and writing; an
    exception there is raised here, in order; stopping early stops the thread."""
    import queue
    import threading

    items: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()
    end = object()

    def produce():
        try:
            for item in blocks:
                while not stop.is_set():
                    try:
                        items.put((item, None), timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if stop.is_set():
                    return
            items.put((end, None))
        except BaseException as e:  # noqa: BLE001 - handed to the consumer, which raises it
            items.put((end, e))

    thread = threading.Thread(target=produce, name="armtrack-read", daemon=True)
    thread.start()
    try:
        while True:
            item, error = items.get()
            if error is not None:
                raise error
            if item is end:
                return
            yield item
    finally:
        stop.set()
        thread.join()


def read_blocks(rec, feeds: dict[str, SegmentFeed]):
    """Per chunk read, each segment's block of inputs that every topic now covers."""
    topics = [t for feed in feeds.values() for t in feed.topics.values() if t is not None]
    fields: dict[str, set[str]] = {}
    for feed in feeds.values():
        for topic, names in feed.fields().items():
            fields.setdefault(topic, set()).update(names)
    for step in _chunk_steps(rec, topics, fields):
        for feed in feeds.values():
            feed.push(step.pieces, step.known)
        blocks = {seg: feed.take(BLOCK_SAMPLES) for seg, feed in feeds.items()}
        if any(b is not None for b in blocks.values()):
            yield blocks
    last = {seg: feed.finish() for seg, feed in feeds.items()}
    if any(b is not None for b in last.values()):
        yield last
