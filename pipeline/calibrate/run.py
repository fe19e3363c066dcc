"""``armtrack calibrate fit`` and ``apply``: recordings in, cal.json out, and back.

fit reads every ``/<segment>/imu`` (with ``/<segment>/imu/saturated`` and ``/<segment>/mag``; a
bag's topics as :mod:`armtrack.pipeline.engine.segments` maps them)
and writes cal.json (:mod:`armtrack.calibration.cal_json`). apply writes ``/<segment>/imu/calibrated``
and ``/<segment>/mag/calibrated`` beside the raw topics, which it copies through untouched, and
attaches the calibration as ``calibration.json``.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
from dataclasses import dataclass, field

import numpy as np

from armtrack import __version__
from armtrack.calibration.cal_json import FORMAT, UNITS, VERSION, apply_sensor, load_calibration, segment_block
from armtrack.calibration.fit import CalibrationSettings, ModuleData, fit_module
from armtrack.errors import ArmtrackError
from armtrack.formats.io_faults import io_fault
from armtrack.formats.output import atomic_output
from armtrack.formats.mcap.provenance import PROVENANCE, provenance
from armtrack.formats.mcap.schemas import no_orientation_covariance
from armtrack.pipeline.engine.stage_io import read_input, read_stage_input, stage_writer
from armtrack.units import MILLI_G

ATTACHMENT = "calibration.json"


@dataclass
class FitReport:
    calibration: dict
    warnings: list[str] = field(default_factory=list)

    def to_text(self) -> str:
        """The quality figures, one line per sensor, in physical units."""
        lines = []
        for seg, block in self.calibration["segments"].items():
            if "gyroscope" in block:
                g = block["gyroscope"]
                bias = np.degrees(g["bias"])
                se = np.degrees(g["bias_std_error"])
                fit = g["quality"].get("matrix_fit")
                lines.append(
                    f"{seg} gyroscope: bias [{', '.join(f'{b:+.3f}' for b in bias)}] deg/s "
                    f"(+-{se.max():.4f}) from {g['quality']['static_samples']} still samples in "
                    f"{g['quality']['static_intervals']} intervals; noise "
                    f"{np.degrees(np.mean(g['noise_density'])):.4f} deg/s/sqrt(Hz)"
                    + (f"; scale/misalignment over {fit['motions']} motions: {fit['rms_error_before_deg']:.2f} -> "
                       f"{fit['rms_error_deg']:.2f} deg" if fit else "; scale/misalignment not fitted")
                )
            if "accelerometer" in block:
                a = block["accelerometer"]
                q = a["quality"]
                scale = np.diag(a["matrix"])
                lines.append(
                    f"{seg} accelerometer: {q['distinct_poses']} distinct poses ({q['poses']} intervals); residual "
                    f"rms {q['rms_residual_mg']:.2f} mg, max {q['max_residual_mg']:.2f} mg (before: max "
                    f"{np.abs(q['pose_residual_before_mg']).max():.1f} mg); bias "
                    f"[{', '.join(f'{b / MILLI_G:+.1f}' for b in a['bias'])}] mg; scale "
                    f"[{', '.join(f'{s:.4f}' for s in scale)}]"
                )
            if "magnetometer" in block:
                m = block["magnetometer"]
                q = m["quality"]
                beyond = q["norm_spread_beyond_noise_percent"]
                dip = (f"; dip {q['dip_mean_deg']:.1f} +- {q['dip_std_deg']:.2f} deg" if q["dip_mean_deg"] is not None
                       else "")
                lines.append(
                    f"{seg} magnetometer: {m['model']} model; |B| spread {q['norm_spread_before_percent']:.2f}% -> "
                    f"{q['norm_spread_percent']:.2f}%"
                    + (f" ({beyond:.2f}% beyond noise)" if beyond is not None else "")
                    + f"; coverage {q['coverage']:.0%}; field {m['field_strength'] * 1e6:.1f} uT; hard iron "
                    f"[{', '.join(f'{h * 1e6:+.2f}' for h in m['hard_iron'])}] uT{dip}"
                )
        lines += [f"Warning: {w}" for w in self.warnings]
        return "\n".join(lines)


def _module_topics(topic: str) -> bool:
    parts = topic.strip("/").split("/")
    return (len(parts) >= 2 and parts[0] != "truth" and parts[1] in ("imu", "mag")
            and not topic.endswith("/calibrated"))


def _module_data(rec, seg: str, skip_nan: bool, window: tuple[float | None, float | None]) -> tuple[ModuleData, list[str]]:
    imu = rec.topic(f"/{seg}/imu")
    t = imu.t / 1e9
    if len(t) >= 2 and (np.diff(imu.t) <= 0).any():
        raise ArmtrackError(f"/{seg}/imu: its stamps go back in time or repeat; fix the recording's clock "
                            f"(armtrack info shows where) before calibrating")
    gyro, acc = imu["angular_velocity"], imu["linear_acceleration"]
    notes = []
    ok = np.isfinite(gyro).all(axis=1) & np.isfinite(acc).all(axis=1)
    if not ok.all():
        first = float(t[~ok][0] - t[0])
        if not skip_nan:
            raise ArmtrackError(
                f"/{seg}/imu has {int((~ok).sum())} samples with NaN or infinite values (the first {first:.3f} s in); "
                f"calibrate fits complete samples only: pass --skip-nan to leave them out"
            )
        notes.append(f"{seg}: {int((~ok).sum())} IMU samples with NaN left out (--skip-nan)")
        t, gyro, acc = t[ok], gyro[ok], acc[ok]
    sat = None
    if f"/{seg}/imu/saturated" in rec.topics:
        s = rec.topic(f"/{seg}/imu/saturated")
        sat = np.isin(np.rint(t * 1e9).astype(np.int64), s.t[s["data"]])
    mag_t = mag = None
    if f"/{seg}/mag" in rec.topics:
        m = rec.topic(f"/{seg}/mag")
        mag_t, mag = m.t / 1e9, m["magnetic_field"]
        good = np.isfinite(mag).all(axis=1)
        if not good.all():
            if not skip_nan:
                raise ArmtrackError(f"/{seg}/mag has {int((~good).sum())} samples with NaN or infinite values; "
                                    f"pass --skip-nan to leave them out")
            notes.append(f"{seg}: {int((~good).sum())} magnetometer samples with NaN left out (--skip-nan)")
            mag_t, mag = mag_t[good], mag[good]
    data = ModuleData(t, gyro, acc, sat, mag_t, mag)
    if window != (None, None):
        data = _in_window(data, t[0] if len(t) else 0.0, window, seg)
    return data, notes


def _in_window(d: ModuleData, t0: float, window, seg: str) -> ModuleData:
    """The samples between ``start`` and ``end`` seconds after the first IMU sample."""
    lo = -np.inf if window[0] is None else t0 + window[0]
    hi = np.inf if window[1] is None else t0 + window[1]
    keep = (d.t_s >= lo) & (d.t_s <= hi)
    if keep.sum() < 2:
        raise ArmtrackError(f"/{seg}/imu has no samples between --start and --end "
                            f"(it spans 0-{d.t_s[-1] - t0:.1f} s)")
    mag_keep = None if d.mag_t_s is None else (d.mag_t_s >= lo) & (d.mag_t_s <= hi)
    return ModuleData(d.t_s[keep], d.gyro[keep], d.acc[keep], None if d.saturated is None else d.saturated[keep],
                      None if d.mag_t_s is None else d.mag_t_s[mag_keep], None if d.mag is None else d.mag[mag_keep])


def fit_file(source, output, settings: CalibrationSettings | None = None, *, skip_nan: bool = False,
             start_s: float | None = None, end_s: float | None = None, segment_map=(),
             arguments: dict | None = None) -> FitReport:
    """Fit every segment of ``source``; write cal.json to ``output`` (path or -).

    start_s / end_s: fit only the samples this many seconds after each module's first sample.
    segment_map: ``--segment`` values (:mod:`armtrack.pipeline.engine.segments`).
    """
    if start_s is not None and end_s is not None and end_s <= start_s:
        raise ArmtrackError(f"--end ({end_s:g} s) must come after --start ({start_s:g} s)")
    settings = settings or CalibrationSettings()
    rec = read_input(source, _module_topics, segment_map, hash_input=True)
    segments = sorted(rec.segments)
    cal: dict = {
        "format": FORMAT, "version": VERSION,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "armtrack_version": __version__,
        "source": {"file": os.path.basename(str(rec.source)), "sha256": rec.sha256},
        "settings": {"sensors": list(settings.sensors), "mag_model": settings.mag_model,
                     "field_strength": settings.field_strength, "gravity": settings.gravity,
                     "gyro_matrix": settings.gyro_matrix, "detector": vars(settings.detector).copy(),
                     "start_s": start_s, "end_s": end_s, "segment": list(segment_map),
                     **(arguments or {})},
        "units": UNITS,
        "segments": {},
    }
    report = FitReport(cal)
    for seg in segments:
        data, notes = _module_data(rec, seg, skip_nan, (start_s, end_s))
        block, warnings, _ = fit_module(seg, data, settings)
        cal["segments"][seg] = block
        report.warnings += notes + warnings
    with atomic_output(output) as f:
        f.write((json.dumps(cal, indent=2) + "\n").encode())
    return report


def apply_file(source, output, cal_file: str, segment_map=(), arguments: dict | None = None) -> dict[str, int]:
    """Write ``source`` with calibrated topics added; returns messages per new topic."""
    try:
        with open(cal_file) as f:
            text = f.read()
    except OSError as e:
        raise io_fault(e, cal_file, writing=False) from None
    cal = load_calibration(text, cal_file)
    rec = read_stage_input(source, _module_topics, segment_map)
    segments = sorted(rec.segments)
    missing = [s for s in segments if s not in cal["segments"]]
    if len(missing) == len(segments):
        raise ArmtrackError(f"{cal_file} has no calibration for {', '.join(segments)} (it has "
                            f"{', '.join(cal['segments']) or 'none'}): fit one from a recording of these modules")
    written: dict[str, tuple] = {}
    for seg in segments:
        if seg in missing:
            continue
        block = segment_block(cal, seg)
        imu = rec.topic(f"/{seg}/imu")
        written[f"/{seg}/imu/calibrated"] = ("sensor_msgs/msg/Imu", {
            "t": imu.t, "angular_velocity": apply_sensor(imu["angular_velocity"], block.get("gyroscope"), "gyroscope"),
            "linear_acceleration": apply_sensor(imu["linear_acceleration"], block.get("accelerometer"), "accelerometer"),
            "orientation_covariance": no_orientation_covariance(len(imu.t))}, seg)
        if f"/{seg}/mag" in rec.topics:
            m = rec.topic(f"/{seg}/mag")
            written[f"/{seg}/mag/calibrated"] = ("sensor_msgs/msg/MagneticField", {
                "t": m.t, "magnetic_field": apply_sensor(m["magnetic_field"], block.get("magnetometer"), "magnetometer")},
                seg)
    with stage_writer(output, source, rec, written, skip_attachments={ATTACHMENT}) as w:
        for topic, (type_name, columns, frame) in written.items():
            w.write_topic(topic, type_name, columns, frame_id=frame)
        w.add_attachment(ATTACHMENT, text.encode())
        w.add_metadata(PROVENANCE, provenance("calibrate apply", {"cal": cal_file, "segment": list(segment_map),
                                                                  **(arguments or {})},
                                              {rec.source: rec.sha256}))
    return {topic: len(cols["t"]) for topic, (_, cols, _) in written.items()}
