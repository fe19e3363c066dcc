"""The live arm: raw sensor topics in, a block at a time; the fused arm out, as the files hold it.

:class:`LiveArm` takes the steps a source gives (topic pieces and how far each topic is known,
:mod:`armtrack.pipeline.engine.source`), from a file being replayed or from frames as a capture
parses them (:mod:`armtrack.pipeline.live.frames`), and publishes to a writer-like ``out``
(:class:`~armtrack.pipeline.live.server.LiveServer`):

- the raw sensor topics, forwarded;
- each segment's orientation (``/<segment>/orientation``) and ``/<segment>/fusion``: fuse's
  inputs (:class:`~armtrack.pipeline.fuse.feed.SegmentFeed`) and its streaming forward filter
  (:class:`~armtrack.fusion.arm_stream.SegmentStream`) with the settings of ``fuse
  --compensation off`` (:func:`armtrack.pipeline.fuse.run.fuse_job`): the lever-arm term's
  derivative would hold every sample back half its window (80 ms), which a live view cannot wait;
- the arm (joint angles, positions, ``/tf``, ``/tf_static``, ``/arm/markers``): the forearm's
  orientation at the upper arm's stamps (:class:`~armtrack.pipeline.engine.joined.Joined`),
  :func:`~armtrack.kinematics.positions.arm_kinematics`, written by kinematics' own
  :class:`~armtrack.pipeline.kinematics.write.ArmWriter`.

What a sample waits for is the filter's: the start of a piece (about 2 s of samples for its
initial attitude), then, where a field is fused, :data:`armtrack.fusion.magnetic.DELAY_AFTER`
samples after it (6-axis: none).
"""

from __future__ import annotations

import numpy as np

from armtrack.arm import ArmGeometry
from armtrack.formats.mcap.schemas import no_orientation_covariance
from armtrack.formats.mcap.topic_data import TopicData
from armtrack.fusion.arm_stream import SegmentStream, samples
from armtrack.kinematics.positions import arm_kinematics
from armtrack.pipeline.engine.joined import Follow, Joined
from armtrack.pipeline.fuse.bank import ARM_SEGMENTS, FuseJob, kinds
from armtrack.pipeline.fuse.feed import SegmentFeed
from armtrack.pipeline.fuse.run import fusion_columns
from armtrack.pipeline.kinematics.write import ArmWriter
from armtrack.units import MICROTESLA, STANDARD_GRAVITY

QUATERNION = "geometry_msgs/msg/QuaternionStamped"


def orientation_topic(seg: str) -> str:
    return f"/{seg}/orientation"


