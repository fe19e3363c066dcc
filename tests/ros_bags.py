"""ROS 2 bags for the tests, written by ``rosbags`` (an independent writer), with known truth.

:func:`write_bag` writes part of the bundled BROAD excerpt as a ROS IMU driver and a
motion-capture bridge would record it: ``/imu/data_raw`` (sensor_msgs/msg/Imu), ``/imu/mag``
(sensor_msgs/msg/MagneticField, tesla) and a reference of the marker body on the mocap's clock
and in its world: ``q_ref(t + tau) = A (x) q_gt(t) (x) B``, with A = q_M<-W and B = q_S<-B
(armtrack.reference's convention), every other sample.
"""

from __future__ import annotations

import copy
import shutil
from pathlib import Path

import numpy as np
import yaml

from armtrack.formats.mcap.reader import read_mcap
from armtrack.quaternion import quaternion_multiply

SAMPLE = Path(__file__).resolve().parents[1] / "sample_logs" / "broad_09_excerpt.mcap"
#: known frame rotations, [w, x, y, z]: about mixed axes, 35 and 25 deg
WORLD = np.r_[np.cos(np.radians(17.5)), np.sin(np.radians(17.5)) * np.array([0.3, -0.4, 0.866]) / np.linalg.norm([0.3, -0.4, 0.866])]
BODY = np.r_[np.cos(np.radians(12.5)), np.sin(np.radians(12.5)) * np.array([-0.7, 0.5, 0.2]) / np.linalg.norm([-0.7, 0.5, 0.2])]
#: the excerpt's samples used: still first (the filter settles), then movement
WINDOW = (6000, 14000)
EPOCH_NS = 1_700_000_000 * 10**9  # bags carry wall-clock stamps


def excerpt(window=WINDOW):
    rec = read_mcap(SAMPLE, None)
    imu, mag, gt = rec.topic("/forearm/imu"), rec.topic("/forearm/mag"), rec.topic("/truth/forearm/orientation")
    lo, hi = window
    t = imu.t[lo:hi]
    q = np.full((len(t), 4), np.nan)
    at = np.searchsorted(gt.t, t)
    hit = (at < len(gt.t)) & (gt.t[np.minimum(at, len(gt.t) - 1)] == t)
    q[hit] = gt["quaternion"][at[hit]]
    return {"t": t, "gyro": imu["angular_velocity"][lo:hi], "acc": imu["linear_acceleration"][lo:hi],
            "mag": mag["magnetic_field"][lo:hi], "truth": q}


