"""``armtrack fuse``: read the sensor topics, fuse every segment, write orientations.

Inputs, per segment (any ``/<segment>/imu``, or a bag's topics mapped as
:mod:`armtrack.pipeline.engine.segments` says): ``/<segment>/imu/calibrated`` and
``/<segment>/mag/calibrated`` when the file has them, else the raw topics corrected with
``cal.json`` when given. The arm geometry comes from ``arm.json`` (attachment, or a file).
Both arm segments with a known geometry are lever-arm compensated; both without one (two
sensors on an arm, no arm.json) each with :meth:`FusionSettings.free_arm`; any other IMU (a
single hand-held one, as in BROAD, whatever its segment's name) with
:meth:`FusionSettings.free_imu`.

One path for every recording: the sensor topics come a block at a time from the source
(:mod:`armtrack.pipeline.engine.source`: an indexed file's chunks, or the recording read whole
where the index cannot serve), the filters run on them (:mod:`armtrack.pipeline.fuse.bank`),
and their output is written as it comes, beside the input's chunks copied through.
"""

from __future__ import annotations

import contextlib
import json
from dataclasses import replace

import numpy as np

from armtrack.arm import ArmGeometry
from armtrack.calibration.cal_json import load_calibration
from armtrack.errors import ArmtrackError
from armtrack.formats.io_faults import io_fault
from armtrack.formats.mcap.log_records import log_record
from armtrack.formats.mcap.provenance import PROVENANCE, provenance
from armtrack.fusion.arm_stream import shares_heading
from armtrack.fusion.settings import EARTH_FIELD_T, FusionSettings
from armtrack.pipeline.engine.read_ahead import read_ahead
from armtrack.pipeline.engine.source import NeedsWholeRecording, run_streamed
from armtrack.pipeline.engine.spill import beside
from armtrack.pipeline.fuse import magnetometer
from armtrack.pipeline.fuse.bank import (FLUSH_MESSAGES, FilterBank, FuseJob, SmoothingBank, kinds, read_blocks,
                                         read_fields, segment_feed)
from armtrack.pipeline.fuse.magnetometer import MAGNETOMETER, FieldDecision
from armtrack.pipeline.fuse.report import FuseReport
from armtrack.pipeline.engine.stage_io import LOG_TOPIC, stage_writer

COMPENSATION = ("on", "off", "both")
CALIBRATION_ATTACHMENT = "calibration.json"
#: armtrack: adaptive tilt noise and the gyro scale-factor term; paper: fixed R, as published.
FILTERS = ("armtrack", "paper")
#: how the gyro's samples were made (FusionSettings.gyro_sampling); auto: from the recording
GYRO_SAMPLING = ("auto", "average", "instant")


def recorded_gyro_sampling(rec) -> str:
    """``instant`` for the paper's analog gyros (ADC samples): recordings that ``armtrack simulate``
    made (its samples are exact, instantaneous rates) or that ``capture`` read with the paper's
    device profile; ``average`` otherwise (a digital IMU's samples are means over their period)."""
    for values in rec.metadata_records(PROVENANCE):
        stage = values.get("stage")
        try:
            arguments = json.loads(values.get("arguments", "{}"))
        except ValueError:
            arguments = {}
        if stage_gyro_sampling(stage, arguments) == "instant":
            return "instant"
    return "average"


def stage_gyro_sampling(stage: str | None, arguments: dict) -> str:
    """How the gyro samples of a recording that ``stage`` made with ``arguments`` were made
    (:func:`recorded_gyro_sampling`)."""
    return "instant" if stage == "simulate" or (stage == "capture" and arguments.get("profile") == "paper") else "average"


def fusion_columns(t_ns: np.ndarray, main, comp) -> dict[str, np.ndarray]:
    """The columns of ``/<segment>/fusion`` (armtrack_msgs/msg/Fusion, float32 diagnostics), from
    the main fusion and the compensated one (or None); a SegmentOutput or a StreamOutput each."""
    n = len(t_ns)
    f32 = np.float32
    return {
        "t": t_ns, "epsilon_raw": main.epsilon_raw.astype(f32),
        "epsilon_compensated": comp.result.epsilon.astype(f32) if comp else np.full(n, np.nan, f32),
        "gyro_bias": main.result.bias.astype(f32), "innovation": main.result.innovation.astype(f32),
        "nis": main.result.nis.astype(f32), "flags": main.result.flags.astype(np.uint8),
        "specific_force_compensated": comp.compensated.astype(f32) if comp else np.full((n, 3), np.nan, f32),
    }


