"""One segment's fusion inputs, assembled from topic pieces as they are read.

:class:`SegmentFeed` takes pieces of a segment's IMU topic (calibrated, or raw corrected with
cal.json), its field topic and its saturation topic, as a source's steps give them
(:mod:`armtrack.pipeline.engine.source`), and hands on :class:`~armtrack.fusion.arm.SegmentInput`
blocks of the IMU samples that every topic now covers:

- the field linearly interpolated at the IMU's times (a sample waits for the field sample after it);
- one heading update per field sample, at the first IMU sample at or after it (the last field
  samples, after the last IMU sample, at that sample);
- accelerometer samples that are NaN or flagged saturated left out of the observation;
- clipped rates flagged, their rail being the extreme of the whole recording.

From a file's index, what the whole recording decides better is not guessed: stamps out of
order or repeated (which the whole read repairs and logs), NaN rates (whose count the error
names), and clipped rates (whose rail is known at the recording's end) raise
:class:`~armtrack.pipeline.engine.source.NeedsWholeRecording`, and the stage starts again on
the whole recording, where the feed is given it all at once and decides.
"""

from __future__ import annotations

import numpy as np

from armtrack.calibration.cal_json import apply_sensor
from armtrack.calibration.saturation import RailTracker, rail_axes
from armtrack.errors import ArmtrackError
from armtrack.formats.mcap.chunk_stream import ALL
from armtrack.fusion.arm import SegmentInput
from armtrack.pipeline.engine.source import NeedsWholeRecording


def sensor_topics(names, seg: str) -> tuple[str, str, str, str | None]:
    """The topics fuse reads for ``seg``, among ``names``: the IMU (calibrated where there is
    one), the raw IMU (where clipping shows; the IMU itself without a raw one), the field
    (calibrated where there is one; it may be absent) and the saturation flags (or None)."""
    imu = f"/{seg}/imu/calibrated" if f"/{seg}/imu/calibrated" in names else f"/{seg}/imu"
    raw = f"/{seg}/imu" if f"/{seg}/imu" in names else imu
    mag = f"/{seg}/mag/calibrated" if f"/{seg}/mag/calibrated" in names else f"/{seg}/mag"
    saturated = f"/{seg}/imu/saturated" if f"/{seg}/imu/saturated" in names else None
    return imu, raw, mag, saturated


def field_samples(topic: str, t_ns: np.ndarray, values: np.ndarray, cal: dict | None) -> tuple[np.ndarray, np.ndarray]:
    """A field topic's finite samples (stamps, values) as the filter takes them: a raw topic
    corrected with the segment's cal.json block ``cal`` (or None)."""
    if not topic.endswith("/calibrated"):
        values = apply_sensor(values, (cal or {}).get("magnetometer"), "magnetometer")
    good = np.isfinite(values).all(axis=1)
    return (t_ns, values) if good.all() else (t_ns[good], values[good])


def field_corrected(topic: str, cal: dict | None) -> bool:
    """Whether the field of ``topic`` reaches the filter corrected (a calibrated topic, or cal.json's)."""
    return topic.endswith("/calibrated") or (cal or {}).get("magnetometer") is not None


