"""``armtrack kinematics``: a fused file in; positions, joint angles and the arm's transforms out.

Reads ``/upper_arm/orientation`` and ``/forearm/orientation`` (``armtrack fuse``), the arm's
geometry (``--arm``, else the file's ``arm.json``, else the default arm with the lengths given),
and optionally aligns the sensors to their segments (:mod:`armtrack.kinematics.alignment`) from a still
pose and the elbow's motion. Writes, beside the input's topics:

- ``/arm/elbow``, ``/arm/wrist`` (PointStamped, m, frame ``world``), the same in the subject's
  body frame (``/arm/body/elbow``, ``/arm/body/wrist``, frame ``body``), and the sensors'
  positions ``/upper_arm/position``, ``/forearm/position``;
- ``/arm/joint_angles`` (JointState, rad, :data:`armtrack.kinematics.joint_angles.JOINT_NAMES`) and
  ``/arm/shoulder_gimbal_lock`` (BoolStamped: the ISB shoulder angles are in gimbal lock);
- ``/tf`` (TFMessage): world -> body, world -> shoulder -> upper_arm -> forearm -> hand, and
  upper_arm -> upper_arm_imu, forearm -> forearm_imu, for Foxglove's 3D panel, and
  ``/arm/markers`` (visualization_msgs/Marker, Humble's definition): the arm as a line strip;
- with ``elbow_constraint``, ``/forearm/orientation/constrained``: the forearm's orientation with
  its heading taken from the elbow's two degrees of freedom (:mod:`armtrack.kinematics.elbow_constraint`),
  which the positions and angles then use;
- the attachment ``arm.json`` with the geometry used (mounts and heading included).
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field, replace

import numpy as np

from armtrack.kinematics.alignment import POSES, align, elbow_axes, pose_segments
from armtrack.arm import ArmGeometry
from armtrack.errors import ArmtrackError
from armtrack.kinematics.joint_angles import JOINT_NAMES
from armtrack.kinematics.joint_axes import KINDS
from armtrack.kinematics.positions import ArmKinematics, arm_kinematics, rotation_z
from armtrack.quaternion import (matrix_from_quaternion, quaternion_conjugate, quaternion_from_matrix,
                                 quaternion_interpolate, quaternion_multiply, rotation_angle)
from armtrack.calibration.static_intervals import static_intervals
from armtrack.formats.io_faults import io_fault
from armtrack.formats.tables.opensim import write_sto, write_trc
from armtrack.formats.output import atomic_output
from armtrack.formats.mcap.provenance import PROVENANCE, provenance
from armtrack.pipeline.fuse import recorded_gyro_sampling
from armtrack.pipeline.joint import RECORD as JOINT_RECORD, joint_inputs, segment_rates, track_joint
from armtrack.pipeline.stage_io import read_stage_input, stage_writer

ALIGN = ("auto", "none", "motion", *POSES)
#: what --align motion fits (armtrack.kinematics.joint_axes.KINDS)
JOINT_FITS = KINDS
SEGMENTS = ("upper_arm", "forearm")
#: the shortest still stretch taken as the calibration pose, s
MIN_POSE_S = 1.0
#: how far the sensors' up directions may be from the pose's to take a still stretch for it, deg,
#: and how far the sensors' relative orientation from the pose's elbow (two mounts' worth)
POSE_MATCH_DEG = 25.0
ELBOW_MATCH_DEG = 35.0
_WRITTEN = ("/arm/elbow", "/arm/wrist", "/arm/body/elbow", "/arm/body/wrist", "/upper_arm/position",
            "/forearm/position", "/arm/joint_angles", "/arm/shoulder_gimbal_lock", "/tf", "/tf_static", "/arm/markers",
            "/forearm/orientation/constrained")


@dataclass
class KinematicsReport:
    samples: int
    geometry: ArmGeometry
    alignment: str
    notes: list[str] = field(default_factory=list)
    kinematics: ArmKinematics | None = None

    def to_text(self) -> str:
        g = self.geometry
        mounts = [np.degrees(2 * np.arccos(min(1.0, abs(m[0])))) for m in (g.upper_mount, g.forearm_mount)]
        lines = [f"{self.samples} samples; upper arm {g.upper_arm_length:.3f} m, forearm {g.forearm_length:.3f} m; "
                 f"heading {np.degrees(g.heading):.1f} deg; alignment: {self.alignment} (mounts "
                 f"{mounts[0]:.1f} / {mounts[1]:.1f} deg off)"]
        return "\n".join(lines + self.notes)


def _geometry(rec, arm_file, upper_arm_length, forearm_length) -> ArmGeometry:
    if arm_file:
        try:
            with open(arm_file) as f:
                g = ArmGeometry.from_json(f.read())
        except OSError as e:
            raise io_fault(e, arm_file, writing=False) from None
    elif rec.attachment("arm.json") is not None:
        g = ArmGeometry.from_json(rec.attachment("arm.json").data.decode())
    else:
        g = ArmGeometry()
    if upper_arm_length is not None or forearm_length is not None:
        lengths = (upper_arm_length or g.upper_arm_length, forearm_length or g.forearm_length)
        scaled = ArmGeometry.with_lengths(*lengths)
        g = replace(g, upper_arm_length=lengths[0], forearm_length=lengths[1],
                    upper_sensor=scaled.upper_sensor, forearm_sensor=scaled.forearm_sensor)
    return g


def _pose_window(rec, t_ns: np.ndarray, q1: np.ndarray, q2: np.ndarray, pose: str, pose_at: float | None) -> np.ndarray:
    """(n,) bool: the calibration pose's samples: both modules still for MIN_POSE_S, and either
    starting at ``pose_at`` s or the first such stretch that looks like the pose, taking the
    sensors as roughly along their segments: their up directions within POSE_MATCH_DEG of the
    pose's, and their relative orientation within ELBOW_MATCH_DEG of the pose's elbow."""
    still = np.ones(len(t_ns), bool)
    for seg in SEGMENTS:
        name = f"/{seg}/imu/calibrated" if f"/{seg}/imu/calibrated" in rec.topics else f"/{seg}/imu"
        if name not in rec.topics:
            raise ArmtrackError(f"finding the still pose needs /{seg}/imu, which the file lacks")
        imu = rec.topic(name)
        iv = static_intervals(imu.t / 1e9, imu["angular_velocity"], imu["linear_acceleration"])
        still &= np.interp(t_ns, imu.t, iv.mask(len(imu.t)).astype(float)) > 0.5
    t = (t_ns - t_ns[0]) / 1e9
    edges = np.diff(np.r_[0, still.astype(np.int8), 0])
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    long_enough = [(a, b) for a, b in zip(starts, stops) if t[b - 1] - t[a] >= MIN_POSE_S]
    ru_pose, rf_pose = pose_segments(pose)
    expected = [ru_pose.T @ [0.0, 0.0, 1.0], rf_pose.T @ [0.0, 0.0, 1.0]]
    rel_pose = ru_pose.T @ rf_pose
    seen = []
    for a, b in long_enough:
        if pose_at is not None:
            if t[a] - 0.5 <= pose_at <= t[b - 1]:
                window = np.zeros(len(t), bool)
                window[max(a, int(np.searchsorted(t, pose_at))):b] = True
                return window
            continue
        r1, r2 = matrix_from_quaternion(q1[a:b]), matrix_from_quaternion(q2[a:b])
        ups = [(r.transpose(0, 2, 1) @ [0.0, 0.0, 1.0]).mean(axis=0) for r in (r1, r2)]
        off = max(np.degrees(np.arccos(np.clip(u @ e / np.linalg.norm(u), -1, 1))) for u, e in zip(ups, expected))
        # the elbow too: a turn about the vertical (shoulder rotation, pronation) keeps the up directions
        rel = (r1.transpose(0, 2, 1) @ r2).mean(axis=0) @ rel_pose.T
        elbow_off = np.degrees(np.arccos(np.clip((np.trace(rel) - 1) / 2, -1, 1)))
        seen.append(f"{t[a]:.1f} s ({off:.0f} / {elbow_off:.0f} deg)")
        if off <= POSE_MATCH_DEG and elbow_off <= ELBOW_MATCH_DEG:
            window = np.zeros(len(t), bool)
            window[a:b] = True
            return window
    if pose_at is not None:
        raise ArmtrackError(f"no still pose at {pose_at:g} s: the alignment needs both sensors still for at least "
                            f"{MIN_POSE_S:g} s there")
    raise ArmtrackError(
        f"no still stretch looks like the {pose} (both sensors still for {MIN_POSE_S:g} s, tilted within "
        f"{POSE_MATCH_DEG:g} deg of it and the elbow within {ELBOW_MATCH_DEG:g} deg; still stretches, tilt / elbow: "
        f"{', '.join(seen) or 'none'}): give the pose's start with --pose-at, or record one"
    )


def kinematics_file(source, output, *, arm_file: str | None = None, upper_arm_length: float | None = None,
                    forearm_length: float | None = None, align_pose: str = "auto", pose_at: float | None = None,
                    fit_axes: bool = True, heading_deg: float | None = None, arm_out: str | None = None,
                    elbow_constraint: bool = False, joint: str = "auto", exports: dict[str, str | None] | None = None,
                    segment_map=(), arguments: dict | None = None) -> KinematicsReport:
    """Compute the arm from ``source``'s orientations and write ``output`` (see the module docstring).

    align_pose: ``none`` (arm.json's mounts), ``motion`` (the joint's axes, centre and the mounts
        from the motion alone, :mod:`armtrack.pipeline.joint`), a pose of :data:`POSES`, or
        ``auto``: arm.json's mounts where there is an arm.json (``arm_file`` or the recording's
        attachment), else from the motion (a recording of sensors strapped on by a user).
    elbow_constraint: the forearm through the joint (the joint filter), not its own heading.
    joint: with ``motion``, the joint to fit: ``auto`` (from the motion), ``hinge`` or ``elbow``.
    exports: optional extra files, ``{"csv": path, "sto": path, "trc": path}`` (None: not written).
    segment_map: ``--segment`` values, for a bag's IMU topics (:mod:`armtrack.pipeline.segments`).
    """
    if align_pose not in ALIGN:
        raise ArmtrackError(f"--align must be one of {', '.join(ALIGN)}")
    if joint not in JOINT_FITS:
        raise ArmtrackError(f"--joint must be one of {', '.join(JOINT_FITS)}")
    wanted = {f"/{s}/orientation" for s in SEGMENTS}

    def needed(topic: str) -> bool:
        parts = topic.strip("/").split("/")
        return topic in wanted or (len(parts) >= 2 and parts[0] in SEGMENTS and parts[1] in ("imu", "fusion", "mag")
                                   and not topic.endswith("saturated"))

    rec = read_stage_input(source, needed, segment_map, required=False)
    missing = sorted(wanted - set(rec.topics))
    if missing:
        raise ArmtrackError(f"{rec.source} has no {', '.join(missing)}: run armtrack fuse on it first")
    if align_pose == "auto":
        align_pose = "none" if arm_file or rec.attachment("arm.json") is not None else "motion"
    arguments = {"align": align_pose, "pose_at": pose_at, "axes": fit_axes, "heading_deg": heading_deg,
                 "arm": arm_file, "elbow_constraint": elbow_constraint, "joint": joint, "segment": list(segment_map),
                 **(arguments or {})}
    with stage_writer(output, source, rec, _WRITTEN, skip_attachments={"arm.json"}) as w:
        w.flush()  # the input's chunks start copying now, on another thread, beside the arm's computing
        arm = _arm(rec, arm_file, upper_arm_length, forearm_length, align_pose, pose_at, fit_axes, heading_deg,
                   elbow_constraint, joint)
        _write(w, rec, arm, arguments)
    if arm_out:
        with atomic_output(arm_out) as f:
            f.write(arm.geometry.to_json().encode())
    _export(arm.kinematics, exports or {})
    return KinematicsReport(len(arm.t_ns), arm.geometry, arm.method, arm.notes, arm.kinematics)


@dataclass
class _Arm:
    """What kinematics computed from a recording, for writing."""

    t_ns: np.ndarray
    kinematics: ArmKinematics
    geometry: ArmGeometry
    method: str
    notes: list[str]
    constrained: np.ndarray | None
    joint_record: dict | None


def _arm(rec, arm_file, upper_arm_length, forearm_length, align_pose, pose_at, fit_axes, heading_deg,
         elbow_constraint, joint) -> _Arm:
    geometry = _geometry(rec, arm_file, upper_arm_length, forearm_length)
    up, fore = rec.topic("/upper_arm/orientation"), rec.topic("/forearm/orientation")
    if len(up.t) < 2 or len(fore.t) < 2:
        raise ArmtrackError("the orientation topics hold fewer than 2 samples")
    t_ns = up.t
    q1 = up["quaternion"]
    q2 = q2_own = quaternion_interpolate(t_ns, fore.t, fore["quaternion"])
    notes: list[str] = []
    method = "none (the mounts of arm.json)"
    tracked = None
    if align_pose == "motion" or elbow_constraint:
        inputs = joint_inputs(rec, t_ns, q1, q2, recorded_gyro_sampling(rec) == "average")
        tracked = track_joint(inputs, geometry, fit=align_pose == "motion", kind=joint)
        notes.extend(tracked.notes)
        if tracked.alignment is not None:
            a = tracked.alignment
            m = tracked.model
            geometry = replace(geometry, upper_mount=tuple(a.upper_mount.tolist()),
                               forearm_mount=tuple(a.forearm_mount.tolist()), heading=a.heading, joint=m.kind,
                               flexion_axis=tuple(float(v) for v in m.axis_upper),
                               forearm_axis=tuple(float(v) for v in m.axis_forearm),
                               axes_angle=None if m.kind == "hinge" else float(np.arccos(np.clip(m.cos_alpha, -1, 1))))
            if a.upper_sensor is not None:
                geometry = replace(geometry, upper_sensor=tuple(a.upper_sensor.tolist()),
                                   forearm_sensor=tuple(a.forearm_sensor.tolist()))
            method = "motion (the joint's axes and centre, no pose)"
    elif align_pose != "none":
        window = _pose_window(rec, t_ns, q1, q2, align_pose, pose_at)
        axes = None
        if fit_axes:
            axes = elbow_axes(q1, segment_rates(rec, "upper_arm", t_ns), q2, segment_rates(rec, "forearm", t_ns))
            notes.append(f"elbow axes: {axes.samples} moving samples, residual {axes.rms_residual:.3f} rad/s, "
                         f"angle between the axes {axes.angle_deg:.1f} deg")
        result = align(q1[window], q2[window], align_pose, axes=axes,
                       heading=None if heading_deg is None else np.radians(heading_deg))
        geometry = replace(geometry, upper_mount=tuple(result.upper_mount.tolist()),
                           forearm_mount=tuple(result.forearm_mount.tolist()), heading=result.heading)
        t_pose = (t_ns[window] - t_ns[0]) / 1e9
        method = f"{result.method}, pose {t_pose[0]:.2f}-{t_pose[-1]:.2f} s"
    if heading_deg is not None:
        geometry = replace(geometry, heading=float(np.radians(heading_deg)))
    constrained = None
    if elbow_constraint:
        # the forearm through the joint: the upper arm's orientation and the joint's relative one
        q2 = constrained = quaternion_multiply(q1, tracked.relative.q)
        own = q2_own
        turn = np.degrees(rotation_angle(quaternion_multiply(quaternion_conjugate(own), q2)))
        notes.append(f"joint filter: the forearm turned from its own fusion by {turn.mean():.1f} deg on average "
                     f"(peak {turn.max():.1f})")
    kin = arm_kinematics(t_ns / 1e9, q1, q2, geometry)
    return _Arm(t_ns, kin, geometry, method, notes, constrained, tracked.record() if tracked is not None else None)


def _export(kin: ArmKinematics, exports: dict[str, str | None]) -> None:
    """CSV (positions in m, angles in deg), OpenSim .sto (angles) and .trc (shoulder, elbow, wrist)."""
    unknown = sorted(set(exports) - {"csv", "sto", "trc"})
    if unknown:
        raise ValueError(f"unknown export kinds {unknown}")
    t = kin.t_s - kin.t_s[0]
    degrees = np.degrees(kin.joints.angles)
    if exports.get("csv"):
        names = ["t_s"] + [f"{p}_{a}_m" for p in ("elbow", "wrist", "elbow_body", "wrist_body") for a in "xyz"]
        names += [f"{j}_deg" for j in JOINT_NAMES] + ["shoulder_gimbal_lock"]
        table = np.column_stack([t, kin.elbow, kin.wrist, kin.elbow_body, kin.wrist_body, degrees,
                                 kin.joints.isb_locked.astype(float)])
        buf = io.StringIO()
        np.savetxt(buf, table, delimiter=",", fmt="%.6f", header=",".join(names), comments="")
        with atomic_output(exports["csv"]) as f:
            f.write(buf.getvalue().encode())
    if exports.get("sto"):
        write_sto(exports["sto"], t, list(JOINT_NAMES), degrees, in_degrees=True, name="armtrack kinematics")
    if exports.get("trc"):
        write_trc(exports["trc"], t, {"shoulder": np.zeros_like(kin.elbow), "elbow": kin.elbow, "wrist": kin.wrist},
                  opensim_axes=True)


def _transform_columns(t_ns: np.ndarray, chain) -> tuple[dict, dict]:
    """TFMessage columns and strings for ``chain``, (parent, child, translation (n, 3), rotation (n, 4))."""
    columns, strings = {}, {}
    for i, (parent, child, translation, rotation) in enumerate(chain):
        p = f"transforms[{i}]"
        columns[f"{p}.header.stamp"] = t_ns
        columns[f"{p}.transform.translation"] = np.ascontiguousarray(translation, float)
        columns[f"{p}.transform.rotation"] = np.ascontiguousarray(rotation, float)
        strings[f"{p}.header.frame_id"] = parent
        strings[f"{p}.child_frame_id"] = child
    return columns, strings


def _transforms(t_ns: np.ndarray, kin: ArmKinematics, g: ArmGeometry) -> tuple[tuple[dict, dict], tuple[dict, dict]]:
    """The transform tree as ROS keeps it: what moves on /tf, a TFMessage per sample (shoulder ->
    upper_arm -> forearm), and what does not on /tf_static, one TFMessage at the start (world ->
    body, world -> shoulder, forearm -> hand, and the sensors on their segments)."""
    n = len(t_ns)
    upper = kin.q_upper
    rel = quaternion_multiply(quaternion_conjugate(upper), kin.q_forearm)
    rel *= np.where(rel[:, :1] < 0, -1.0, 1.0)
    moving = [
        ("shoulder", "upper_arm", np.zeros((n, 3)), upper),
        ("upper_arm", "forearm", np.tile([0.0, g.upper_arm_length, 0.0], (n, 1)), rel),
    ]
    identity, zero = np.array([[1.0, 0.0, 0.0, 0.0]]), np.zeros((1, 3))
    fixed = [
        ("world", "body", zero, quaternion_from_matrix(rotation_z(kin.heading))[None, :]),
        ("world", "shoulder", zero, identity),
        ("forearm", "hand", np.array([[0.0, g.forearm_length, 0.0]]), identity),
        ("upper_arm", "upper_arm_imu", np.array([g.upper_sensor]), np.array([g.upper_mount])),
        ("forearm", "forearm_imu", np.array([g.forearm_sensor]), np.array([g.forearm_mount])),
    ]
    return _transform_columns(t_ns, moving), _transform_columns(t_ns[:1], fixed)


def _arm_marker(t_ns: np.ndarray, kin: ArmKinematics) -> dict:
    """The arm as a line strip shoulder -> elbow -> wrist (visualization_msgs/Marker, 2 cm wide)."""
    n = len(t_ns)
    return {
        "t": t_ns, "type": np.full(n, 4, np.int32),  # LINE_STRIP
        "pose.orientation": np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)), "scale": np.tile([0.02, 0.0, 0.0], (n, 1)),
        "color.r": np.full(n, 0.1, np.float32), "color.g": np.full(n, 0.5, np.float32),
        "color.b": np.full(n, 0.9, np.float32), "color.a": np.ones(n, np.float32),
        "points[0]": np.zeros((n, 3)), "points[1]": kin.elbow, "points[2]": kin.wrist,
    }


def _write(w, rec, arm: _Arm, arguments: dict) -> None:
    t_ns, kin, geometry, n = arm.t_ns, arm.kinematics, arm.geometry, len(arm.t_ns)
    point = "geometry_msgs/msg/PointStamped"
    for topic, values, frame in (("/arm/elbow", kin.elbow, "world"), ("/arm/wrist", kin.wrist, "world"),
                                 ("/arm/body/elbow", kin.elbow_body, "body"),
                                 ("/arm/body/wrist", kin.wrist_body, "body"),
                                 ("/upper_arm/position", kin.upper_sensor, "world"),
                                 ("/forearm/position", kin.forearm_sensor, "world")):
        w.write_topic(topic, point, {"t": t_ns, "point": values}, frame_id=frame)
    w.write_topic("/arm/joint_angles", "sensor_msgs/msg/JointState",
                  {"t": t_ns, "position": kin.joints.angles, "velocity": np.zeros((n, 0)),
                   "effort": np.zeros((n, 0))}, strings={"name": list(JOINT_NAMES)})
    w.write_topic("/arm/shoulder_gimbal_lock", "armtrack_msgs/msg/BoolStamped",
                  {"t": t_ns, "data": kin.joints.isb_locked}, frame_id="")
    (columns, strings), (static, static_strings) = _transforms(t_ns, kin, geometry)
    w.write_topic("/tf", "tf2_msgs/msg/TFMessage", columns, strings=strings, log_time=t_ns)
    w.write_topic("/tf_static", "tf2_msgs/msg/TFMessage", static, strings=static_strings, log_time=t_ns[:1])
    w.write_topic("/arm/markers", "visualization_msgs/msg/Marker", _arm_marker(t_ns, kin), frame_id="world",
                  strings={"ns": "arm", "points": 3})
    if arm.constrained is not None:
        w.write_topic("/forearm/orientation/constrained", "geometry_msgs/msg/QuaternionStamped",
                      {"t": t_ns, "quaternion": arm.constrained}, frame_id="world")
    w.add_attachment("arm.json", geometry.to_json().encode())
    if arm.joint_record is not None:
        w.add_metadata(JOINT_RECORD, arm.joint_record)
    w.add_metadata(PROVENANCE, provenance("kinematics", arguments, {rec.source: rec.sha256}))
