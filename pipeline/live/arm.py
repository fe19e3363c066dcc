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
samples after it (6-axis: none). The orientations go out as they are fused; the other topics
every :data:`OTHERS_INTERVAL_S` (:meth:`LiveArm.push`).
"""

from __future__ import annotations

import time

import numpy as np

from armtrack.arm import ArmGeometry
from armtrack.formats.mcap.schemas import no_orientation_covariance
from armtrack.formats.mcap.topic_blocks import concatenate
from armtrack.formats.mcap.topic_data import TopicData
from armtrack.fusion.arm_stream import SegmentStream, StreamOutput, samples
from armtrack.fusion.result import concatenate_results
from armtrack.kinematics.positions import arm_kinematics
from armtrack.pipeline.engine.joined import Follow, Joined
from armtrack.pipeline.fuse.bank import ARM_SEGMENTS, FuseJob, kinds
from armtrack.pipeline.fuse.feed import SegmentFeed
from armtrack.pipeline.fuse.run import fusion_columns
from armtrack.pipeline.kinematics.write import ArmWriter
from armtrack.pipeline.live.encode import TopicEncoder
from armtrack.units import MICROTESLA, STANDARD_GRAVITY

QUATERNION = "geometry_msgs/msg/QuaternionStamped"
#: s between the blocks of the topics other than the orientations, at the least: the arm's dozen
#: topics, /fusion and the raw ones cost 3 ms a block (2 sensors, the layout's topics watched),
#: whatever its length, which 20 times a second would take the live side over its share of a
#: core (20 %: the orientations' pushes take 11-14 %); the orientations go out at every push
OTHERS_INTERVAL_S = 0.1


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
        self.held: dict[str, list[TopicData]] = {}  # topic -> the pieces held for the next flush
        self.held_fusion: dict[str, list[tuple]] = {}  # segment -> (t_ns, StreamOutput) for its /fusion
        self.held_arm: dict[str, list[TopicData]] = {}  # orientation topic -> the pieces the arm has not had
        self.flushed_at = -np.inf  # when the held topics last went out (time.monotonic), s
        self.arm_topics: set[str] = set()  # the topics ArmWriter writes
        if set(ARM_SEGMENTS) <= set(segments):
            upper, forearm = (orientation_topic(seg) for seg in ARM_SEGMENTS)
            self.joined = Joined(upper, ("quaternion",), {"forearm": Follow(forearm, "quaternion", kind="quaternion")})
            self.known = {upper: -1, forearm: -1}
            self.held_arm = {upper: [], forearm: []}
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
            self.arm_topics = None  # not known: the arm is always written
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

            def declare_arm(topic, type_name):
                self.arm_topics.add(topic)
                declare(topic, type_name)

            ArmWriter(_Declaring(declare_arm), self.geometry, keep=False).write(
                np.zeros(1, np.int64), arm_kinematics(np.zeros(1), rest, rest, self.geometry), None)

    def push(self, pieces: dict, known: dict[str, int]) -> None:
        """A step: topic -> TopicData, and per topic the log time up to which it has come whole.

        The orientations go out at once, as they are fused (the view's latency is theirs); the
        other topics (the raw samples, the filters' diagnostics, the arm's dozen), each encoded
        and sent per block whatever its length, are held and go out together once
        :data:`OTHERS_INTERVAL_S` has passed since they last did (:meth:`flush`)."""
        fused = []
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
            self.fused[seg] += len(t_ns)
            fused.append((seg, t_ns, out))
        for seg, t_ns, out in fused:
            if self.joined is not None:
                topic = orientation_topic(seg)
                self.held_arm[topic].append(TopicData(topic, QUATERNION, t_ns, {"t": t_ns, "quaternion": out.result.q},
                                                      {}))
            if self._watched(f"/{seg}/fusion"):  # its columns made once per flush, not per push
                self.held_fusion.setdefault(seg, []).append((t_ns, out))
        if self.forward:
            for topic in sorted(self.raw & set(pieces)):
                if self._watched(topic):
                    self._hold(pieces[topic])
        if time.monotonic() - self.flushed_at >= OTHERS_INTERVAL_S:
            self.flush()
        tick = getattr(self.out, "tick", None)
        if tick is not None:
            tick()

    def _hold(self, piece: TopicData) -> None:
        self.held.setdefault(piece.topic, []).append(piece)

    def flush(self) -> None:
        """The topics held, and the arm of the orientations held, written now (each topic's
        pieces as one block)."""
        self.flushed_at = time.monotonic()
        for seg, parts in self.held_fusion.items():
            if parts:
                t_ns = np.concatenate([t for t, _ in parts])
                out = StreamOutput(None, concatenate_results([o.result for _, o in parts]),
                                   np.concatenate([o.epsilon_raw for _, o in parts]), None)
                self._forward(TopicData(f"/{seg}/fusion", "armtrack_msgs/msg/Fusion", t_ns,
                                        fusion_columns(t_ns, out, None), {"frame_id": seg}))
                parts.clear()
        for parts in self.held.values():
            if parts:
                self._forward(concatenate(parts))
                parts.clear()
        if self.joined is None or not any(self.held_arm.values()):
            return
        pieces = {}
        for topic, parts in self.held_arm.items():
            if parts:
                pieces[topic] = concatenate(parts)
                self.known[topic] = int(pieces[topic].t[-1])
                parts.clear()
        b = self.joined.push(pieces, self.known)
        if b is not None and (self.arm_topics is None or any(self._watched(topic) for topic in self.arm_topics)):
            self.arm_writer.write(b.t, arm_kinematics(b.t / 1e9, b.clock["quaternion"], b.values["forearm"],
                                                      self.geometry), None)

    def _watched(self, topic: str) -> bool:
        """Whether ``out`` would send the topic (a writer without ``watched`` writes everything)."""
        watched = getattr(self.out, "watched", None)
        return watched is None or watched(topic)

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
    """A throwaway arm (``make_arm(out)``, its output encoded and discarded) fed
    :data:`REHEARSAL_S` of samples at rest, so that the filters' and the encoder's kernels are
    compiled or loaded now (the encoder's once per topic shape: seconds on a fresh install)."""
    arm = make_arm(_Declaring(lambda topic, type_name: None, TopicEncoder()))
    t = np.arange(int(REHEARSAL_S * rate_hz), dtype=np.int64) * int(1e9 / rate_hz)
    n = len(t)
    pieces, known = {}, {}
    for feed in arm.feeds.values():
        for kind, topic in feed.topics.items():
            if topic is None:
                continue
            if kind == "mag":
                type_name = "sensor_msgs/msg/MagneticField"
                columns = {"t": t, "magnetic_field": np.tile([20.0, 0.0, -40.0], (n, 1)) * MICROTESLA}
            else:
                type_name = "sensor_msgs/msg/Imu"
                columns = {"t": t, "angular_velocity": np.zeros((n, 3)),
                           "linear_acceleration": np.tile([0.0, 0.0, STANDARD_GRAVITY], (n, 1))}
            pieces[topic] = TopicData(topic, type_name, t, columns, {"frame_id": feed.seg})
            known[topic] = int(t[-1])
    arm.push(pieces, known)


class _Declaring:
    """A writer that only declares the topics written to it (and, with ``encoder``, encodes them)."""

    def __init__(self, declare, encoder: TopicEncoder | None = None):
        self.declare = declare
        self.encoder = encoder

    def write_topic(self, topic: str, type_name: str, columns, *, frame_id: str = "", strings: dict | None = None,
                    **_) -> None:
        self.declare(topic, type_name)
        if self.encoder is not None:
            self.encoder.encode(topic, type_name, columns, frame_id, strings)

    def flush_behind(self) -> None:
        pass
