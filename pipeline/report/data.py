"""What ``armtrack report`` shows: the series and the summary numbers, read from a fused or kinematics file.

Every number comes from the library: epsilon from ``/<segment>/fusion`` (what fuse computed),
orientation, position and joint errors from :class:`armtrack.pipeline.evaluate.Scoring`
(the BROAD metric, as ``armtrack evaluate``), and the accelerometer's implied attitude from
:mod:`armtrack.fusion.observation` and :func:`armtrack.metrics.observation_tilt_error`.

One pass over the recording's blocks (:mod:`armtrack.pipeline.engine.joined`): each figure's series
keeps only the samples it draws, at places known from the index up front (:func:`thinned`),
and the summary is made of running sums, so the memory is the same at any length.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from armtrack.calibration.cal_json import apply_sensor, segment_block, validate_calibration
from armtrack.calibration.static_intervals import static_intervals
from armtrack.error_sums import Squares
from armtrack.errors import ArmtrackError
from armtrack.formats.remote import display_name
from armtrack.metrics import observation_tilt_error
from armtrack.pipeline.engine.source import run_streamed
from armtrack.pipeline.evaluate import Evaluation, Scoring, evaluated_topic, whole_with_references
from armtrack.pipeline.engine.joined import Follow, Joined, JoinedBlock, run_pass
from armtrack.pipeline.engine.stage_io import read_input
from armtrack.pipeline.truth import TruthAlignment, align_truth, alignment_dict, parse_truth_options, truth_topics
from armtrack.units import G

#: a figure draws at most 2 MAX_POINTS samples of a series (:func:`thinned`)
MAX_POINTS = 6000
#: the calibration figure's static intervals are found in the first this many IMU samples
#: (30 min at 200 Hz: a calibration is made at the start), so that the figure's memory is bounded
STATIC_SAMPLES = 360_000
#: the orientation estimates the summary shows: topic suffix after ``/<segment>/orientation`` -> the
#: name in its keys (None: "compensated" or "fused", as the segment is); only these are scored
SHOWN = {"": None, "/uncompensated": "uncompensated", "/device": "device"}


@dataclass
class SegmentSeries:
    """One segment's series at the fusion samples a figure draws (:func:`thinned`; t_s from the
    recording's first fusion sample)."""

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


def thinned(n: int) -> np.ndarray:
    """The places of the ``n`` samples a figure draws: every ``max(1, n // MAX_POINTS)``-th, so
    that a figure holds between MAX_POINTS and 2 MAX_POINTS samples at any length."""
    return np.arange(0, n, _step(n))