def fuse_file(source, output, *, compensation: str = "both", cal_file: str | None = None,
              arm_file: str | None = None, smoother: bool = False, filter_kind: str = "armtrack",
              gyro_sampling: str = "auto", magnetometer: str = "auto", segment_map=(), arguments: dict | None = None,
              progress=None) -> FuseReport:
    """Fuse ``source`` into ``output``; ``progress(step)`` is called as the work goes on.

    magnetometer: ``auto`` (each segment's field used where it looks calibrated,
        :mod:`armtrack.pipeline.fuse.magnetometer`), ``use`` or ``ignore``.
    segment_map: ``--segment`` values (``NAME=IMU_TOPIC,MAG_TOPIC``), :mod:`armtrack.pipeline.engine.segments`.
    """
    progress = progress or (lambda step: None)
    progress("reading")
    if compensation not in COMPENSATION:
        raise ArmtrackError(f"--compensation must be one of {', '.join(COMPENSATION)}")
    if filter_kind not in FILTERS:
        raise ArmtrackError(f"--filter must be one of {', '.join(FILTERS)}")
    if gyro_sampling not in GYRO_SAMPLING:
        raise ArmtrackError(f"--gyro-sampling must be one of {', '.join(GYRO_SAMPLING)}")
    if magnetometer not in MAGNETOMETER:
        raise ArmtrackError(f"--magnetometer must be one of {', '.join(MAGNETOMETER)}")
    cal_text = _read(cal_file) if cal_file else None
    cal = load_calibration(cal_text, cal_file) if cal_file else None
    options = {"compensation": compensation, "cal": cal_file, "smoother": smoother, "filter": filter_kind,
               "gyro_sampling": gyro_sampling, "magnetometer": magnetometer, "arm": arm_file,
               "segment": list(segment_map), **(arguments or {})}

    def stage(src) -> FuseReport:
        job = _job(src.rec, compensation, arm_file, filter_kind, gyro_sampling)
        return _fuse(src, source, output, job, cal, cal_text, options, smoother, progress)

    return run_streamed(stage, source, _sensor_topic, segment_map)


def _job(rec, compensation: str, arm_file: str | None, filter_kind: str, gyro_sampling: str) -> FuseJob:
    geometry = None
    if arm_file:
        geometry = ArmGeometry.from_json(_read(arm_file))
    elif rec.attachment("arm.json") is not None:
        geometry = ArmGeometry.from_json(rec.attachment("arm.json").data.decode())
    sampling = recorded_gyro_sampling(rec) if gyro_sampling == "auto" else gyro_sampling
    return fuse_job(geometry, sampling, compensation, filter_kind)


def fuse_job(geometry: ArmGeometry | None, sampling: str, compensation: str = "both",
             filter_kind: str = "armtrack") -> FuseJob:
    """The filters fuse runs, and their settings: ``sampling`` (FusionSettings.gyro_sampling) as
    the recording tells it, ``compensation`` and ``filter_kind`` as --compensation and --filter."""
    # fuse's fields are in T (sensor_msgs/MagneticField), so it knows which norms the Earth's can have
    fixed = dict(gyro_sampling=sampling, earth_field=EARTH_FIELD_T)
    settings = replace(FusionSettings.paper() if filter_kind == "paper" else FusionSettings(), **fixed)
    free_settings = replace(FusionSettings.free_imu(), **fixed)
    arm_free_settings = replace(FusionSettings.free_arm(), **fixed)
    modes = {"on": ("on",), "off": ("off",), "both": ("on", "off")}[compensation]
    return FuseJob(modes, settings, free_settings, geometry, arm_free_settings)


