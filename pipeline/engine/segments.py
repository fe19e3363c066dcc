"""Which topics are which segment's sensors, in which units: the mapping every stage shares.

armtrack's own files name a segment's sensors ``/<segment>/imu`` and ``/<segment>/mag``. A ROS 2
bag names them as its drivers do (``/imu1/data_raw``, ``/imu1/mag``). The mapping, in order of
precedence:

1. ``--segment NAME=IMU_TOPIC[,MAG_TOPIC]`` (repeatable; ``NAME=IMU_TOPIC,`` for no field);
2. the mapping an earlier stage used, from the file's ``armtrack.segments`` metadata record;
3. armtrack's own names, ``/<segment>/imu`` and ``/<segment>/mag``;
4. the common layout of ROS IMU drivers: each ``sensor_msgs/msg/Imu`` topic, with the
   ``sensor_msgs/msg/MagneticField`` topic of the same namespace, is one segment, named after
   the namespace (``/imu1/data_raw`` -> ``imu1``). Of two Imu topics in one namespace the raw
   one (``data_raw``, or the one without an orientation) is the sensor.

Units: REP 103 and REP 145 say rad/s, m/s^2 and tesla, but drivers publish deg/s, g and gauss or
microtesla too. Each segment's are told from the data (:func:`detect_units`) and converted.
An Imu message whose orientation the device filled in (its own fusion) is kept as a peer
estimate, ``/<segment>/orientation/device``.

A stage applies the mapping with :func:`apply_segments`: the segment's sensors then appear
under armtrack's names in ``Recording.topics`` (in SI), beside the recording's own topics, which
are copied through under their own names; and the stage records the mapping for the next one.
"""

from __future__ import annotations

import json
import re
from dataclasses import asdict, dataclass, replace

import numpy as np

from armtrack.device.timing import StampError, repair_stamps
from armtrack.errors import ArmtrackError
from armtrack.formats.mcap.ros2msg import normalize_type_name
from armtrack.formats.mcap.topic_data import TopicData
from armtrack.units import DEG, G, GAUSS, MICROTESLA, MILLI_G, NANOTESLA

IMU = "sensor_msgs/msg/Imu"
MAG = "sensor_msgs/msg/MagneticField"
SENSOR_TYPES = (IMU, MAG)
RECORD = "armtrack.segments"
OPTION = "--segment NAME=IMU_TOPIC,MAG_TOPIC"
#: the magnetometer's unit by the order of its field norm (the Earth's is 25-65 uT)
MAG_UNITS = (("T", 1.0, 1e-6, 1e-3), ("gauss", GAUSS, 0.05, 5.0), ("uT", MICROTESLA, 5.0, 1000.0),
             ("nT", NANOTESLA, 5e3, 1e6))
#: the gyro's unit, and its factor to rad/s
GYRO_UNITS = (("rad/s", 1.0), ("deg/s", DEG))
#: the accelerometer's unit, and its factor to m/s^2
ACCEL_UNITS = (("m/s^2", 1.0), ("g", G), ("mg", MILLI_G))


@dataclass(frozen=True)
class SegmentTopics:
    """One segment's sensors: topic names, and the factors that bring their values to SI."""

    imu: str
    mag: str | None = None
    gyro_unit: str = "rad/s"
    accel_unit: str = "m/s^2"
    mag_unit: str = "T"
    device_orientation: bool = False  # the Imu messages carry the device's own orientation

    @property
    def gyro_scale(self) -> float:
        return dict(GYRO_UNITS)[self.gyro_unit]

    @property
    def accel_scale(self) -> float:
        return dict(ACCEL_UNITS)[self.accel_unit]

    @property
    def mag_scale(self) -> float:
        return next(s for name, s, _, _ in MAG_UNITS if name == self.mag_unit)


def parse_segment_options(values) -> dict[str, tuple[str, str | None]]:
    """``["upper_arm=/imu1/data_raw,/imu1/mag", ...]`` -> {segment: (imu topic, mag topic)}."""
    out: dict[str, tuple[str, str | None]] = {}
    for value in values or ():
        m = re.fullmatch(r"([A-Za-z_][A-Za-z0-9_]*)=(/[^,]+)(?:,(/[^,]*)?)?", value.strip())
        if not m:
            raise ArmtrackError(f"--segment {value!r}: write NAME=IMU_TOPIC,MAG_TOPIC, e.g. "
                                f"upper_arm=/imu1/data_raw,/imu1/mag (NAME=IMU_TOPIC, for no magnetometer)")
        name, imu, mag = m.group(1), m.group(2), m.group(3)
        if name in out:
            raise ArmtrackError(f"--segment {name} is given twice")
        out[name] = (imu, mag or None)
    return out


