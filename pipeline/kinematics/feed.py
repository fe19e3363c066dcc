"""What kinematics reads of a fused recording, brought to one clock a block at a time.

Every sample is at a stamp of ``/upper_arm/orientation``: both fused orientations (the
forearm's interpolated, sign-continuous), and for the joint (:class:`JointBlock`) each sensor's
rates less the fusion's bias estimate, specific forces, and the magnetometers where the fusion
of both segments used them at that instant (its flags) and the two agree on the field's norm and
dip, so that a field one sensor sees disturbed never steers the joint.

:class:`KinematicsFeed` takes the topics' pieces as a source's steps give them
(:mod:`armtrack.pipeline.engine.source`) and hands on blocks of the stamps that every topic now
covers; the last stamp it has waits for the next (a fusion's field instant after it marks it).
Values between samples are interpolated linearly, as over the whole recording.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armtrack.calibration.cal_json import apply_sensor, load_calibration, segment_block
from armtrack.errors import ArmtrackError
from armtrack.formats.mcap.chunk_stream import ALL
from armtrack.fusion.arm import interpolate_rows
from armtrack.pipeline.engine.tracks import SignContinuity, TopicTrack
from armtrack.fusion.kernel import FLAG_MAG_USED
from armtrack.kinematics.gyro_heading import GyroHeading
from armtrack.quaternion import quaternion_normalize, vertical_from_quaternion
from armtrack.units import DEG

SEGMENTS = ("upper_arm", "forearm")
#: two fields agree when their norms differ by less than this fraction ...
FIELD_NORM_AGREE = 0.10
#: ... and their dips by less than this, rad
FIELD_DIP_AGREE = 5.0 * DEG
#: the attachment with the calibration the fusion corrected raw topics with
CALIBRATION_ATTACHMENT = "calibration.json"


@dataclass
class JointBlock:
    """Some samples at the upper arm's stamps: t_ns (n,) int64; q1, q2 (n, 4) q_W<-S; and for the
    joint (else None): w1, w2 (n, 3) rad/s; f1, f2 (n, 3) m/s^2; m1, m2 (n, 3) the fields and
    field_ok (n,) where both are trusted (None without both); q1_gyro, q2_gyro: q1, q2 with the
    heading the gyro alone gives (:mod:`armtrack.kinematics.gyro_heading`); used1, used2 (n,)
    bool: where each fusion took its field's heading."""

    t_ns: np.ndarray
    q1: np.ndarray
    q2: np.ndarray
    w1: np.ndarray | None = None
    w2: np.ndarray | None = None
    f1: np.ndarray | None = None
    f2: np.ndarray | None = None
    m1: np.ndarray | None = None
    m2: np.ndarray | None = None
    field_ok: np.ndarray | None = None
    q1_gyro: np.ndarray | None = None
    q2_gyro: np.ndarray | None = None
    used1: np.ndarray | None = None
    used2: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.t_ns)

    @property
    def t_s(self) -> np.ndarray:
        return self.t_ns / 1e9

    def columns(self, names) -> dict[str, np.ndarray]:
        """The block's arrays of those names that it has (for a block store)."""
        return {k: getattr(self, k) for k in names if getattr(self, k) is not None}

    @classmethod
    def of(cls, columns: dict[str, np.ndarray]) -> "JointBlock":
        return cls(**columns)


#: what the passes after the first read again of each block (the gyro-alone headings are the first's)
JOINT_COLUMNS = ("t_ns", "q1", "q2", "w1", "w2", "f1", "f2", "m1", "m2", "field_ok")


def topic_of(src, seg: str, kind: str) -> tuple[str | None, bool]:
    """(the segment's calibrated topic if the source has it, else the raw one, else None;
    whether it is the raw one)."""
    for name in (f"/{seg}/{kind}/calibrated", f"/{seg}/{kind}"):
        if name in src.names() and src.count(name) >= 2:
            return name, not name.endswith("calibrated")
    return None, False


def calibration_of(rec) -> dict | None:
    """The calibration the fusion corrected the raw topics with (the fused file's attachment)."""
    attachment = rec.attachment(CALIBRATION_ATTACHMENT)
    return None if attachment is None else load_calibration(attachment.data.decode(), CALIBRATION_ATTACHMENT)


