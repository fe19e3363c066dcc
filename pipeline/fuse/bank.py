"""fuse's filters and what feeds them, a block of each segment at a time.

The sensor topics come as steps of a :class:`~armtrack.pipeline.engine.source.Source` (an
indexed file's chunks in time order, or the whole recording); each segment's inputs are
assembled (:class:`~armtrack.pipeline.fuse.feed.SegmentFeed`), the filters fed
(:class:`FilterBank`: :class:`~armtrack.fusion.arm_stream.ArmStream`,
:class:`~armtrack.fusion.arm_stream.SegmentStream`), and their output written as it comes.
Memory holds a few chunks of each topic, whatever the recording's length.

The filters of one block run on both cores: each free IMU, each uncompensated segment, and
the compensated arm's two halves (the forearm's half of a block beside the upper arm's half of
the next).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from armtrack.arm import ArmGeometry
from armtrack.calibration.field_check import evenly_spread
from armtrack.errors import ArmtrackError
from armtrack.fusion.arm import SegmentInput
from armtrack.fusion.arm_smoother import SmoothedArmStream, SmoothedSegmentStream
from armtrack.fusion.arm_stream import ArmStream, SegmentStream, StreamOutput, samples
from armtrack.fusion.settings import FusionSettings
from armtrack.pipeline.engine.read_ahead import read_ahead
from armtrack.pipeline.engine.source import NeedsWholeRecording
from armtrack.pipeline.fuse.feed import SegmentFeed, field_samples, sensor_topics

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


def segment_feed(src, seg: str, cal: dict | None) -> SegmentFeed:
    """A segment's feed from the source ``src``: its topics (:func:`sensor_topics`) and, for raw
    topics, its cal.json block."""
    imu, raw, mag, sat = sensor_topics(src.names(), seg)
    n = src.count(imu)
    if n < 2:
        if src.indexed:
            raise NeedsWholeRecording("too few samples")  # the whole read names it
        raise ArmtrackError(f"/{seg}/imu has {n} samples; fusion needs at least 2")
    calibrated = imu != f"/{seg}/imu"
    mag = mag if src.count(mag) >= 2 else None
    seg_cal = None if calibrated or cal is None else cal.get("segments", {}).get(seg)
    return SegmentFeed(seg, imu, raw if raw != imu else None, mag, sat, seg_cal, indexed=src.indexed)


def read_fields(src, feeds: dict[str, SegmentFeed]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per segment with a field, the samples its judgement takes (the messages at
    :func:`armtrack.calibration.field_check.evenly_spread` of the topic's count; stamps and values
    as the filter takes them, :func:`armtrack.pipeline.fuse.feed.field_samples`): a first pass over
    the field topics' chunks alone (a few % of a recording), decoding only those messages, before
    the filters start."""
    topics = sorted({feed.topics["mag"] for feed in feeds.values() if feed.topics["mag"]})

    def read(topic: str) -> tuple[np.ndarray, np.ndarray]:
        picks = {topic: evenly_spread(src.count(topic))}
        got = [(p.t, p["magnetic_field"]) for step in src.steps([topic], {topic: {"magnetic_field"}}, picks)
               for p in step.pieces.values()]
        t = np.concatenate([g[0] for g in got]) if got else np.zeros(0, np.int64)
        if src.indexed and (np.diff(t) <= 0).any():  # the whole read judges the field as it repairs it
            raise NeedsWholeRecording("field stamps out of order")
        return t, (np.concatenate([g[1] for g in got]) if got else np.zeros((0, 3)))

    # lz4 and the decoding kernels release the GIL: a topic per core
    with ThreadPoolExecutor(max_workers=max(1, min(len(topics), 2, os.cpu_count() or 1))) as pool:
        picked = dict(zip(topics, pool.map(read, topics)))
    return {seg: field_samples(feed.topics["mag"], *picked[feed.topics["mag"]], feed.cal)
            for seg, feed in feeds.items() if feed.topics["mag"]}


def kinds(segments: list[str], job: FuseJob) -> dict[str, list[str]]:
    """Per segment, the estimates fuse makes of it (both banks alike): ``free`` (no lever arm
    known), ``compensated`` (the arm, eqs. 9-15), ``uncompensated`` (the arm's baseline)."""
    arm = job.geometry is not None and set(ARM_SEGMENTS) <= set(segments)
    out: dict[str, list[str]] = {seg: ["free"] for seg in segments if not (arm and seg in ARM_SEGMENTS)}
    for seg in ARM_SEGMENTS if arm else ():
        out[seg] = (["compensated"] if "on" in job.modes else []) + (["uncompensated"] if "off" in job.modes else [])
    return out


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
        # a forearm the arm fuses as the baseline (no heading shared) is the uncompensated one,
        # to the bit: filtered once, its output given as both
        self.forearm_twin = self.arm is not None and not self.arm.elbow and "forearm" in self.off
        self.upper_out: StreamOutput | None = None  # the upper arm's half done, the forearm's not
        self.forearm_rows = None
        self.running: dict = {}  # the filters' futures of the last push
        self.pool = ThreadPoolExecutor(max_workers=min(2, os.cpu_count() or 1))


    def push(self, blocks: dict[str, SegmentInput | None]) -> dict[tuple[str, str], StreamOutput]:
        """Start filtering a block of each segment; returns what the filters finished of the
        blocks before (they run on while the caller reads and writes)."""
        done = self._collect()
        rows = {seg: _rows(b) for seg, b in blocks.items() if b is not None}
        tasks = {}
        if self.arm is not None:
            if not self.forearm_twin and (self.upper_out is not None or self.forearm_rows is not None):
                tasks["forearm", "compensated"] = self.pool.submit(self.arm.push_forearm, self.upper_out,
                                                                   self.forearm_rows)
            if "upper_arm" in rows:
                tasks["upper_arm", "compensated"] = self.pool.submit(self.arm.push_upper, rows["upper_arm"])
            self.upper_out, self.forearm_rows = None, None if self.forearm_twin else rows.get("forearm")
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
        if ("upper_arm", "compensated") in done and not self.forearm_twin:
            self.upper_out = done["upper_arm", "compensated"]  # for the forearm's half, next
        return self._twinned(done)

    def _twinned(self, done: dict) -> dict:
        if self.forearm_twin and ("forearm", "uncompensated") in done:
            done["forearm", "compensated"] = done["forearm", "uncompensated"]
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
            if not self.forearm_twin:
                last["forearm", "compensated"] = self.arm.finish_forearm(up)
        last.update({key: future.result() for key, future in tasks.items()})
        self.pool.shutdown()
        return out + [self._twinned(last)]