def resolve_segments(rec, options: dict[str, tuple[str, str | None]] | None = None, *,
                     required: bool = True) -> dict[str, SegmentTopics]:
    """The segments of ``rec`` (read with its sensor topics decoded), by the precedence above.

    required: no IMU topic to map is an error (else: no segments).
    """
    types = {t: normalize_type_name(ch.schema.name) if ch.schema else "" for t, ch in rec.channels.items()}
    if options:
        mapping = {}
        for seg, (imu, mag) in options.items():
            for topic, kind in ((imu, IMU), (mag, MAG)):
                if topic is None:
                    continue
                if topic not in types:
                    raise ArmtrackError(f"--segment {seg}: {rec.source} has no topic {topic}; "
                                        f"{_candidates(types)}")
                if types[topic] != kind:
                    raise ArmtrackError(f"--segment {seg}: {topic} is {types[topic] or 'of no known type'}, "
                                        f"not {kind}")
            mapping[seg] = SegmentTopics(imu, mag)
        return {seg: _with_units(rec, s) for seg, s in mapping.items()}
    for values in reversed(rec.metadata_records(RECORD)):
        try:
            recorded = {seg: SegmentTopics(**json.loads(v)) for seg, v in values.items()}
        except (ValueError, TypeError):
            continue
        if all(s.imu in types for s in recorded.values()):
            return recorded
    own = sorted(t.split("/")[1] for t in types if re.fullmatch(r"/[^/]+/imu", t) and types[t] == IMU
                 and not t.startswith("/truth/"))
    if own:
        return {seg: SegmentTopics(f"/{seg}/imu", f"/{seg}/mag" if types.get(f"/{seg}/mag") == MAG else None)
                for seg in own}
    found = _driver_layout(rec, types)
    if found:
        return {seg: _with_units(rec, s) for seg, s in found.items()}
    if not required:
        return {}
    raise ArmtrackError(f"{rec.source} has no IMU topic armtrack can map to a segment; {_candidates(types)}")


def own_layout(segments: dict[str, SegmentTopics]) -> bool:
    """Every segment under armtrack's own names, in SI: the mapping need not be recorded."""
    return all(s.imu == f"/{seg}/imu" and s.mag in (None, f"/{seg}/mag") and
               (s.gyro_unit, s.accel_unit, s.mag_unit) == ("rad/s", "m/s^2", "T") and not s.device_orientation
               for seg, s in segments.items())


def apply_segments(rec, segments: dict[str, SegmentTopics]):
    """Put each segment's sensors under armtrack's names in ``rec.topics``, in SI and in time
    order; returns rec.

    Exact repeats are dropped and slightly disordered stamps sorted (each noted in
    ``rec.notes``, for ``/armtrack/log``); stamps that cannot be ordered safely are an error
    that names the first of them.
    """
    rec.segments = segments
    for seg, s in segments.items():
        imu = rec.topic(s.imu)
        imu, notes = _in_time_order(imu, ("angular_velocity", "linear_acceleration"))
        rec.notes += notes
        cols = dict(imu.columns)
        cols["angular_velocity"] = imu["angular_velocity"] * s.gyro_scale if s.gyro_scale != 1 else \
            imu["angular_velocity"]
        cols["linear_acceleration"] = imu["linear_acceleration"] * s.accel_scale if s.accel_scale != 1 else \
            imu["linear_acceleration"]
        rec.topics[f"/{seg}/imu"] = replace(imu, topic=f"/{seg}/imu", columns=cols)
        if s.device_orientation:
            rec.topics[f"/{seg}/orientation/device"] = TopicData(
                f"/{seg}/orientation/device", "geometry_msgs/msg/QuaternionStamped", imu.log_time,
                {"t": imu.t, "quaternion": imu["orientation"]}, {"frame_id": "world"})
        if s.mag is not None:
            mag, notes = _in_time_order(rec.topic(s.mag), ("magnetic_field",))
            rec.notes += notes
            mcols = dict(mag.columns)
            if s.mag_scale != 1:
                mcols["magnetic_field"] = mag["magnetic_field"] * s.mag_scale
            rec.topics[f"/{seg}/mag"] = replace(mag, topic=f"/{seg}/mag", columns=mcols)
    return rec


def _in_time_order(d: TopicData, value_columns) -> tuple[TopicData, list[str]]:
    t = d.t
    if len(t) < 2 or (np.diff(t) > 0).all():
        return d, []
    values = np.column_stack([np.asarray(d[c], float).reshape(len(t), -1) for c in value_columns])
    try:
        fix = repair_stamps(t, values)
    except StampError as e:
        raise ArmtrackError(f"{d.topic}: {e}; fix the recording's clock before using it") from None
    keep = fix.keep
    columns = {k: v[keep] if isinstance(v, np.ndarray) and v.ndim and len(v) == len(t) else v
               for k, v in d.columns.items()}
    strings = {k: v[keep] if isinstance(v, np.ndarray) and len(v) == len(t) else v for k, v in d.strings.items()}
    return replace(d, log_time=d.log_time[keep], columns=columns, strings=strings), fix.notes(d.topic)


def segments_record(segments: dict[str, SegmentTopics]) -> dict[str, str]:
    """The ``armtrack.segments`` metadata record's values: one JSON object per segment."""
    return {seg: json.dumps(asdict(s), sort_keys=True) for seg, s in segments.items()}