class KinematicsFeed:
    """The source's topics in, :class:`JointBlock` blocks out.

    joint: read what the joint needs too (rates, forces, fields); gyro_heading: and the
    orientations with the gyro-alone heading (what the axes are fitted to); average_samples: how
    the gyros sampled (for that heading).
    """

    def __init__(self, src, *, joint: bool, average_samples: bool, gyro_heading: bool = False):
        self.joint = joint
        self.with_gyro_heading = gyro_heading
        self.orientation = {seg: TopicTrack(f"/{seg}/orientation") for seg in SEGMENTS}
        self.sign = SignContinuity()  # the forearm's, before it is interpolated
        self.imu, self.fusion, self.mag, self.blocks, self.mag_blocks = {}, {}, {}, {}, {}
        cal = calibration_of(src.rec)
        for seg in SEGMENTS if joint else ():
            imu, raw = topic_of(src, seg, "imu")
            if imu is None:
                raise ArmtrackError(f"the joint needs /{seg}/imu (rates), which {src.rec.source} lacks")
            self.imu[seg] = TopicTrack(imu)
            self.blocks[seg] = segment_block(cal, seg) if raw else {}
            fusion = f"/{seg}/fusion" if src.count(f"/{seg}/fusion") else None
            self.fusion[seg] = TopicTrack(fusion)
            mag, raw_mag = topic_of(src, seg, "mag")
            self.mag[seg] = TopicTrack(mag if fusion is not None else None)
            self.mag_blocks[seg] = segment_block(cal, seg) if raw_mag else {}
        self.fields = joint and all(self.mag[seg].topic is not None for seg in SEGMENTS)
        self.events = {seg: np.zeros(0, np.int64) for seg in self.fusion}  # field instants not yet marked
        self.headings = {seg: GyroHeading(average_samples) for seg in self.fusion}
        self.field_instants = dict.fromkeys(self.fusion, 0)  # how many there were
        self.last_t: int | None = None  # the last stamp handed on

    def gyro_heading(self) -> dict[str, bool]:
        """Per segment, once the recording has been read: whether its fusion took its field's
        heading at any instant."""
        return {seg: self.mag[seg].topic is not None and self.field_instants[seg] > 0 for seg in self.fusion}

    def topics(self) -> dict[str, set[str]]:
        """Topic -> the columns read of it."""
        out = {f"/{seg}/orientation": {"quaternion"} for seg in SEGMENTS}
        for seg in self.imu:
            out[self.imu[seg].topic] = {"angular_velocity", "linear_acceleration"}
            if self.fusion[seg].topic:
                out[self.fusion[seg].topic] = {"gyro_bias", "flags"}
            if self.mag[seg].topic:
                out[self.mag[seg].topic] = {"magnetic_field"}
        return out

    def _tracks(self):
        yield from self.orientation.values()
        for seg in self.imu:
            yield self.imu[seg]
            yield self.fusion[seg]
            yield self.mag[seg]

    def push(self, pieces: dict, known: dict[str, int]) -> JointBlock | None:
        """A step's pieces (topic -> TopicData) and how far each topic is known; the block of the
        stamps every topic now covers (None: none yet)."""
        for seg, track in self.orientation.items():
            p = pieces.get(track.topic)
            if p is not None and len(p):
                q = p["quaternion"]
                track.push(p.t, q=self.sign.push(q) if seg == "forearm" else np.asarray(q, float))
        for seg in self.imu:
            p = pieces.get(self.imu[seg].topic)
            if p is not None and len(p):
                b = self.blocks[seg]
                self.imu[seg].push(p.t, gyro=apply_sensor(p["angular_velocity"], b.get("gyroscope"), "gyroscope"),
                                   acc=np.nan_to_num(apply_sensor(p["linear_acceleration"], b.get("accelerometer"),
                                                                  "accelerometer")))
            p = pieces.get(self.fusion[seg].topic) if self.fusion[seg].topic else None
            if p is not None and len(p):
                self.fusion[seg].push(p.t, bias=np.asarray(p["gyro_bias"], float))
                at = p.t[(p["flags"] & FLAG_MAG_USED) > 0]
                self.events[seg] = np.concatenate([self.events[seg], at])
                self.field_instants[seg] += len(at)
            p = pieces.get(self.mag[seg].topic) if self.mag[seg].topic else None
            if p is not None and len(p):
                self.mag[seg].push(p.t, m=apply_sensor(p["magnetic_field"], self.mag_blocks[seg].get("magnetometer"),
                                                       "magnetometer"))
        for track in self._tracks():
            if track.topic is not None:
                track.known = known.get(track.topic, track.known)
        return self._take(final=False)

    def finish(self) -> JointBlock | None:
        for track in self._tracks():
            track.known = ALL
        return self._take(final=True)

    def _take(self, final: bool) -> JointBlock | None:
        up = self.orientation["upper_arm"]
        if not len(up.t) or (self.last_t is not None and len(up.t) == 1 and up.t[0] == self.last_t):
            return None
        limit = min(track.covered() for track in self._tracks())
        for seg, fusion in self.fusion.items():  # a stamp's rates need the bias at the IMU samples on both sides
            if fusion.topic is not None and fusion.known != ALL and len(self.imu[seg].t):
                j = int(np.searchsorted(self.imu[seg].t, fusion.covered(), side="right")) - 1
                limit = min(limit, int(self.imu[seg].t[j]) if j >= 0 else -1)
        first = 0 if self.last_t is None else int(np.searchsorted(up.t, self.last_t, side="right"))
        if final:
            stop = len(up.t)
        else:  # the last stamp covered waits: a field instant after it may still mark it
            stop = int(np.searchsorted(up.t, limit, side="left"))
            stop = min(stop, len(up.t) - 1)
        if stop <= first:
            return None
        t = up.t[first:stop]
        block = self._block(t, up.cols["q"][first:stop], final)
        self.last_t = int(t[-1])
        fusions = set(map(id, self.fusion.values()))
        for track in self._tracks():  # what the next stamps need
            if track.topic is not None and id(track) not in fusions:
                track.drop_before(self.last_t)
        for seg, fusion in self.fusion.items():  # the fusion's bias is taken at the IMU's samples kept
            if fusion.topic is not None and len(self.imu[seg].t):
                fusion.drop_before(int(self.imu[seg].t[0]))
        return block

    def _block(self, t: np.ndarray, q1: np.ndarray, final: bool) -> JointBlock:
        fore = self.orientation["forearm"]
        if not len(fore.t):
            raise ArmtrackError("the orientation topics hold fewer than 2 samples")
        q2 = quaternion_normalize(fore.at(t, "q"))
        out = JointBlock(t, q1, q2)
        if not self.joint:
            return out
        rates, forces, fields, used, gyro = {}, {}, {}, {}, {}
        for seg, q in (("upper_arm", q1), ("forearm", q2)):
            imu, fusion = self.imu[seg], self.fusion[seg]
            w = imu.cols["gyro"]
            if fusion.topic is not None:
                w = w - fusion.at(imu.t, "bias")
            rates[seg] = interpolate_rows(t, imu.t, w)
            forces[seg] = imu.at(t, "acc")
            gyro[seg] = self.headings[seg].push(t / 1e9, q, rates[seg]) if self.with_gyro_heading else None
            if fusion.topic is not None:
                events = self.events[seg]
                mine = events if final else events[events <= t[-1]]
                self.events[seg] = events[len(mine):]
                flag = np.zeros(len(t), bool)
                flag[np.clip(np.searchsorted(t, mine), 0, len(t) - 1)] = True
                used[seg] = flag
            if self.mag[seg].topic is not None:
                fields[seg] = self.mag[seg].at(t, "m")
        out.w1, out.w2 = rates["upper_arm"], rates["forearm"]
        out.f1, out.f2 = forces["upper_arm"], forces["forearm"]
        out.q1_gyro, out.q2_gyro = gyro["upper_arm"], gyro["forearm"]
        out.used1, out.used2 = used.get("upper_arm"), used.get("forearm")
        if self.fields:
            m1, m2 = fields["upper_arm"], fields["forearm"]
            n1, n2 = np.linalg.norm(m1, axis=1), np.linalg.norm(m2, axis=1)
            up1, up2 = vertical_from_quaternion(q1), vertical_from_quaternion(q2)
            dip1 = np.arcsin(np.clip(-np.einsum("ni,ni->n", m1, up1) / np.maximum(n1, 1e-300), -1, 1))
            dip2 = np.arcsin(np.clip(-np.einsum("ni,ni->n", m2, up2) / np.maximum(n2, 1e-300), -1, 1))
            agree = (np.abs(n1 - n2) <= FIELD_NORM_AGREE * np.maximum(n1, n2)) & (np.abs(dip1 - dip2) <= FIELD_DIP_AGREE)
            out.m1, out.m2, out.field_ok = m1, m2, used["upper_arm"] & used["forearm"] & agree
        return out