def write_bag(path, *, storage: str = "mcap", compression: str | None = None, split: bool = False,
              tau_s: float = 0.0, world=WORLD, body=BODY, ref_type: str = "geometry_msgs/msg/PoseStamped",
              ref_topic: str = "/mocap/imu_pose", child: str = "imu_body", gyro_scale: float = 1.0,
              accel_scale: float = 1.0, mag_scale: float = 1.0, device_orientation: bool = False,
              imu_topic: str = "/imu/data_raw", mag_topic: str | None = "/imu/mag", window=WINDOW,
              repeat_every: int = 0) -> Path:
    """Write a bag folder at ``path``; returns it.

    storage: ``mcap`` or ``sqlite3``; compression: None, ``file`` or ``message`` (zstd);
    split: two files, the second holding the later half; *_scale: the driver's unit (gyro 180/pi:
    deg/s; accel 1/9.80665: g; mag 1e4: gauss, 1e6: microtesla); device_orientation: the Imu
    messages carry the truth as the device's own fusion; repeat_every: every n-th IMU message is
    sent twice (an upsampling logger).
    """
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    d = excerpt(window)
    n = len(d["t"])
    path = Path(path)
    halves = [(0, n // 2), (n // 2, n)] if split else [(0, n)]
    parts = []
    for i, (lo, hi) in enumerate(halves):
        part = path if not split else path.parent / f"{path.name}.part{i}"
        if part.exists():
            shutil.rmtree(part)
        w = Writer(part, version=8, storage_plugin=StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3)
        if compression:
            w.set_compression({"file": CompressionMode.FILE, "message": CompressionMode.MESSAGE}[compression],
                              CompressionFormat.ZSTD)
        w.open()
        ci = w.add_connection(imu_topic, "sensor_msgs/msg/Imu", typestore=ts)
        cm = w.add_connection(mag_topic, "sensor_msgs/msg/MagneticField", typestore=ts) if mag_topic else None
        cr = w.add_connection(ref_topic, ref_type, typestore=ts)
        _write_part(w, ts, T, d, lo, hi, ci, cm, cr, ref_type, child, tau_s, world, body, gyro_scale, accel_scale,
                    mag_scale, device_orientation, repeat_every)
        w.close()
        parts.append(part)
    if split:
        _join_split(path, parts)
    return path


def _write_part(w, ts, T, d, lo, hi, ci, cm, cr, ref_type, child, tau_s, world, body, gyro_scale, accel_scale,
                mag_scale, device_orientation, repeat_every):
    H, Time, Q, V3 = (T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"], T["geometry_msgs/msg/Quaternion"],
                      T["geometry_msgs/msg/Vector3"])

    def stamp(t):
        return Time(sec=int(t // 10**9), nanosec=int(t % 10**9))

    def quat(q):
        return Q(x=float(q[1]), y=float(q[2]), z=float(q[3]), w=float(q[0]))

    def vec(v):
        return V3(x=float(v[0]), y=float(v[1]), z=float(v[2]))

    z9 = np.zeros(9)
    unknown = np.r_[-1.0, np.zeros(8)]
    ref_q = quaternion_multiply(quaternion_multiply(np.broadcast_to(world, d["truth"].shape), d["truth"]),
                                np.broadcast_to(body, d["truth"].shape))
    for k in range(lo, hi):
        t = int(d["t"][k]) + EPOCH_NS
        q_dev = d["truth"][k] if device_orientation and np.isfinite(d["truth"][k]).all() else np.r_[1.0, 0, 0, 0]
        msg = T["sensor_msgs/msg/Imu"](
            header=H(stamp=stamp(t), frame_id="imu_link"), orientation=quat(q_dev),
            orientation_covariance=np.full(9, 1e-4) if device_orientation else unknown,
            angular_velocity=vec(d["gyro"][k] * gyro_scale), angular_velocity_covariance=z9,
            linear_acceleration=vec(d["acc"][k] * accel_scale), linear_acceleration_covariance=z9)
        raw = ts.serialize_cdr(msg, "sensor_msgs/msg/Imu")
        w.write(ci, t, raw)
        if repeat_every and k % repeat_every == 0:
            w.write(ci, t, raw)
        if cm is not None:
            w.write(cm, t, ts.serialize_cdr(T["sensor_msgs/msg/MagneticField"](
                header=H(stamp=stamp(t), frame_id="imu_link"), magnetic_field=vec(d["mag"][k] * mag_scale),
                magnetic_field_covariance=z9), "sensor_msgs/msg/MagneticField"))
        if k % 2 or not np.isfinite(ref_q[k]).all():
            continue
        tr = t + int(round(tau_s * 1e9))
        header = H(stamp=stamp(tr), frame_id="mocap")
        q = quat(ref_q[k])
        if ref_type == "geometry_msgs/msg/PoseStamped":
            m = T[ref_type](header=header, pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=1.0), orientation=q))
        elif ref_type == "geometry_msgs/msg/QuaternionStamped":
            m = T[ref_type](header=header, quaternion=q)
        elif ref_type in ("geometry_msgs/msg/TransformStamped", "tf2_msgs/msg/TFMessage"):
            tf = T["geometry_msgs/msg/TransformStamped"](header=header, child_frame_id=child,
                                                         transform=T["geometry_msgs/msg/Transform"](
                                                             translation=vec([0, 0, 1]), rotation=q))
            other = T["geometry_msgs/msg/TransformStamped"](header=header, child_frame_id="table",
                                                            transform=T["geometry_msgs/msg/Transform"](
                                                                translation=vec([1, 0, 0]), rotation=quat([1, 0, 0, 0])))
            m = tf if ref_type.endswith("TransformStamped") else T[ref_type](
                transforms=[other, tf] if k % 4 == 0 else [tf])
        elif ref_type == "nav_msgs/msg/Odometry":
            m = T[ref_type](header=header, child_frame_id=child,
                            pose=T["geometry_msgs/msg/PoseWithCovariance"](
                                pose=T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=1.0),
                                                                 orientation=q), covariance=np.zeros(36)),
                            twist=T["geometry_msgs/msg/TwistWithCovariance"](
                                twist=T["geometry_msgs/msg/Twist"](linear=vec([0, 0, 0]), angular=vec([0, 0, 0])),
                                covariance=np.zeros(36)))
        elif ref_type == "geometry_msgs/msg/PointStamped":  # no orientation: for the error case
            m = T[ref_type](header=header, point=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=1.0))
        else:
            raise ValueError(f"no test message for {ref_type}")
        w.write(cr, tr, ts.serialize_cdr(m, ref_type))