class SegmentFeed:
    """One segment's topics in, SegmentInput blocks out.

    seg: the segment; imu: the IMU topic fused; raw: the raw IMU topic, where ``imu`` is
    calibrated (for clipping); mag, saturated: the field and saturation topics, or None; cal: the
    segment's cal.json block (raw topics) or None; indexed: the pieces come from a file's index
    (else the whole recording comes in one step); rails: track the rates' rails for
    :meth:`finish`'s check of clipping (a live view's feed, never finished, does without: the
    tracking was half the cost of a block of a few samples).
    """

    def __init__(self, seg: str, imu: str, raw: str | None, mag: str | None, saturated: str | None,
                 cal: dict | None, *, indexed: bool = True, rails: bool = True):
        self.seg = seg
        self.indexed = indexed
        self.gyro_sat: np.ndarray | None = None  # the whole recording's clipped axes (not indexed)
        self.topics = {"imu": imu, "raw": raw, "mag": mag, "saturated": saturated}
        self.cal = cal or {}
        self.known = {kind: (ALL if topic is None else -1) for kind, topic in self.topics.items()}
        self.rails = RailTracker() if rails else None
        # IMU samples calibrated, not yet handed on: (t, gyro, acc) pieces, joined when taken
        self.imu_parts: list[tuple] = []
        self.pending = 0
        self.last_t: int | None = None
        # field samples (finite ones): from the last at or before the last sample handed on
        self.field_parts: list[tuple] = [(np.zeros(0, np.int64), np.zeros((0, 3)))]
        self.last_tm: int | None = None  # the last field sample's stamp
        self.marked_until: int | None = None  # field samples up to here have their heading update
        self.saturated = np.zeros(0, np.int64)  # stamps flagged saturated, not yet passed
        self.samples = 0

    @property
    def corrected(self) -> bool:
        """Whether the field reaches the filter corrected (a calibrated topic, or cal.json's)."""
        return self.topics["mag"] is not None and field_corrected(self.topics["mag"], self.cal)

    def leave_out_field(self) -> None:
        """Fuse without the field (6-axis): its topic is not read."""
        self.topics["mag"] = None
        self.known["mag"] = ALL

    #: the columns of each topic kind that the fusion reads (the rest is not decoded)
    FIELDS = {"imu": {"angular_velocity", "linear_acceleration"}, "raw": {"angular_velocity"},
              "mag": {"magnetic_field"}, "saturated": {"data"}}

    def fields(self) -> dict[str, set[str]]:
        """Topic -> the columns this feed reads of it."""
        return {topic: self.FIELDS[kind] for kind, topic in self.topics.items() if topic is not None}

    def push(self, pieces: dict, known: dict[str, int]) -> None:
        """A step's pieces (topic -> TopicData) and how far each topic is known."""
        imu = pieces.get(self.topics["imu"])
        if imu is not None and len(imu):
            self._imu(imu)
        raw = pieces.get(self.topics["raw"]) if self.topics["raw"] else None
        if raw is not None and len(raw) and self.rails is not None:
            self.rails.push(raw["angular_velocity"])
        if not self.indexed:  # the whole recording: its rails are known now
            clipping = raw if self.topics["raw"] else imu
            if clipping is not None and imu is not None and len(clipping) == len(imu):
                self.gyro_sat = rail_axes(clipping["angular_velocity"])
        mag = pieces.get(self.topics["mag"]) if self.topics["mag"] else None
        if mag is not None and len(mag):
            self._mag(mag)
        sat = pieces.get(self.topics["saturated"]) if self.topics["saturated"] else None
        if sat is not None and len(sat):
            self.saturated = np.concatenate([self.saturated, sat.t[np.asarray(sat["data"], bool)]])
        for kind, topic in self.topics.items():
            if topic is not None:
                self.known[kind] = known[topic]

    def _imu(self, piece) -> None:
        t = piece.t
        if self.indexed and not np.array_equal(t, piece.log_time):
            raise NeedsWholeRecording("header stamps differ from log times")
        if (self.last_t is not None and t[0] <= self.last_t) or (t[1:] <= t[:-1]).any():
            steps = np.diff(t if self.last_t is None else np.concatenate(([self.last_t], t)))
            if self.indexed:
                raise NeedsWholeRecording("stamps out of order")
            raise ArmtrackError(
                f"/{self.seg}/imu: {(steps < 0).sum()} stamps go back in time and {(steps == 0).sum()} repeat; "
                f"fix the recording's clock (armtrack info shows where) before fusing")
        self.last_t = int(t[-1])
        gyro = piece["angular_velocity"]
        if not self.topics["raw"] and self.rails is not None:
            self.rails.push(gyro)
        gyro = apply_sensor(gyro, self.cal.get("gyroscope"), "gyroscope")
        if not np.isfinite(gyro).all():
            if self.indexed:
                raise NeedsWholeRecording("NaN rates")  # the error counts them over the whole recording
            raise ArmtrackError(f"/{self.seg}/imu: {int((~np.isfinite(gyro).all(axis=1)).sum())} gyro samples are "
                                f"NaN; the strapdown integration needs every rate sample")
        acc = apply_sensor(piece["linear_acceleration"], self.cal.get("accelerometer"), "accelerometer")
        self.imu_parts.append((t, gyro, acc))
        self.pending += len(t)

    def _mag(self, piece) -> None:
        tm, values = field_samples(self.topics["mag"], piece.t, piece["magnetic_field"], self.cal)
        if self.indexed and len(tm) and self.last_tm is not None and tm[0] <= self.last_tm:
            raise NeedsWholeRecording("field stamps out of order")
        if len(tm):
            self.last_tm = int(tm[-1])
            self.field_parts.append((tm, values))

    @property
    def imu_done(self) -> bool:
        return self.known["imu"] == ALL

    def take(self, at_least: int = 1) -> SegmentInput | None:
        """The IMU samples that every topic now covers, once there are ``at_least`` of them or
        the IMU topic has ended (None: not yet)."""
        n = self.pending
        if not n or (n < at_least and not self.imu_done):
            return None
        limit = ALL
        mag_done = self.known["mag"] == ALL
        if self.topics["mag"] and not mag_done:
            limit = self.last_tm if self.last_tm is not None else -1  # a field sample after each
        if self.known["saturated"] != ALL:
            limit = min(limit, self.known["saturated"])
        t = _joined(self.imu_parts)[0]
        k = len(t) if limit >= t[-1] else int(np.searchsorted(t, limit, side="right"))
        last = self.imu_done and k == n
        if last and self.topics["mag"] and not mag_done:  # later field samples land on the last one
            k, last = k - 1, False
        if k <= 0 or (k < at_least and not last and not self.imu_done):
            return None
        return self._block(k, last)

    def _block(self, k: int, last: bool) -> SegmentInput:
        t_all, gyro_all, acc_all = _joined(self.imu_parts)
        t, gyro, acc = t_all[:k], gyro_all[:k], acc_all[:k]
        self.imu_parts = [(t_all[k:], gyro_all[k:], acc_all[k:])] if k < len(t_all) else []
        self.pending -= k
        acc_ok = np.isfinite(acc).all(axis=1)
        if not acc_ok.all():
            acc = np.where(acc_ok[:, None], acc, 0.0)
        if len(self.saturated):
            acc_ok &= ~np.isin(t, self.saturated)
            self.saturated = self.saturated[self.saturated > t[-1]]
        mag = mag_ok = None
        if self.topics["mag"]:
            tm, field = _joined(self.field_parts)
            if not len(tm):
                if self.indexed:
                    raise NeedsWholeRecording("no finite field sample")
                raise ArmtrackError(f"/{self.seg}: the field has no finite sample; fuse with --magnetometer ignore")
            mag = np.stack([np.interp(t, tm, field[:, i]) for i in range(3)], axis=1)
            after = tm > self.marked_until if self.marked_until is not None else np.ones(len(tm), bool)
            marks = tm[after if last else after & (tm <= t[-1])]
            mag_ok = np.zeros(k, bool)
            mag_ok[np.clip(np.searchsorted(t, marks), 0, k - 1)] = True
            self.marked_until = int(t[-1])
            j = max(0, int(np.searchsorted(tm, t[-1], side="right")) - 1)
            self.field_parts = [(tm[j:], field[j:])]
        sat = None if self.gyro_sat is None else self.gyro_sat[self.samples:self.samples + k]
        self.samples += k
        return SegmentInput(t / 1e9, gyro, acc, mag, acc_ok, mag_ok, sat)

    def finish(self) -> SegmentInput | None:
        """What is left once every topic has ended."""
        if self.samples + self.pending < 2:
            if self.indexed:
                raise NeedsWholeRecording("too few samples")
            raise ArmtrackError(f"/{self.seg}/imu has {self.samples + self.pending} samples; fusion needs at least 2")
        if self.indexed and self.rails is not None and self.rails.clipped():  # the whole recording's rail flags the rates it fused
            raise NeedsWholeRecording("clipped rates")
        return self.take() if self.pending else None


def _joined(parts: list[tuple]) -> tuple:
    """The pieces' columns as one array each (the list then holds that one piece): joined
    when read, not at every piece, so a block's samples are copied once."""
    if len(parts) > 1:
        parts[:] = [tuple(np.concatenate(column) for column in zip(*parts))]
    return parts[0]
