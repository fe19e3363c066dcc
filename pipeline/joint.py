"""The joint from a fused file: what the joint filter needs, read and brought to one clock, and
the steps from the motion to the mounts (:mod:`armtrack.kinematics.joint_axes`,
:mod:`~armtrack.kinematics.joint_filter`, :mod:`~armtrack.kinematics.joint_center`,
:func:`~armtrack.kinematics.alignment.align_motion`).

The inputs, all at the upper arm's orientation stamps: both fused orientations, each sensor's
rates less the fusion's bias estimate, specific forces, and the magnetometers where the fusion
of both segments used them at that instant (its flags) and the two agree on the field's norm
and dip, so that a field one sensor sees disturbed never steers the joint.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from armtrack.arm import ArmGeometry
from armtrack.calibration.cal_json import apply_sensor, load_calibration, segment_block
from armtrack.errors import ArmtrackError, InsufficientMotionError
from armtrack.fusion.arm import interpolate_rows
from armtrack.fusion.kernel import FLAG_MAG_USED
from armtrack.kinematics.alignment import MotionAlignment, align_motion
from armtrack.kinematics.gyro_heading import quaternion_with_gyro_heading
from armtrack.kinematics.joint_axes import JointAxes, estimate_joint_axes
from armtrack.kinematics.joint_center import JointCenter, joint_center
from armtrack.kinematics.joint_filter import (JointFilterSettings, JointModel, RelativeOrientation, initial_relative,
                                             relative_orientation)
from armtrack.pipeline.fuse import CALIBRATION_ATTACHMENT
from armtrack.quaternion import matrix_from_quaternion, vertical_from_quaternion
from armtrack.units import DEG

SEGMENTS = ("upper_arm", "forearm")
#: two fields agree when their norms differ by less than this fraction ...
FIELD_NORM_AGREE = 0.10
#: ... and their dips by less than this, rad
FIELD_DIP_AGREE = 5.0 * DEG
#: the joint model's misfit (the joint filter's, rad) beyond which the sensors wobble on soft
#: tissue (rigid mounts leave 0.4-1 deg, straps wobbling 8 deg 4-6)
SOFT_TISSUE_SIGMA = 2.0 * DEG
#: the metadata record with the joint found
RECORD = "armtrack.joint"


@dataclass
class JointInputs:
    """t_s (n,) s; q1, q2 (n, 4) q_W<-S; w1, w2 (n, 3) rad/s; f1, f2 (n, 3) m/s^2; m1, m2 (n, 3)
    the fields and field_ok (n,) where both are trusted; average_samples: how the gyros sampled;
    q1_fit, q2_fit: q1, q2 with the heading the gyro alone gives, where the fusion took a field's
    (what the joint's axes are fitted to: :mod:`armtrack.kinematics.gyro_heading`)."""

    t_s: np.ndarray
    q1: np.ndarray
    q2: np.ndarray
    w1: np.ndarray
    w2: np.ndarray
    f1: np.ndarray
    f2: np.ndarray
    m1: np.ndarray | None
    m2: np.ndarray | None
    field_ok: np.ndarray | None
    average_samples: bool
    q1_fit: np.ndarray
    q2_fit: np.ndarray


@dataclass
class JointResult:
    """What the joint's steps found: the axes (None where arm.json gave them), the model the
    filter used, its relative orientation q_S1<-S2, the centre and the mounts (None where not
    found), and notes for the user."""

    axes: JointAxes | None
    model: JointModel
    relative: RelativeOrientation
    center: JointCenter | None
    alignment: MotionAlignment | None
    notes: list[str] = field(default_factory=list)

    def record(self) -> dict[str, str]:
        """The ``armtrack.joint`` metadata record (strings, units in the names)."""
        m = self.model
        d = {"kind": m.kind, "axis_upper_sensor": _vec(m.axis_upper), "axis_forearm_sensor": _vec(m.axis_forearm),
             "angle_between_axes_deg": f"{np.degrees(np.arccos(np.clip(m.cos_alpha, -1, 1))):.3f}",
             "joint_sigma_deg": f"{np.degrees(self.relative.joint_sigma):.3f}",
             "tilt_sigma_deg": f"{np.degrees(self.relative.tilt_sigma):.3f}"}
        if self.axes is not None:
            a = self.axes
            d.update({"fit_misfit_deg": f"{np.degrees(a.misfit):.3f}", "hinge_misfit_deg": f"{np.degrees(a.hinge_misfit):.3f}",
                      "flexion_range_deg": f"{np.degrees(a.joint_range):.1f}",
                      "pronation_range_deg": f"{np.degrees(a.pronation_range):.1f}",
                      "tilt_evidence": f"{a.tilt_spread:.4f}", "fit_samples": str(a.samples)})
        if self.center is not None:
            d.update({"center_in_upper_sensor_m": _vec(self.center.upper),
                      "center_in_forearm_sensor_m": _vec(self.center.forearm),
                      "center_residual_m_s2": f"{self.center.residual:.4f}"})
        d["notes"] = "; ".join(self.notes)
        return d


def _vec(v) -> str:
    return "[" + ", ".join(f"{x:.6f}" for x in np.asarray(v, float)) + "]"


def _topic(rec, seg: str, kind: str):
    """(the segment's calibrated topic if the file has it, else the raw one, else None; whether
    it is the raw one)."""
    for name in (f"/{seg}/{kind}/calibrated", f"/{seg}/{kind}"):
        if name in rec.topics and len(rec.topic(name).t) >= 2:
            return rec.topic(name), not name.endswith("calibrated")
    return None, False


def _calibration(rec) -> dict | None:
    """The calibration the fusion corrected the raw topics with (the fused file's attachment)."""
    attachment = rec.attachment(CALIBRATION_ATTACHMENT)
    return None if attachment is None else load_calibration(attachment.data.decode(), CALIBRATION_ATTACHMENT)


def segment_rates(rec, seg: str, t_ns: np.ndarray) -> np.ndarray:
    """The segment's rates (n, 3) rad/s at t_ns, calibrated as the fusion calibrated them, less
    the fusion's gyro bias."""
    imu, raw = _topic(rec, seg, "imu")
    if imu is None:
        raise ArmtrackError(f"the joint needs /{seg}/imu (rates), which {rec.source} lacks")
    fusion = rec.topic(f"/{seg}/fusion") if f"/{seg}/fusion" in rec.topics else None
    return _rates(imu, segment_block(_calibration(rec), seg) if raw else {}, fusion, t_ns)


def _rates(imu, block: dict, fusion, t_ns: np.ndarray) -> np.ndarray:
    w = apply_sensor(imu["angular_velocity"], block.get("gyroscope"), "gyroscope")
    if fusion is not None:
        w = w - interpolate_rows(imu.t, fusion.t, fusion["gyro_bias"])
    return interpolate_rows(t_ns, imu.t, w)


def joint_inputs(rec, t_ns: np.ndarray, q1: np.ndarray, q2: np.ndarray, average_samples: bool) -> JointInputs:
    """The joint filter's inputs from a fused recording ``rec`` at the times t_ns."""
    rates, forces, fields, used, fit = {}, {}, {}, {}, {"upper_arm": q1, "forearm": q2}
    cal = _calibration(rec)
    for seg in SEGMENTS:
        imu, raw = _topic(rec, seg, "imu")
        if imu is None:
            raise ArmtrackError(f"the joint needs /{seg}/imu (rates), which {rec.source} lacks")
        block = segment_block(cal, seg) if raw else {}
        fusion = rec.topic(f"/{seg}/fusion") if f"/{seg}/fusion" in rec.topics else None
        rates[seg] = _rates(imu, block, fusion, t_ns)
        acc = apply_sensor(imu["linear_acceleration"], block.get("accelerometer"), "accelerometer")
        forces[seg] = interpolate_rows(t_ns, imu.t, np.nan_to_num(acc))
        mag, raw = _topic(rec, seg, "mag")
        if mag is not None and fusion is not None:
            # the instants at which the fusion took this field's heading
            at = fusion.t[(fusion["flags"] & FLAG_MAG_USED) > 0]
            block = segment_block(cal, seg) if raw else {}
            fields[seg] = interpolate_rows(t_ns, mag.t, apply_sensor(mag["magnetic_field"], block.get("magnetometer"),
                                                                     "magnetometer"))
            flag = np.zeros(len(t_ns), bool)
            flag[np.clip(np.searchsorted(t_ns, at), 0, len(t_ns) - 1)] = True
            used[seg] = flag
            if len(at):
                fit[seg] = quaternion_with_gyro_heading(t_ns / 1e9, fit[seg], rates[seg], average_samples)
    m1 = m2 = ok = None
    if len(fields) == 2:
        m1, m2 = fields["upper_arm"], fields["forearm"]
        n1, n2 = np.linalg.norm(m1, axis=1), np.linalg.norm(m2, axis=1)
        up1, up2 = vertical_from_quaternion(q1), vertical_from_quaternion(q2)
        dip1 = np.arcsin(np.clip(-np.einsum("ni,ni->n", m1, up1) / np.maximum(n1, 1e-300), -1, 1))
        dip2 = np.arcsin(np.clip(-np.einsum("ni,ni->n", m2, up2) / np.maximum(n2, 1e-300), -1, 1))
        agree = (np.abs(n1 - n2) <= FIELD_NORM_AGREE * np.maximum(n1, n2)) & (np.abs(dip1 - dip2) <= FIELD_DIP_AGREE)
        ok = used["upper_arm"] & used["forearm"] & agree
    return JointInputs(t_ns / 1e9, q1, q2, rates["upper_arm"], rates["forearm"], forces["upper_arm"],
                       forces["forearm"], m1, m2, ok, average_samples, fit["upper_arm"], fit["forearm"])


def model_from_geometry(geometry: ArmGeometry) -> JointModel:
    """The joint's axes as arm.json gives them (its fitted axes), or as its mounts put them:
    the flexion axis x of U; a hinge's forearm axis x of F, an elbow's pronation axis y of F."""
    if geometry.flexion_axis is not None:
        angle = np.pi / 2 if geometry.axes_angle is None else geometry.axes_angle
        return JointModel(geometry.joint, np.asarray(geometry.flexion_axis, float),
                          np.asarray(geometry.forearm_axis, float), 0.0 if geometry.joint == "hinge" else np.cos(angle))
    m_u = matrix_from_quaternion(np.asarray(geometry.upper_mount, float))
    m_f = matrix_from_quaternion(np.asarray(geometry.forearm_mount, float))
    forearm_axis = m_f[0] if geometry.joint == "hinge" else m_f[1]
    return JointModel(geometry.joint, m_u[0], forearm_axis, 0.0)


def track_joint(x: JointInputs, geometry: ArmGeometry, *, fit: bool, kind: str = "auto",
                settings: JointFilterSettings = JointFilterSettings()) -> JointResult:
    """The joint's relative orientation; with ``fit``, its axes, centre and the mounts first
    found from the motion (pose-free), else the axes of ``geometry``."""
    notes = []
    axes = None
    if fit:
        axes = estimate_joint_axes(x.t_s, x.q1_fit, x.q2_fit, x.w1, x.w2, kind)
        model = JointModel(axes.kind, axes.axis_upper, axes.axis_forearm, axes.cos_alpha)
        notes.append(axes.summary())
    else:
        model = model_from_geometry(geometry)
    up1, up2 = vertical_from_quaternion(x.q1), vertical_from_quaternion(x.q2)
    relative = relative_orientation(x.t_s, x.w1, x.w2, up1, up2, model, initial_relative(x.t_s, x.q1, x.q2, model),
                                    settings, field1=x.m1, field2=x.m2, field_ok=x.field_ok,
                                    average_samples=x.average_samples)
    notes.append(f"joint filter: error levels met, tilt {np.degrees(relative.tilt_sigma):.2f} deg, joint model "
                 f"{np.degrees(relative.joint_sigma):.2f} deg")
    if x.field_ok is not None:
        notes.append(f"magnetometers: both trusted at {100 * x.field_ok.mean():.0f} % of the samples")
    center = alignment = None
    if fit:
        try:
            center = joint_center(x.t_s, relative.q, x.w1, x.f1, x.w2, x.f2,
                                  (model.axis_upper, model.axis_forearm) if model.kind == "hinge" else None,
                                  soft_tissue=relative.joint_sigma > SOFT_TISSUE_SIGMA)
            notes.append(f"joint centre {np.linalg.norm(center.upper) * 100:.1f} cm from the upper-arm sensor, "
                         f"{np.linalg.norm(center.forearm) * 100:.1f} cm from the forearm sensor "
                         f"(residual {center.residual:.2f} m/s^2)")
        except InsufficientMotionError as e:
            notes.append(f"joint centre not found ({e})")
        alignment = align_motion(model.kind, model.axis_upper, model.axis_forearm, relative.q, x.q1,
                                 geometry.upper_arm_length, center)
        notes.extend(alignment.notes)
        if matrix_from_quaternion(alignment.upper_mount)[0] @ model.axis_upper < 0:
            # the axes as the mounts point them (positive flexion about +x of U); the filter is blind to it
            flipped = model.axis_forearm if model.kind == "elbow" else -model.axis_forearm
            model = JointModel(model.kind, -model.axis_upper, flipped,
                               -model.cos_alpha if model.kind == "elbow" else model.cos_alpha)
    return JointResult(axes, model, relative, center, alignment, notes)
