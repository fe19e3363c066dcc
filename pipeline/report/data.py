"""What ``armtrack report`` shows: the series and the summary numbers, read from a fused or kinematics file.

Every number comes from the library: epsilon from ``/<segment>/fusion`` (what fuse computed),
orientation, position and joint errors from :func:`armtrack.pipeline.evaluate.evaluate_file`
(the BROAD metric), and the accelerometer's implied attitude from
:mod:`armtrack.fusion.observation` and :func:`armtrack.metrics.observation_tilt_error`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from armtrack.fusion.arm import interpolate_rows
from armtrack.calibration.cal_json import apply_sensor, segment_block, validate_calibration
from armtrack.errors import ArmtrackError
from armtrack.formats.remote import display_name
from armtrack.quaternion import quaternion_interpolate
from armtrack.metrics import observation_tilt_error
from armtrack.pipeline.evaluate import Evaluation, evaluate_recording
from armtrack.pipeline.engine.stage_io import read_input
from armtrack.pipeline.truth import TruthAlignment, align_truth, alignment_dict, parse_truth_options, truth_topics
from armtrack.units import G



@dataclass
class SegmentSeries:
    """One segment's series on its fusion samples (t_s from the first sample)."""

    name: str
    t_s: np.ndarray
    epsilon_raw: np.ndarray  # m/s^2
    epsilon_compensated: np.ndarray | None
    specific_force: np.ndarray  # (n, 3)
    compensated: np.ndarray | None
    mag: np.ndarray | None  # calibrated field at the same samples, (n, 3), or None
    fused: np.ndarray | None  # q (n, 4)
    uncompensated: np.ndarray | None
    truth: np.ndarray | None
    mode: str
    device: np.ndarray | None = None  # the device's own fusion (its Imu messages' orientation), q (n, 4)
    # a --truth reference aligned to each estimate on its own ("uncompensated", "device"), q (n, 4)
    references: dict = field(default_factory=dict)


@dataclass
class ReportData:
    source: str
    segments: dict[str, SegmentSeries]
    evaluation: Evaluation | None
    arm: dict | None  # kinematics series: t_s, elbow, wrist (and truth), joints
    calibration: dict | None
    raw: dict = field(default_factory=dict)  # per segment: raw IMU and mag, for the calibration figure
    provenance: list[dict] = field(default_factory=list)
    summary: dict = field(default_factory=dict)
    alignments: list[TruthAlignment] = field(default_factory=list)  # a --truth reference's


def _peak_rms(x: np.ndarray) -> tuple[float, float]:
    x = x[np.isfinite(x)]
    return (float(np.abs(x).max()), float(np.sqrt(np.mean(x**2)))) if len(x) else (float("nan"), float("nan"))


def _reported(topic: str) -> bool:
    """What the report reads: every armtrack topic (not the other topics of a bag: no /tf)."""
    parts = topic.strip("/").split("/")
    return topic.startswith(("/truth/", "/arm/")) or (len(parts) >= 2 and parts[1] in (
        "imu", "mag", "fusion", "orientation"))


def read_report_data(source, truth=(), segment_map=()) -> ReportData:
    """The report's series and summary from ``source``.

    truth: ``--truth`` values, a motion-capture reference per segment (:mod:`armtrack.pipeline.truth`);
    segment_map: ``--segment`` values (:mod:`armtrack.pipeline.engine.segments`).
    """
    truth_map = parse_truth_options(truth)
    decoded, raw = truth_topics(truth_map)
    rec = read_input(source, lambda t: _reported(t) or t in decoded, segment_map, required=bool(truth_map),
                     raw=sorted(raw))
    alignments, references = align_truth(rec, truth_map) if truth_map else ([], {})
    segments = sorted(t.split("/")[1] for t in rec.topics if t.count("/") == 2 and t.endswith("/fusion"))
    if not segments:
        raise ArmtrackError(f"{rec.source} has no /<segment>/fusion topic: run armtrack fuse on it first "
                            f"(the report reads a fused or kinematics file)")
    cal = None
    if rec.attachment("calibration.json") is not None:
        cal = validate_calibration(json.loads(rec.attachment("calibration.json").data), "calibration.json")
    data = ReportData(rec.source, {}, None, None, cal, alignments=alignments)
    data.provenance = [dict(values) for name, values in rec.metadata if name == "armtrack.provenance"]
    t0 = min(rec.topic(f"/{s}/fusion").t[0] for s in segments)
    for seg in segments:
        fusion = rec.topic(f"/{seg}/fusion")
        t_ns = fusion.t
        comp = fusion["specific_force_compensated"] if "specific_force_compensated" in fusion.columns else None
        if comp is not None and not np.isfinite(comp).any():
            comp = None
        mag = None
        for name, calibrated in ((f"/{seg}/mag/calibrated", True), (f"/{seg}/mag", False)):
            if name in rec.topics and len(rec.topic(name)) >= 2:
                m = rec.topic(name)
                values = m["magnetic_field"]
                if not calibrated:
                    values = apply_sensor(values, segment_block(cal, seg).get("magnetometer"), "magnetometer")
                good = np.isfinite(values).all(axis=1)
                mag = interpolate_rows(t_ns, m.t[good], values[good])
                break

        def quats(topic):
            if topic not in rec.topics:
                return None
            td = rec.topic(topic)
            return quaternion_interpolate(t_ns, td.t, td["quaternion"])

        eps_c = fusion["epsilon_compensated"]
        data.segments[seg] = SegmentSeries(
            seg, (t_ns - t0) / 1e9, fusion["epsilon_raw"], eps_c if np.isfinite(eps_c).any() else None,
            _specific_force(rec, seg, fusion, cal), comp, mag,
            quats(f"/{seg}/orientation"), quats(f"/{seg}/orientation/uncompensated"),
            quats(f"/truth/{seg}/orientation"),
            "compensated" if comp is not None else "without compensation",
            quats(f"/{seg}/orientation/device"),
            {key: quaternion_interpolate(t_ns, references[topic].t, references[topic]["quaternion"])
             for key, topic in (("uncompensated", f"/{seg}/orientation/uncompensated"),
                                ("device", f"/{seg}/orientation/device")) if topic in references})
        imu_name = f"/{seg}/imu"
        if imu_name in rec.topics:
            imu = rec.topic(imu_name)
            data.raw[seg] = {"t_s": (imu.t - t0) / 1e9, "gyro": imu["angular_velocity"],
                             "acc": imu["linear_acceleration"],
                             "mag": rec.topic(f"/{seg}/mag")["magnetic_field"] if f"/{seg}/mag" in rec.topics else None}
    try:
        data.evaluation = (evaluate_recording(rec, references)
                           if any(s.truth is not None for s in data.segments.values()) else None)
    except ArmtrackError:
        data.evaluation = None
    if "/arm/wrist" in rec.topics:
        wrist = rec.topic("/arm/wrist")
        arm = {"t_s": (wrist.t - t0) / 1e9, "wrist": wrist["point"], "elbow": rec.topic("/arm/elbow")["point"]}
        if "/truth/arm/wrist" in rec.topics:
            for key in ("wrist", "elbow"):
                ref = rec.topic(f"/truth/arm/{key}")
                arm[f"true_{key}"] = interpolate_rows(wrist.t, ref.t, ref["point"])
        if "/arm/joint_angles" in rec.topics:
            ja = rec.topic("/arm/joint_angles")
            arm["joint_names"] = list(ja.strings["name"])
            arm["joints"] = ja["position"]
            if "/truth/arm/joint_angles" in rec.topics:
                tj = rec.topic("/truth/arm/joint_angles")
                idx = {n: i for i, n in enumerate(tj.strings["name"])}
                cols = [idx.get(n) for n in arm["joint_names"]]
                truth = interpolate_rows(ja.t, tj.t, np.unwrap(tj["position"], axis=0))
                arm["true_joints"] = np.column_stack([truth[:, c] if c is not None else np.full(len(ja.t), np.nan)
                                                      for c in cols])
        data.arm = arm
    data.summary = summarize(data)
    return data