def _topic_names(kinds: dict[str, list[str]]) -> dict[str, tuple[str, dict[str, str]]]:
    """Per segment: the main kind (its /<segment>/orientation and fusion), and each kind's topic."""
    names = {}
    for seg, keys in kinds.items():
        main_key = "compensated" if "compensated" in keys else keys[0]
        names[seg] = (main_key, {key: f"/{seg}/orientation" if key == main_key else f"/{seg}/orientation/{key}"
                                 for key in keys})
    return names


def _mode(main_key: str, arm_free: bool) -> str:
    if main_key != "free":
        return main_key
    return "arm segment, no lever arm known" if arm_free else "single IMU, no lever arm known"


def _provenance(rec, job: FuseJob, options: dict, sha256: str) -> dict[str, str]:
    if options["gyro_sampling"] == "auto":  # as the recording told it
        options = {**options, "gyro_sampling": job.settings.gyro_sampling}
    return provenance("fuse", options, {rec.source: sha256})


def _fuse(src, source, output, job: FuseJob, cal, cal_text, options, smoother: bool, progress) -> FuseReport:
    rec = src.rec
    segments = sorted(rec.segments)
    feeds = {seg: segment_feed(src, seg, cal) for seg in segments}
    mode = options["magnetometer"]
    # auto: a first pass over the field topics alone, for the judgement of each segment's field
    fields = read_fields(src, feeds) if mode == "auto" else {seg: (None, None) for seg, feed in feeds.items()
                                                              if feed.topics["mag"]}
    decisions = _decisions(fields, mode, {seg: feed.corrected for seg, feed in feeds.items()})
    for seg, d in decisions.items():
        if not d.used:
            feeds[seg].leave_out_field()
    has_mag = {seg: feed.topics["mag"] is not None for seg, feed in feeds.items()}

    def make_bank(stack):
        if not smoother:
            return FilterBank(segments, has_mag, job)
        # the smoother's blocks wait on the disk beside the output
        samples = max(src.count(feed.topics["imu"]) for feed in feeds.values())
        store = stack.enter_context(beside(output, what="the smoother's spill files", expected_bytes=samples * (
            SmoothingBank.bytes_per_sample(segments, has_mag, job))))
        return SmoothingBank(segments, has_mag, job, store)

    probes = {seg: d.probe for seg, d in decisions.items() if d.probe is not None}
    made = kinds(segments, job)
    names = _topic_names({seg: made[seg] for seg in segments})
    written = {t for _, topics in names.values() for t in topics.values()} | {f"/{seg}/fusion" for seg in names}
    if src.indexed and written & set(rec.channels):  # the copy then goes message by message
        raise NeedsWholeRecording("the input's own topics rewritten")
    # the device's own fusion, read from its Imu messages, beside armtrack's for evaluate and report
    device = sorted({f"/{seg}/orientation/device" for seg in segments} & src.derived())
    written |= set(device)
    progress(f"fusing {', '.join(segments)}")
    peaks = {seg: [-np.inf, -np.inf] for seg in names}
    counts = dict.fromkeys(names, 0)
    g = job.settings.gravity

    def write(w, outputs: dict) -> int:
        n = 0
        for (seg, key), out in sorted(outputs.items()):
            if not len(out):
                continue
            t_ns = np.rint(out.rows["t"] * 1e9).astype(np.int64)
            main_key, topics = names[seg]
            w.write_topic(topics[key], "geometry_msgs/msg/QuaternionStamped",
                          {"t": t_ns, "quaternion": out.result.q}, frame_id="world")
            n += len(t_ns)
            if key == main_key:
                if seg in probes:
                    probes[seg].push(t_ns, out.result.q)
                comp = out if key == "compensated" else None
                w.write_topic(f"/{seg}/fusion", "armtrack_msgs/msg/Fusion", fusion_columns(t_ns, out, comp),
                              frame_id=seg)
                counts[seg] += len(t_ns)
                n += len(t_ns)
                peaks[seg][0] = max(peaks[seg][0], float(np.fmax.reduce(np.abs(out.epsilon_raw), initial=-np.inf)))
                if comp is not None:
                    peaks[seg][1] = max(peaks[seg][1], float(np.fmax.reduce(np.abs(out.result.epsilon),
                                                                             initial=-np.inf)))
        return n

    # the output first (a path that cannot be written says so before any work), the spill beside it
    with stage_writer(output, source, rec, written,
                      skip_attachments={CALIBRATION_ATTACHMENT} if cal_text else ()) as w, \
            contextlib.ExitStack() as stack:
        w.flush_behind()  # the input's chunks start copying now, beside the reading and filtering
        bank = make_bank(stack)
        held = 0

        def written_out(outputs) -> None:
            nonlocal held
            held += write(w, outputs)
            if held >= FLUSH_MESSAGES:
                w.flush_behind()
                held = 0

        for blocks in read_ahead(read_blocks(src, feeds)):
            written_out(bank.push(blocks))
        progress("writing")
        for outputs in bank.finish():
            written_out(outputs)
        for topic in device:
            d = rec.topic(topic)
            w.write_topic(topic, d.type_name, {"t": d.t, "quaternion": d["quaternion"]}, frame_id="world")
        if cal_text:  # the calibration the raw topics were corrected with travels with them
            w.add_attachment(CALIBRATION_ATTACHMENT, cal_text.encode())
        _tell(w, decisions, fields)
        w.add_metadata(PROVENANCE, _provenance(rec, job, options, src.sha256()))
    report = FuseReport()
    for seg, (main_key, _) in names.items():
        raw, comp = (p if np.isfinite(p) else np.nan for p in peaks[seg])
        report.segments[seg] = {"samples": counts[seg], "mode": _mode(main_key, job.arm_free(seg, segments)),
                                "eps_raw_peak_g": raw / g,
                                "eps_comp_peak_g": comp / g if main_key == "compensated" else None}
    _forearm_alone(report, job, has_mag)
    report.add_decisions(decisions)
    return report