def _join_split(path: Path, parts: list[Path]) -> None:
    """Two bags as one split bag: their files in one folder as name_0, name_1, one metadata.yaml."""
    if path.exists():
        shutil.rmtree(path)
    path.mkdir()
    metas = [yaml.safe_load((p / "metadata.yaml").read_text()) for p in parts]
    joined = copy.deepcopy(metas[0])
    info = joined["rosbag2_bagfile_information"]
    files = []
    for i, (p, meta) in enumerate(zip(parts, metas)):
        (src,) = meta["rosbag2_bagfile_information"]["relative_file_paths"]
        name = f"{path.name}_{i}{src[len(p.name):]}"  # the storage's suffix: .mcap, .db3, .db3.zstd
        shutil.move(str(p / src), str(path / name))
        files.append(name)
        shutil.rmtree(p)
    info["relative_file_paths"] = files
    counts = {}
    for meta in metas:
        for entry in meta["rosbag2_bagfile_information"]["topics_with_message_count"]:
            counts[entry["topic_metadata"]["name"]] = counts.get(entry["topic_metadata"]["name"], 0) + entry["message_count"]
    for entry in info["topics_with_message_count"]:
        entry["message_count"] = counts[entry["topic_metadata"]["name"]]
    info["message_count"] = sum(counts.values())
    last = metas[-1]["rosbag2_bagfile_information"]
    info["duration"]["nanoseconds"] = (last["starting_time"]["nanoseconds_since_epoch"] + last["duration"]["nanoseconds"]
                                       - info["starting_time"]["nanoseconds_since_epoch"])
    info["files"] = [{"path": f, "starting_time": dict(m["rosbag2_bagfile_information"]["starting_time"]),
                      "duration": dict(m["rosbag2_bagfile_information"]["duration"]),
                      "message_count": m["rosbag2_bagfile_information"]["message_count"]} for f, m in zip(files, metas)]
    (path / "metadata.yaml").write_text(yaml.safe_dump(joined))


def write_arm_bag(source, path, names=(("upper_arm", "/imu1"), ("forearm", "/imu2")), storage: str = "sqlite3") -> Path:
    """armtrack's own two-segment recording (simulate's) re-recorded as a bag with a driver's names:
    ``/<segment>/imu`` -> ``<ns>/data_raw`` and ``/<segment>/mag`` -> ``<ns>/mag``, values as they are."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    rec = read_mcap(source, None)
    path = Path(path)
    if path.exists():
        shutil.rmtree(path)
    w = Writer(path, version=8, storage_plugin=StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3)
    w.open()
    H, Time, V3 = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"], T["geometry_msgs/msg/Vector3"]
    z9, unknown = np.zeros(9), np.r_[-1.0, np.zeros(8)]

    def vec(v):
        return V3(x=float(v[0]), y=float(v[1]), z=float(v[2]))

    for seg, ns in names:
        imu, mag = rec.topic(f"/{seg}/imu"), rec.topic(f"/{seg}/mag")
        ci = w.add_connection(f"{ns}/data_raw", "sensor_msgs/msg/Imu", typestore=ts)
        cm = w.add_connection(f"{ns}/mag", "sensor_msgs/msg/MagneticField", typestore=ts)
        for k, t in enumerate(imu.t.tolist()):
            m = T["sensor_msgs/msg/Imu"](
                header=H(stamp=Time(sec=t // 10**9, nanosec=t % 10**9), frame_id=seg),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0), orientation_covariance=unknown,
                angular_velocity=vec(imu["angular_velocity"][k]), angular_velocity_covariance=z9,
                linear_acceleration=vec(imu["linear_acceleration"][k]), linear_acceleration_covariance=z9)
            w.write(ci, int(imu.log_time[k]), ts.serialize_cdr(m, "sensor_msgs/msg/Imu"))
        for k, t in enumerate(mag.t.tolist()):
            m = T["sensor_msgs/msg/MagneticField"](header=H(stamp=Time(sec=t // 10**9, nanosec=t % 10**9), frame_id=seg),
                                                   magnetic_field=vec(mag["magnetic_field"][k]),
                                                   magnetic_field_covariance=z9)
            w.write(cm, int(mag.log_time[k]), ts.serialize_cdr(m, "sensor_msgs/msg/MagneticField"))
    w.close()
    return path
