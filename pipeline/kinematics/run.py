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

One path for every recording, in passes over its blocks (:mod:`armtrack.pipeline.engine.source`:
an indexed file's chunks, or the recording read whole where the index cannot serve): what the
alignment needs first (:mod:`.joint` for the joint's, :mod:`.pose` for a pose's), then the arm,
computed and written a block at a time (:mod:`.write`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from armtrack.arm import ArmGeometry
from armtrack.errors import ArmtrackError
from armtrack.formats.io_faults import io_fault
from armtrack.formats.mcap.provenance import PROVENANCE, provenance
from armtrack.formats.output import atomic_output
from armtrack.kinematics.alignment import POSES
from armtrack.kinematics.joint_axes import KINDS
from armtrack.kinematics.positions import ArmKinematics, arm_kinematics
from armtrack.quaternion import quaternion_conjugate, quaternion_multiply, rotation_angle
from armtrack.pipeline.engine.read_ahead import import_behind, read_ahead
from armtrack.pipeline.engine.source import NeedsWholeRecording, run_streamed
from armtrack.pipeline.engine.spill import beside
from armtrack.pipeline.fuse import recorded_gyro_sampling
from armtrack.pipeline.kinematics.feed import JOINT_COLUMNS, SEGMENTS, JointBlock, KinematicsFeed
from armtrack.pipeline.kinematics.joint import RECORD as JOINT_RECORD, JointTracking, _Queue, _rows
from armtrack.pipeline.kinematics.pose import align_to_pose
from armtrack.pipeline.kinematics.write import EXPORTS, ArmWriter, write_exports
from armtrack.pipeline.engine.stage_io import stage_writer

ALIGN = ("auto", "none", "motion", *POSES)
#: what --align motion fits (armtrack.kinematics.joint_axes.KINDS)
JOINT_FITS = KINDS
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


def kinematics_file(source, output, *, arm_file: str | None = None, upper_arm_length: float | None = None,
                    forearm_length: float | None = None, align_pose: str = "auto", pose_at: float | None = None,
                    fit_axes: bool = True, heading_deg: float | None = None, arm_out: str | None = None,
                    elbow_constraint: bool = False, joint: str = "auto", exports: dict[str, str | None] | None = None,
                    segment_map=(), arguments: dict | None = None) -> KinematicsReport:
    """Compute the arm from ``source``'s orientations and write ``output`` (see the module docstring).

    align_pose: ``none`` (arm.json's mounts), ``motion`` (the joint's axes, centre and the mounts
        from the motion alone, :mod:`armtrack.pipeline.kinematics.joint`), a pose of :data:`POSES`, or
        ``auto``: arm.json's mounts where there is an arm.json (``arm_file`` or the recording's
        attachment), else from the motion (a recording of sensors strapped on by a user).
    elbow_constraint: the forearm through the joint (the joint filter), not its own heading.
    joint: with ``motion``, the joint to fit: ``auto`` (from the motion), ``hinge`` or ``elbow``.
    exports: optional extra files, ``{"csv": path, "sto": path, "trc": path}`` (None: not written).
    segment_map: ``--segment`` values, for a bag's IMU topics (:mod:`armtrack.pipeline.engine.segments`).
    """
    if align_pose not in ALIGN:
        raise ArmtrackError(f"--align must be one of {', '.join(ALIGN)}")
    if joint not in JOINT_FITS:
        raise ArmtrackError(f"--joint must be one of {', '.join(JOINT_FITS)}")
    exports = {kind: path for kind, path in (exports or {}).items() if path}
    unknown = sorted(set(exports) - set(EXPORTS))
    if unknown:
        raise ValueError(f"unknown export kinds {unknown}")
    options = dict(arm_file=arm_file, upper_arm_length=upper_arm_length, forearm_length=forearm_length,
                   align_pose=align_pose, pose_at=pose_at, fit_axes=fit_axes, heading_deg=heading_deg,
                   elbow_constraint=elbow_constraint, joint=joint, segment_map=segment_map, arguments=arguments)

    def stage(src):
        return _kinematics(src, source, output, exports, **options)

    report, geometry, tables = run_streamed(stage, source, _needed, segment_map, required=False)
    if arm_out:
        with atomic_output(arm_out) as f:
            f.write(geometry.to_json().encode())
    if tables is not None:
        write_exports(tables, exports)
    return report


def _needed(topic: str) -> bool:
    """The topics kinematics reads: the orientations, and each segment's imu, fusion and mag."""
    parts = topic.strip("/").split("/")
    return topic in {f"/{s}/orientation" for s in SEGMENTS} or (
        len(parts) >= 2 and parts[0] in SEGMENTS and parts[1] in ("imu", "fusion", "mag")
        and not topic.endswith("saturated"))


def _blocks(src, feed: KinematicsFeed):
    """The feed's blocks over one pass of the source, its steps read ahead on another thread."""
    topics = feed.topics()

    # the steps are read on another thread; the feed joins them here, beside that reading
    for step in read_ahead(src.steps(list(topics), topics)):
        b = feed.push(step.pieces, step.known)
        if b is not None:
            yield b
    b = feed.finish()
    if b is not None:
        yield b


def _kinematics(src, source, output, exports, *, arm_file, upper_arm_length, forearm_length, align_pose, pose_at,
                fit_axes, heading_deg, elbow_constraint, joint, segment_map, arguments):
    rec = src.rec
    wanted = {f"/{s}/orientation" for s in SEGMENTS}
    missing = sorted(wanted - set(src.names()))
    if missing:
        raise ArmtrackError(f"{rec.source} has no {', '.join(missing)}: run armtrack fuse on it first")
    if src.indexed and set(_WRITTEN) & set(rec.channels):  # the copy then goes message by message
        raise NeedsWholeRecording("the input's own topics rewritten")
    if align_pose == "auto":
        align_pose = "none" if arm_file or rec.attachment("arm.json") is not None else "motion"
    arguments = {"align": align_pose, "pose_at": pose_at, "axes": fit_axes, "heading_deg": heading_deg,
                 "arm": arm_file, "elbow_constraint": elbow_constraint, "joint": joint, "segment": list(segment_map),
                 **(arguments or {})}
    geometry = _geometry(rec, arm_file, upper_arm_length, forearm_length)
    n = src.count("/upper_arm/orientation")
    if n < 2 or src.count("/forearm/orientation") < 2:
        raise ArmtrackError("the orientation topics hold fewer than 2 samples")
    average = recorded_gyro_sampling(rec) == "average"
    notes: list[str] = []
    method = "none (the mounts of arm.json)"
    tracking = record = None
    joint_passes = align_pose == "motion" or elbow_constraint
    # the output first (a path that cannot be written says so before any work), the spill beside it
    with stage_writer(output, source, rec, _WRITTEN, skip_attachments={"arm.json"}) as w, \
            (beside(output, what="kinematics' spill files") if joint_passes else _NoStore()) as store:
        w.flush_behind()  # the input's chunks start copying now, on another thread, beside the arm's computing
        if joint_passes:
            if align_pose == "motion":  # the axes' fit after pass 1 needs scipy's least squares
                import_behind("scipy.optimize", "scipy.sparse")
            tracking = JointTracking(geometry, fit=align_pose == "motion", kind=joint, n=n, average_samples=average)
            feed = KinematicsFeed(src, joint=True, average_samples=average, gyro_heading=align_pose == "motion")
            for b in _blocks(src, feed):  # pass 1: the statistics, and the joint's inputs kept for the next
                tracking.gather(b)
                store.append("joint", b.columns(JOINT_COLUMNS))
            tracking.settle(feed.gyro_heading())
            if align_pose == "motion":  # pass 2: the joint filter, the centre's and the mounts' samples
                tracking.begin_statistics()
                for b in _kept(store, "joint"):
                    for q_rel, rows in tracking.statistics(b):
                        store.append("arm", {"t_ns": rows["t_ns"], "q1": rows["q1"], "q2": rows["q2"], "rel": q_rel})
                for q_rel, rows in tracking.statistics(None):
                    store.append("arm", {"t_ns": rows["t_ns"], "q1": rows["q1"], "q2": rows["q2"], "rel": q_rel})
                tracking.align()
            result = tracking.result()
            notes.extend(result.notes)
            record = result.record()
            if result.alignment is not None:
                geometry, method = _aligned(geometry, result), "motion (the joint's axes and centre, no pose)"
        elif align_pose != "none":
            blocks = _blocks(src, KinematicsFeed(src, joint=fit_axes, average_samples=average))
            result, method, pose_notes = align_to_pose(src, blocks, align_pose, pose_at, fit_axes,
                                                       None if heading_deg is None else np.radians(heading_deg))
            notes.extend(pose_notes)
            geometry = replace(geometry, upper_mount=tuple(result.upper_mount.tolist()),
                               forearm_mount=tuple(result.forearm_mount.tolist()), heading=result.heading)
        if heading_deg is not None:
            geometry = replace(geometry, heading=float(np.radians(heading_deg)))
        writer = ArmWriter(w, geometry, keep=bool(exports))
        turn = _Turn()
        # the arm is computed on another thread, a block or two ahead, while this one writes
        for t_ns, kin, constrained in read_ahead(_arm_blocks(src, store, tracking, geometry, elbow_constraint,
                                                             average, turn)):
            writer.write(t_ns, kin, constrained)
        if elbow_constraint:
            notes.append(turn.note())
        w.add_attachment("arm.json", geometry.to_json().encode())
        if record is not None:
            w.add_metadata(JOINT_RECORD, record)
        w.add_metadata(PROVENANCE, provenance("kinematics", arguments, {rec.source: src.sha256()}))
    report = KinematicsReport(writer.samples, geometry, method, notes)
    return report, geometry, writer.tables() if exports else None


class _NoStore:
    """No spill: the stage reads its input once."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return None

    def count(self, stream: str) -> int:
        return 0


def _kept(store, stream: str):
    """The joint's input blocks kept in ``store``."""
    for part in store.blocks(stream):
        yield JointBlock.of(part)


def _paired(waiting: _Queue, out: tuple) -> dict[str, np.ndarray] | None:
    """The rows the joint filter smoothed now, with their relative orientation ``rel``."""
    rows = waiting.take(len(out[0]))
    return None if rows is None else {**rows, "rel": out[0]}


def _aligned(geometry: ArmGeometry, result) -> ArmGeometry:
    """The geometry with the mounts, heading, axes and sensor positions the motion gave."""
    a, m = result.alignment, result.model
    geometry = replace(geometry, upper_mount=tuple(a.upper_mount.tolist()),
                       forearm_mount=tuple(a.forearm_mount.tolist()), heading=a.heading, joint=m.kind,
                       flexion_axis=tuple(float(v) for v in m.axis_upper),
                       forearm_axis=tuple(float(v) for v in m.axis_forearm),
                       axes_angle=None if m.kind == "hinge" else float(np.arccos(np.clip(m.cos_alpha, -1, 1))))
    if a.upper_sensor is not None:
        geometry = replace(geometry, upper_sensor=tuple(a.upper_sensor.tolist()),
                           forearm_sensor=tuple(a.forearm_sensor.tolist()))
    return geometry


def _arm_blocks(src, store, tracking, geometry: ArmGeometry, elbow_constraint: bool, average: bool, turn: "_Turn"):
    """The arm, a block at a time: (stamps, ArmKinematics, the constrained forearm or None)."""
    if elbow_constraint and store.count("arm"):  # the relative orientation pass 2 kept
        for part in store.blocks("arm"):
            yield from _constrained(part, geometry, turn)
    elif elbow_constraint:  # the joint filter runs here, on the joint's inputs kept
        stream, waiting = tracking.filter(), _Queue()
        for b in _kept(store, "joint"):
            waiting.push({"t_ns": b.t_ns, "q1": b.q1, "q2": b.q2})
            yield from _constrained(_paired(waiting, stream.push(_rows(b))), geometry, turn)
        yield from _constrained(_paired(waiting, stream.finish()), geometry, turn)
    else:
        blocks = _kept(store, "joint") if store.count("joint") else _blocks(
            src, KinematicsFeed(src, joint=False, average_samples=average))
        for b in blocks:
            yield b.t_ns, arm_kinematics(b.t_s, b.q1, b.q2, geometry), None


def _constrained(rows: dict[str, np.ndarray] | None, geometry: ArmGeometry, turn: "_Turn"):
    """The arm of some samples: the forearm through the joint, the upper arm's orientation and
    the joint's relative one (``rel``)."""
    if rows is None or not len(rows["t_ns"]):
        return
    q2 = quaternion_multiply(rows["q1"], rows["rel"])
    turn.push(rows["q2"], q2)
    yield rows["t_ns"], arm_kinematics(rows["t_ns"] / 1e9, rows["q1"], q2, geometry), q2


class _Turn:
    """How far the joint turned the forearm from its own fusion: mean and peak, deg."""

    def __init__(self):
        self.total, self.n, self.peak = 0.0, 0, 0.0

    def push(self, own: np.ndarray, constrained: np.ndarray) -> None:
        turn = np.degrees(rotation_angle(quaternion_multiply(quaternion_conjugate(own), constrained)))
        self.total += float(turn.sum())
        self.n += len(turn)
        self.peak = max(self.peak, float(turn.max(initial=0.0)))

    def note(self) -> str:
        return (f"joint filter: the forearm turned from its own fusion by {self.total / max(self.n, 1):.1f} deg on "
                f"average (peak {self.peak:.1f})")