def _forearm_alone(report: FuseReport, job: FuseJob, has_mag: dict[str, bool]) -> None:
    """Say so where the compensated arm fused its forearm as the baseline: without a field on
    both segments their headings are not one world's (:func:`shares_heading`)."""
    forearm = report.segments.get("forearm")
    if forearm is None or forearm["mode"] != "compensated" or shares_heading(has_mag.get("upper_arm", False),
                                                                             has_mag.get("forearm", False)):
        return
    forearm["mode"] = ("not compensated (the elbow's term needs both segments' headings in the field's world; "
                       "one was fused without its field)")
    forearm["eps_comp_peak_g"] = None


def _decisions(fields: dict, mode: str, corrected: dict[str, bool]) -> dict[str, FieldDecision]:
    """Per segment with a field (``fields``: the samples its judgement takes, stamps and values):
    whether it is used (``mode``: --magnetometer)."""
    return {seg: magnetometer.decide(seg, mode, tm, values, corrected[seg]) for seg, (tm, values) in sorted(fields.items())}


def _tell(w, decisions: dict[str, FieldDecision], fields: dict) -> None:
    """The decisions' warnings to /armtrack/log (at each segment's first field sample), and the
    magnetometer record to the metadata; once the segments are fused (the heading errors need them)."""
    for d in decisions.values():
        d.finish()
    # only a judgement warns, and it had samples
    lines = [(int(fields[seg][0][0]), d.warning()) for seg, d in decisions.items() if d.warning()]
    if lines:
        w.write_messages(LOG_TOPIC, "rcl_interfaces/msg/Log", [log_record(t, m, "armtrack.fuse") for t, m in lines],
                         np.array([t for t, _ in lines], np.int64))
    if decisions:
        w.add_metadata(magnetometer.RECORD, magnetometer.metadata(decisions))


def _sensor_topic(topic: str) -> bool:
    """The topics fuse reads: every segment's imu and mag, calibrated or not, and saturation."""
    parts = topic.strip("/").split("/")
    return len(parts) >= 2 and parts[0] != "truth" and parts[1] in ("imu", "mag")


def _read(path: str) -> str:
    try:
        with open(path) as f:
            return f.read()
    except OSError as e:
        raise io_fault(e, path, writing=False) from None