def _step(n: int) -> int:
    return max(1, n // MAX_POINTS)


def _reported(topic: str) -> bool:
    """What the report reads: every armtrack topic (not the other topics of a bag: no /tf)."""
    parts = topic.strip("/").split("/")
    return topic.startswith(("/truth/", "/arm/")) or (len(parts) >= 2 and parts[1] in (
        "imu", "mag", "fusion", "orientation"))


def read_report_data(source, truth=(), segment_map=()) -> ReportData:
    """The report's series and summary from ``source``.

    truth: ``--truth`` values, a motion-capture reference per segment (:mod:`armtrack.pipeline.truth`);
    segment_map: ``--segment`` values (:mod:`armtrack.pipeline.engine.segments`).

    Streamed (:mod:`armtrack.pipeline.engine.source`): one pass over an indexed file's blocks;
    the summary from running sums, the figures' series from the samples they draw
    (:func:`thinned`, whose places the index gives before the first block). With ``truth`` the
    recording is read whole: the alignment of a motion-capture reference takes every sample.
    """
    truth_map = parse_truth_options(truth)
    if not truth_map:
        return run_streamed(_report_data, source, _read, segment_map, required=False, hashed=False)
    decoded, raw = truth_topics(truth_map)
    rec = read_input(source, lambda t: _reported(t) or t in decoded, segment_map, required=True, raw=sorted(raw))
    alignments, references = align_truth(rec, truth_map)
    return _report_data(whole_with_references(rec, references), set(references), alignments)


def _read(topic: str) -> bool:
    return _reported(topic) or evaluated_topic(topic)


def _report_data(src, referenced: set[str] = frozenset(), alignments=()) -> ReportData:
    rec = src.rec
    names = {t for t in src.names() if _read(t)}
    segments = sorted(t.split("/")[1] for t in names if t.count("/") == 2 and t.endswith("/fusion"))
    if not segments:
        raise ArmtrackError(f"{rec.source} has no /<segment>/fusion topic: run armtrack fuse on it first "
                            f"(the report reads a fused or kinematics file)")
    cal = None
    if rec.attachment("calibration.json") is not None:
        cal = validate_calibration(json.loads(rec.attachment("calibration.json").data), "calibration.json")
    data = ReportData(rec.source, {}, None, None, cal, alignments=list(alignments))
    data.provenance = [dict(values) for name, values in rec.metadata if name == "armtrack.provenance"]
    streams = [SegmentStream(src, names, seg, cal, referenced) for seg in segments]
    blocks = cal["segments"] if cal is not None else {}  # the calibration figure's segments
    raws = [RawStream(src, names, seg) for seg in segments if blocks.get(seg) and f"/{seg}/imu" in names]
    arm = ArmStream(src, names) if "/arm/wrist" in names else None
    scoring = None
    if any(s.truth for s in streams):
        aligned = {ta.estimate for ta in alignments}  # the page gives each one's RMSE
        scoring = Scoring(src, referenced, offset_free=False, scored=lambda t: t in aligned or _shown(t) is not None)
    joins = [j for part in (*streams, *raws, arm) if part is not None for j in part.joins()]
    scored = scoring.joins() if scoring is not None else []
    run_pass(src, joins + scored)
    t0 = min((s.t0 for s in streams if s.t0 is not None), default=0)
    for s in streams:
        data.segments[s.seg] = s.series(t0)
    data.raw = {r.seg: r.series(t0) for r in raws}
    if arm is not None:
        data.arm = arm.series(t0)
    try:
        data.evaluation = scoring.conclude(scored) if scoring is not None else None
    except ArmtrackError:
        data.evaluation = None
    data.summary = summarize(data, {s.seg: s.summary() for s in streams})
    return data


class _Drawn:
    """The samples a figure draws, gathered from the blocks of a :class:`Joined` given only
    those (``every=_step(n)``: the :func:`thinned` places)."""

    def __init__(self):
        self.parts: dict[str, list] = {}

    def add(self, **columns) -> None:
        for key, values in columns.items():
            if values is not None:
                self.parts.setdefault(key, []).append(np.asarray(values))

    def get(self, key: str):
        parts = self.parts.get(key)
        return np.concatenate(parts) if parts else None


def _peak_rms(s: Squares, scale: float = 1.0) -> tuple[float, float]:
    return (s.max() / scale, s.rmse() / scale) if s.n else (float("nan"), float("nan"))


def _finite(x: np.ndarray) -> np.ndarray:
    return x[np.isfinite(x)]


def _calibrated(block: dict, sensor: str, column: str):
    """A prepare for :class:`Follow`: the column corrected as ``block`` (cal.json) says."""
    def prepare(piece):
        return apply_sensor(piece[column], block.get(sensor), sensor)
    return prepare


class SegmentStream:
    """One segment's series and summary, at its fusion's samples."""

    QUATERNIONS = ("fused", "uncompensated", "truth", "device")

    def __init__(self, src, names: set[str], seg: str, cal: dict | None, referenced: set[str]):
        self.seg = seg
        self.fusion = f"/{seg}/fusion"
        # the columns a fusion topic may have (one of an earlier armtrack kept the specific force)
        self.columns = ("epsilon_raw", "epsilon_compensated", "specific_force", "specific_force_compensated")
        follows: dict[str, Follow] = {}
        # the IMU's, calibrated, for a fusion topic that did not keep the specific force (used
        # only where it did not: which it did is known from its first block)
        for name, calibrated in ((f"/{seg}/imu/calibrated", True), (f"/{seg}/imu", False)):
            if name in names:
                block = {} if calibrated else segment_block(cal, seg)
                follows["acc"] = Follow(name, "linear_acceleration",
                                        prepare=_calibrated(block, "accelerometer", "linear_acceleration"))
                break
        for name, calibrated in ((f"/{seg}/mag/calibrated", True), (f"/{seg}/mag", False)):
            if name in names and src.count(name) >= 2:
                block = {} if calibrated else segment_block(cal, seg)
                follows["mag"] = Follow(name, "magnetic_field",
                                        prepare=_calibrated(block, "magnetometer", "magnetic_field"), finite_rows=True)
                break
        for key, topic in zip(self.QUATERNIONS, (f"/{seg}/orientation", f"/{seg}/orientation/uncompensated",
                                                 f"/truth/{seg}/orientation", f"/{seg}/orientation/device")):
            if topic in names:
                follows[key] = Follow(topic, "quaternion", "quaternion")
        for key, topic in (("ref uncompensated", f"/{seg}/orientation/uncompensated"),
                           ("ref device", f"/{seg}/orientation/device")):
            if topic in referenced:
                follows[key] = Follow(f"/truth{topic}", "quaternion", "quaternion")
        self.truth = "truth" in follows
        # every sample for the summary's sums (the attitude errors need the force and the truth,
        # whose drawn samples are taken from there); the figure's samples alone for the rest
        self.summed = {k: follows[k] for k in ("acc", "truth") if k in follows} if self.truth else {}
        self.step = _step(src.count(self.fusion))
        self.joined = Joined(self.fusion, self.columns, self.summed)
        self.drawn_joined = Joined(self.fusion, self.columns, {k: f for k, f in follows.items() if k not in self.summed},
                                   every=self.step)
        self.drawn = _Drawn()
        self.sums = {k: Squares() for k in ("eps_raw", "eps_comp", "obs_raw", "obs_comp")}
        self.comp_finite = self.eps_comp_finite = self.force_seen = False
        self.t0: int | None = None

    def joins(self):
        return [(self.joined, self.push), (self.drawn_joined, self.draw)]

    def push(self, b: JoinedBlock) -> None:
        if self.t0 is None:
            self.t0 = int(b.t[0])
        c, v = b.clock, b.values
        eps_raw, eps_comp = c["epsilon_raw"], c.get("epsilon_compensated")
        self.sums["eps_raw"].add(_finite(eps_raw))
        if eps_comp is not None:
            self.sums["eps_comp"].add(_finite(eps_comp))
            self.eps_comp_finite |= bool(np.isfinite(eps_comp).any())
        # the specific force as fused: the fusion topic's, else the IMU's (calibrated)
        force = c["specific_force"] if "specific_force" in c else v.get("acc")
        self.force_seen |= force is not None
        comp = c.get("specific_force_compensated")
        comp_here = comp is not None and bool(np.isfinite(comp).any())  # NaN where fuse did not compensate
        self.comp_finite |= comp_here
        if self.truth and force is not None:
            self.sums["obs_raw"].add(_finite(observation_tilt_error(force, v["truth"])))
            if comp_here:  # else every error is NaN: none counts
                self.sums["obs_comp"].add(_finite(observation_tilt_error(comp, v["truth"])))
        if self.summed:
            drawn = b.index % self.step == 0  # the places the drawn join gives, in the same order
            self.drawn.add(**{k: v[k][drawn] for k in self.summed})

    def draw(self, b: JoinedBlock) -> None:
        c, v = b.clock, b.values
        self.drawn.add(t=b.t, eps_raw=c["epsilon_raw"], eps_comp=c.get("epsilon_compensated"),
                       force=c.get("specific_force"), comp=c.get("specific_force_compensated"),
                       **{k: v.get(k) for k in ("acc", *self.QUATERNIONS, "mag", "ref uncompensated", "ref device")})

    def series(self, t0: int) -> SegmentSeries:
        g = self.drawn.get
        comp = g("comp") if self.comp_finite else None
        t = g("t")
        force = g("force") if g("force") is not None else g("acc")
        return SegmentSeries(
            self.seg, (t - t0) / 1e9 if t is not None else np.zeros(0), g("eps_raw"),
            g("eps_comp") if self.eps_comp_finite else None, force, comp, g("mag"),
            g("fused"), g("uncompensated"), g("truth"), "compensated" if comp is not None else "without compensation",
            g("device"), {key: g(f"ref {key}") for key in ("uncompensated", "device") if g(f"ref {key}") is not None})

    def summary(self) -> dict:
        """epsilon (g) and the accelerometer's attitude error (deg): peak and RMS over every sample."""
        row: dict = {}
        row["epsilon_raw_peak_g"], row["epsilon_raw_rms_g"] = _peak_rms(self.sums["eps_raw"], G)
        if self.eps_comp_finite:
            row["epsilon_compensated_peak_g"], row["epsilon_compensated_rms_g"] = _peak_rms(self.sums["eps_comp"], G)
        if self.truth and self.force_seen:
            deg = np.radians(1.0)
            row["observation_error_raw_peak_deg"], row["observation_error_raw_rms_deg"] = _peak_rms(self.sums["obs_raw"], deg)
            if self.comp_finite:
                row["observation_error_compensated_peak_deg"], row["observation_error_compensated_rms_deg"] = (
                    _peak_rms(self.sums["obs_comp"], deg))
        return row


class RawStream:
    """A segment's raw IMU and magnetometer for the calibration figure: the samples drawn, and
    the static intervals of the first :data:`STATIC_SAMPLES` IMU samples."""

    def __init__(self, src, names: set[str], seg: str):
        self.seg = seg
        imu = f"/{seg}/imu"
        self.imu = Joined(imu, ("angular_velocity", "linear_acceleration"), {})
        self.imu_drawn = Joined(imu, ("angular_velocity",), {}, every=_step(src.count(imu)))
        mag = f"/{seg}/mag"
        self.mag = Joined(mag, ("magnetic_field",), {}, every=_step(src.count(mag))) if mag in names else None
        self.drawn = _Drawn()
        self.mag_drawn = _Drawn()
        self.head: dict[str, list] = {"t": [], "gyro": [], "acc": []}
        self.kept = 0

    def joins(self):
        out = [(self.imu, self.push), (self.imu_drawn, lambda b: self.drawn.add(t=b.t, gyro=b.clock["angular_velocity"]))]
        if self.mag is not None:
            out.append((self.mag, lambda b: self.mag_drawn.add(mag=b.clock["magnetic_field"])))
        return out

    def push(self, b: JoinedBlock) -> None:
        take = min(len(b), STATIC_SAMPLES - self.kept)
        if take > 0:
            for key, values in (("t", b.t), ("gyro", b.clock["angular_velocity"]), ("acc", b.clock["linear_acceleration"])):
                self.head[key].append(np.asarray(values[:take], float if key != "t" else np.int64))
            self.kept += take

    def series(self, t0: int) -> dict:
        t = np.concatenate(self.head["t"]) if self.head["t"] else np.zeros(0, np.int64)
        iv = static_intervals((t - t0) / 1e9, np.concatenate(self.head["gyro"]) if self.kept else np.zeros((0, 3)),
                              np.concatenate(self.head["acc"]) if self.kept else np.zeros((0, 3)))
        t_s = (t - t0) / 1e9
        drawn_t = self.drawn.get("t")
        return {"t_s": (drawn_t - t0) / 1e9 if drawn_t is not None else np.zeros(0), "gyro": self.drawn.get("gyro"),
                "mag": self.mag_drawn.get("mag"),
                "static_s": np.column_stack([t_s[iv.start], t_s[iv.stop - 1]]) if len(iv) else np.zeros((0, 2))}


class ArmStream:
    """The arm's series at ``/arm/wrist``'s samples: the elbow, the truth, the joint angles."""

    def __init__(self, src, names: set[str]):
        follows = {"elbow": Follow("/arm/elbow", "point")}
        for key in ("wrist", "elbow"):
            if f"/truth/arm/{key}" in names and "/truth/arm/wrist" in names:
                follows[f"true_{key}"] = Follow(f"/truth/arm/{key}", "point")
        if "/arm/joint_angles" in names:
            follows["joints"] = Follow("/arm/joint_angles", "position")
            if "/truth/arm/joint_angles" in names:
                follows["true_joints"] = Follow("/truth/arm/joint_angles", "position", unwrap=True)
        self.joined = Joined("/arm/wrist", ("point",), follows, every=_step(src.count("/arm/wrist")))
        self.drawn = _Drawn()

    def joins(self):
        return [(self.joined, lambda b: self.drawn.add(t=b.t, wrist=b.clock["point"], **b.values))]

    def series(self, t0: int) -> dict:
        g = self.drawn.get
        t = g("t")
        arm = {"t_s": (t - t0) / 1e9 if t is not None else np.zeros(0), "wrist": g("wrist"), "elbow": g("elbow")}
        for key in ("true_wrist", "true_elbow"):
            if key in self.joined.followers:
                arm[key] = g(key)
        joints = self.joined.followers.get("joints")
        if joints is not None and joints.strings is not None:
            arm["joint_names"] = list(joints.strings["name"])
            arm["joints"] = g("joints")
            truth = self.joined.followers.get("true_joints")
            if truth is not None and truth.strings is not None:
                idx = {n: i for i, n in enumerate(truth.strings["name"])}
                values = g("true_joints")
                arm["true_joints"] = np.column_stack([values[:, idx[n]] if n in idx else np.full(len(values), np.nan)
                                                      for n in arm["joint_names"]])
        return arm


def _shown(topic: str) -> str | None:
    """The :data:`SHOWN` suffix of an orientation estimate topic, or None."""
    main = f"/{topic.strip('/').split('/')[0]}/orientation"
    suffix = topic[len(main):]
    return suffix if topic.startswith(main) and suffix in SHOWN else None


def summarize(data: ReportData, rows: dict[str, dict]) -> dict:
    """The summary table: epsilon, observation and orientation errors per segment (``rows``: each
    segment's own figures); arm errors."""
    out: dict = {"source": display_name(data.source), "segments": {}}
    for seg, s in data.segments.items():
        row = dict(rows[seg])
        if data.evaluation is not None:
            for topic, e in data.evaluation.rows:
                suffix = _shown(topic)
                if suffix is None or not topic.startswith(f"/{seg}/"):
                    continue
                key = SHOWN[suffix] or ("compensated" if s.compensated is not None else "fused")
                row[f"orientation_{key}_rmse_deg"], row[f"orientation_{key}_peak_deg"] = e.total_rmse_deg, e.total_peak_deg
        out["segments"][seg] = row
    if data.alignments:
        out["alignment"] = {ta.estimate: alignment_dict(ta) for ta in data.alignments}
    if data.evaluation is not None:
        out["positions"] = {t: {"rmse_cm": e.rmse_m * 100, "peak_cm": e.peak_m * 100} for t, e in data.evaluation.positions}
        out["joints"] = {j: {"rmse_deg": e.rmse_deg, "peak_deg": e.peak_deg} for j, e in data.evaluation.joints}
    return out