def detect_units(gyro: np.ndarray, acc: np.ndarray, mag: np.ndarray | None, t_s: np.ndarray) -> dict[str, str]:
    """Each sensor's unit, told from its values; ArmtrackError where none fits."""
    out = {}
    a = float(np.nanmedian(np.linalg.norm(acc, axis=1)))
    for name, scale in ACCEL_UNITS:
        if 0.6 * G < a * scale < 1.6 * G:
            out["accel_unit"] = name
            break
    else:
        raise ArmtrackError(f"the accelerometer's typical norm is {a:.4g}, which is gravity in none of m/s^2, g, mg: "
                            f"check the topic, or pick another with {OPTION}")
    out["gyro_unit"] = _gyro_unit(np.asarray(gyro, float), np.asarray(acc, float), np.asarray(t_s, float))
    if mag is not None:
        m = float(np.nanmedian(np.linalg.norm(mag, axis=1)))
        unit = next((name for name, _, lo, hi in MAG_UNITS if lo <= m <= hi), None)
        if unit is None:
            raise ArmtrackError(f"the magnetometer's typical norm is {m:.4g}, which is the Earth's field in none of "
                                f"T, gauss, uT, nT: check the topic, or leave it out (NAME=IMU_TOPIC,)")
        out["mag_unit"] = unit
    return out


def _gyro_unit(gyro, acc, t) -> str:
    """rad/s or deg/s: the scale with which the gyro turns gravity's direction as the
    accelerometer sees it turn (d g/dt = -w x g), where the sensor turns and hardly accelerates."""
    order = np.argsort(t, kind="stable")
    once = np.r_[True, np.diff(t[order]) > 0]  # repeated stamps have no derivative
    gyro, acc, t = gyro[order][once], acc[order][once], t[order][once]
    if len(t) < 20:
        return "rad/s"
    g = acc / np.linalg.norm(acc, axis=1, keepdims=True)
    dg = np.gradient(g, t, axis=0)
    calm = np.abs(np.linalg.norm(acc, axis=1) - np.nanmedian(np.linalg.norm(acc, axis=1))) < 1.0
    calm &= np.linalg.norm(dg, axis=1) > 0.05  # it turns
    if calm.sum() < 20:
        return "rad/s" if np.nanpercentile(np.linalg.norm(gyro, axis=1), 99) < 35 else "deg/s"
    costs = {unit: float(np.nanmedian(np.linalg.norm(dg[calm] + np.cross(gyro[calm] * s, g[calm]), axis=1)))
             for unit, s in GYRO_UNITS}
    return min(costs, key=costs.get)


def _with_units(rec, s: SegmentTopics) -> SegmentTopics:
    imu = rec.topic(s.imu)
    try:
        units = detect_units(imu["angular_velocity"], imu["linear_acceleration"],
                             rec.topic(s.mag)["magnetic_field"] if s.mag else None, imu.t / 1e9)
    except ArmtrackError as e:
        raise ArmtrackError(f"{s.imu}{' and ' + s.mag if s.mag else ''}: {e}") from None
    q = imu.columns.get("orientation")
    cov = imu.columns.get("orientation_covariance")
    filled = q is not None and cov is not None and len(q) > 0 and bool(np.all(np.asarray(cov)[:, 0] != -1)) and \
        bool(np.any(np.abs(np.asarray(q)[:, 1:]).sum(axis=1) > 1e-9))
    return replace(s, **units, device_orientation=filled)


def _driver_layout(rec, types: dict[str, str]) -> dict[str, SegmentTopics]:
    imus = [t for t, k in types.items() if k == IMU and not t.startswith("/truth/")]
    mags = [t for t, k in types.items() if k == MAG and not t.startswith("/truth/")]
    by_ns: dict[str, list[str]] = {}
    for t in imus:
        by_ns.setdefault(t.rsplit("/", 1)[0] or "/", []).append(t)
    out = {}
    for ns, topics in sorted(by_ns.items()):
        raw = [t for t in topics if t.endswith("data_raw")] or [t for t in topics if not _has_orientation(rec, t)]
        imu = sorted(raw or topics)[0]
        mag = [m for m in mags if (m.rsplit("/", 1)[0] or "/") == ns]
        name = re.sub(r"\W", "_", ns.strip("/").split("/")[-1] if ns != "/" else imu.strip("/").split("/")[0])
        out[name or "imu"] = SegmentTopics(imu, sorted(mag)[0] if mag else None)
    return out


def _has_orientation(rec, topic: str) -> bool:
    d = rec.topics.get(topic)
    if d is None or "orientation_covariance" not in d.columns:
        return False
    return bool(np.all(np.asarray(d["orientation_covariance"])[:, 0] != -1))


def _candidates(types: dict[str, str]) -> str:
    imus = sorted(t for t, k in types.items() if k == IMU)
    mags = sorted(t for t, k in types.items() if k == MAG)
    if not imus:
        return (f"it has no {IMU} topic (it has: {', '.join(sorted(types)) or 'no topics'})")
    return (f"Imu topics: {', '.join(imus)}; MagneticField topics: {', '.join(mags) or 'none'}; pick them with "
            f"{OPTION}")