class SmoothingBank:
    """The smoother of every segment (``fuse --smoother``), as :class:`FilterBank` is the forward
    filter: fed the same blocks, it keeps them in the block store ``store`` (a
    :class:`~armtrack.pipeline.engine.spill.DiskStore` beside the output) and gives its output at
    :meth:`finish`, once the recording has been seen: each free IMU, the compensated arm (the
    upper arm smoothed, then the forearm), each uncompensated segment, on other threads."""

    def __init__(self, segments: list[str], has_mag: dict[str, bool], job: FuseJob, store):
        arm = job.geometry is not None and set(ARM_SEGMENTS) <= set(segments)
        self.arm = (SmoothedArmStream(job.geometry, job.settings, upper_mag=has_mag["upper_arm"],
                                      forearm_mag=has_mag["forearm"], store=store, key="arm")
                    if arm and "on" in job.modes else None)
        self.free = {seg: SmoothedSegmentStream(job.free_for(seg, segments), store=store, has_mag=has_mag[seg],
                                                key=f"free/{seg}") for seg in segments if not (arm and seg in ARM_SEGMENTS)}
        self.off = ({seg: SmoothedSegmentStream(job.off_settings, store=store, has_mag=has_mag[seg], key=f"off/{seg}")
                     for seg in ARM_SEGMENTS} if arm and "off" in job.modes else {})

    @staticmethod
    def bytes_per_sample(segments: list[str], has_mag: dict[str, bool], job: FuseJob) -> int:
        """What the store holds at most per sample of every segment, bytes (the segments at one
        rate; for a full disk's message)."""
        arm = job.geometry is not None and set(ARM_SEGMENTS) <= set(segments)
        total = SmoothedArmStream.bytes_per_sample(has_mag["upper_arm"], has_mag["forearm"]) if (
            arm and "on" in job.modes) else 0
        for seg in segments:
            if not (arm and seg in ARM_SEGMENTS) or "off" in job.modes:
                total += SmoothedSegmentStream.bytes_per_sample(has_mag[seg])
        return total

    def push(self, blocks: dict[str, SegmentInput | None]) -> dict:
        rows = {seg: _rows(b) for seg, b in blocks.items() if b is not None}
        if self.arm is not None and ("upper_arm" in rows or "forearm" in rows):
            self.arm.push(rows.get("upper_arm"), rows.get("forearm"))
        for seg, stream in (*self.free.items(), *self.off.items()):
            if seg in rows:
                stream.push(rows[seg])
        return {}

    def finish(self):
        """Every smoother's output, a block at a time ({(segment, kind): output}), each smoother
        running on its own thread a block or two ahead of the writing."""
        runs = []
        if self.arm is not None:
            runs.append(((seg, "compensated"), out) for seg, out in self.arm.finish())
        runs += [_keyed((seg, "free"), s.finish()) for seg, s in self.free.items()]
        runs += [_keyed((seg, "uncompensated"), s.finish()) for seg, s in self.off.items()]
        ahead = [read_ahead(run) for run in runs]
        while ahead:  # in turn, so that every smoother runs on
            for run in list(ahead):
                item = next(run, None)
                if item is None:
                    ahead.remove(run)
                    continue
                key, out = item
                yield {key: out}


def _keyed(key, outputs):
    for out in outputs:
        yield key, out


def read_blocks(src, feeds: dict[str, SegmentFeed]):
    """Per step of the source ``src``, each segment's block of inputs that every topic now covers."""
    topics = [t for feed in feeds.values() for t in feed.topics.values() if t is not None]
    fields: dict[str, set[str]] = {}
    for feed in feeds.values():
        for topic, names in feed.fields().items():
            fields.setdefault(topic, set()).update(names)
    for step in src.steps(topics, fields):
        for feed in feeds.values():
            feed.push(step.pieces, step.known)
        blocks = {seg: feed.take(BLOCK_SAMPLES) for seg, feed in feeds.items()}
        if any(b is not None for b in blocks.values()):
            yield blocks
    last = {seg: feed.finish() for seg, feed in feeds.items()}
    if any(b is not None for b in last.values()):
        yield last