def _specific_force(rec, seg: str, fusion, cal) -> np.ndarray | None:
    """The specific force as fuse fused it, at the fusion's samples: a fusion topic of an earlier
    armtrack kept it; now it is the IMU's, calibrated (the topic, or calibration.json)."""
    if "specific_force" in fusion.columns:
        return fusion["specific_force"]
    for name, calibrated in ((f"/{seg}/imu/calibrated", True), (f"/{seg}/imu", False)):
        if name in rec.topics:
            imu = rec.topic(name)
            acc = imu["linear_acceleration"]
            if not calibrated:
                acc = apply_sensor(acc, segment_block(cal, seg).get("accelerometer"), "accelerometer")
            if len(imu.t) == len(fusion.t) and np.array_equal(imu.t, fusion.t):
                return np.asarray(acc, float)
            return interpolate_rows(fusion.t, imu.t, np.asarray(acc, float))
    return None


def summarize(data: ReportData) -> dict:
    """The summary table: epsilon, observation and orientation errors per segment; arm errors."""
    out: dict = {"source": display_name(data.source), "segments": {}}
    for seg, s in data.segments.items():
        row: dict = {}
        row["epsilon_raw_peak_g"], row["epsilon_raw_rms_g"] = (v / G for v in _peak_rms(s.epsilon_raw))
        if s.epsilon_compensated is not None:
            row["epsilon_compensated_peak_g"], row["epsilon_compensated_rms_g"] = (
                v / G for v in _peak_rms(s.epsilon_compensated))
        if s.truth is not None and s.specific_force is not None:
            raw = np.degrees(observation_tilt_error(s.specific_force, s.truth))
            row["observation_error_raw_peak_deg"], row["observation_error_raw_rms_deg"] = _peak_rms(raw)
            if s.compensated is not None:
                comp = np.degrees(observation_tilt_error(s.compensated, s.truth))
                row["observation_error_compensated_peak_deg"], row["observation_error_compensated_rms_deg"] = _peak_rms(comp)
        if data.evaluation is not None:
            for topic, e in data.evaluation.rows:
                if topic == f"/{seg}/orientation":
                    key = "compensated" if s.compensated is not None else "fused"
                    row[f"orientation_{key}_rmse_deg"], row[f"orientation_{key}_peak_deg"] = e.total_rmse_deg, e.total_peak_deg
                elif topic == f"/{seg}/orientation/uncompensated":
                    row["orientation_uncompensated_rmse_deg"] = e.total_rmse_deg
                    row["orientation_uncompensated_peak_deg"] = e.total_peak_deg
                elif topic == f"/{seg}/orientation/device":
                    row["orientation_device_rmse_deg"] = e.total_rmse_deg
                    row["orientation_device_peak_deg"] = e.total_peak_deg
        out["segments"][seg] = row
    if data.alignments:
        out["alignment"] = {ta.estimate: alignment_dict(ta) for ta in data.alignments}
    if data.evaluation is not None:
        out["positions"] = {t: {"rmse_cm": e.rmse_m * 100, "peak_cm": e.peak_m * 100} for t, e in data.evaluation.positions}
        out["joints"] = {j: {"rmse_deg": e.rmse_deg, "peak_deg": e.peak_deg} for j, e in data.evaluation.joints}
    return out