class LiveArm:
    """Every segment of ``feeds`` (segment -> SegmentFeed) fused as ``job`` says (its modes
    ``("off",)``), the arm's kinematics with ``geometry`` once both arm segments are fused;
    ``forward``: publish the raw topics given as well (the feeds' and ``others``: topic -> type,
    topics the steps carry that no feed reads)."""

    def __init__(self, out, feeds: dict[str, SegmentFeed], job: FuseJob, geometry: ArmGeometry, *,
                 forward: bool = True, others: dict[str, str] | None = None):
        self.out, self.feeds, self.forward = out, feeds, forward
        self.others = dict(others or {})
        segments = sorted(feeds)
        made = kinds(segments, job)
        self.streams = {seg: SegmentStream(job.off_settings if made[seg] == ["uncompensated"] else
                                           job.free_for(seg, segments), has_mag=feeds[seg].topics["mag"] is not None)
                        for seg in segments}
        self.raw = {t for feed in feeds.values() for t in feed.topics.values() if t is not None} | set(self.others)
        self.joined = None
        self.known: dict[str, int] = {}
        if set(ARM_SEGMENTS) <= set(segments):
            upper, forearm = (orientation_topic(seg) for seg in ARM_SEGMENTS)
            self.joined = Joined(upper, ("quaternion",), {"forearm": Follow(forearm, "quaternion", kind="quaternion")})
            self.known = {upper: -1, forearm: -1}
        self.geometry = geometry
        self.arm_writer = ArmWriter(out, geometry, keep=False)
        self.fused = dict.fromkeys(segments, 0)
        self._declare(segments)

    def _declare(self, segments) -> None:
        """Every topic this arm publishes, declared to ``out`` before the first block (where it
        can be: ``declare``): the sensors, the orientations, and the arm's topics as kinematics'
        writer writes them, found by writing one sample of the arm at rest."""
        declare = getattr(self.out, "declare", None)
        if declare is None:
            return
        for seg in segments:
            topics = self.feeds[seg].topics
            declare(topics["imu"], "sensor_msgs/msg/Imu")
            if topics["mag"] is not None:
                declare(topics["mag"], "sensor_msgs/msg/MagneticField")
            declare(orientation_topic(seg), QUATERNION)
            declare(f"/{seg}/fusion", "armtrack_msgs/msg/Fusion")
        for topic, type_name in self.others.items():
            declare(topic, type_name)
        if self.joined is not None:
            rest = np.array([[1.0, 0.0, 0.0, 0.0]])
            ArmWriter(_Declaring(declare), self.geometry, keep=False).write(
                np.zeros(1, np.int64), arm_kinematics(np.zeros(1), rest, rest, self.geometry), None)

    def push(self, pieces: dict, known: dict[str, int]) -> None:
        """A step: topic -> TopicData, and per topic the log time up to which it has come whole."""
        if self.forward:
            for topic in sorted(self.raw & set(pieces)):
                self._forward(pieces[topic])
        fused = {}
        for seg, feed in self.feeds.items():
            feed.push(pieces, known)
            block = feed.take(1)
            if block is None:
                continue
            out = self.streams[seg].push(samples(block.t_s, block.gyro, block.acc, block.mag, block.acc_ok,
                                                 block.mag_ok, block.gyro_saturated))
            if not len(out):
                continue
            t_ns = np.rint(out.rows["t"] * 1e9).astype(np.int64)
            self.out.write_topic(orientation_topic(seg), QUATERNION, {"t": t_ns, "quaternion": out.result.q},
                                 frame_id="world")
            self.out.write_topic(f"/{seg}/fusion", "armtrack_msgs/msg/Fusion", fusion_columns(t_ns, out, None),
                                 frame_id=seg)
            self.fused[seg] += len(t_ns)
            fused[orientation_topic(seg)] = TopicData(orientation_topic(seg), QUATERNION, t_ns,
                                                      {"t": t_ns, "quaternion": out.result.q}, {})
        if self.joined is not None and fused:
            self.known.update({topic: int(p.t[-1]) for topic, p in fused.items()})
            b = self.joined.push(fused, self.known)
            if b is not None:
                self.arm_writer.write(b.t, arm_kinematics(b.t / 1e9, b.clock["quaternion"], b.values["forearm"],
                                                          self.geometry), None)
        tick = getattr(self.out, "tick", None)
        if tick is not None:
            tick()

    def _forward(self, piece: TopicData) -> None:
        columns = dict(piece.columns)
        if piece.type_name == "sensor_msgs/msg/Imu" and "orientation_covariance" not in columns:
            columns["orientation_covariance"] = no_orientation_covariance(len(piece))
        frame_id = piece.strings.get("frame_id", "")
        self.out.write_topic(piece.topic, piece.type_name, columns, frame_id=frame_id if isinstance(frame_id, str)
                             else "", log_time=piece.log_time)


#: s of samples at rest that :func:`rehearse` pushes (more than a piece's start needs)
REHEARSAL_S = 3.0


def rehearse(make_arm, rate_hz: float = 200.0) -> None:
    """A throwaway arm (``make_arm(out)``, its output discarded) fed :data:`REHEARSAL_S` of
    samples at rest, so that the filters' kernels are compiled or loaded now."""
    arm = make_arm(_Declaring(lambda topic, type_name: None))
    t = np.arange(int(REHEARSAL_S * rate_hz), dtype=np.int64) * int(1e9 / rate_hz)
    n = len(t)
    pieces, known = {}, {}
    for feed in arm.feeds.values():
        for kind, topic in feed.topics.items():
            if topic is None:
                continue
            if kind == "mag":
                columns = {"t": t, "magnetic_field": np.tile([20.0, 0.0, -40.0], (n, 1)) * MICROTESLA}
            else:
                columns = {"t": t, "angular_velocity": np.zeros((n, 3)),
                           "linear_acceleration": np.tile([0.0, 0.0, STANDARD_GRAVITY], (n, 1))}
            pieces[topic] = TopicData(topic, "", t, columns, {})
            known[topic] = int(t[-1])
    arm.push(pieces, known)


class _Declaring:
    """A writer that only declares the topics written to it."""

    def __init__(self, declare):
        self.declare = declare

    def write_topic(self, topic: str, type_name: str, columns, **_) -> None:
        self.declare(topic, type_name)

    def flush_behind(self) -> None:
        pass
