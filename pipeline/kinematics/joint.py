"""The joint from a fused recording, in passes over its blocks: the steps from the motion to the
mounts (:mod:`armtrack.kinematics.joint_axes`, :mod:`~armtrack.kinematics.joint_filter`,
:mod:`~armtrack.kinematics.joint_center`, :func:`~armtrack.kinematics.alignment.align_motion`).

The inputs are :class:`~armtrack.pipeline.kinematics.feed.JointBlock` blocks (both fused
orientations, rates less the fusion's bias, specific forces, the fields where both sensors'
are trusted, all at the upper arm's stamps). :class:`JointTracking` takes them up to three times:

1. the statistics: the axes' fit windows (:class:`~armtrack.kinematics.axis_fit.FitWindows`),
   the recording's first :data:`~armtrack.kinematics.joint_filter.ADAPT_S` seconds (the error
   levels, the initial relative heading), the field's interval, the samples' count;
2. with the axes fitted from the motion: the joint filter over the recording, and the samples
   the joint centre and the mounts are found from (:class:`~armtrack.kinematics.joint_center.CenterSamples`,
   every :data:`~armtrack.kinematics.alignment.STATISTICS_SAMPLES`-th);
3. the joint filter again, the relative orientation of each block for the output (the filter
   is the same each time, so it gives the same values).

What the passes keep in memory does not grow with the recording: at most 120 fit windows'
thinned samples and the recording's first ADAPT_S seconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from armtrack.arm import ArmGeometry
from armtrack.errors import ArmtrackError, InsufficientMotionError
from armtrack.kinematics.alignment import STATISTICS_SAMPLES, MotionAlignment, align_motion
from armtrack.kinematics.axis_fit import FitWindows
from armtrack.kinematics.joint_axes import JointAxes, joint_axes_from
from armtrack.kinematics.joint_center import CenterSamples, JointCenter, center_from
from armtrack.kinematics.joint_filter import (ADAPT_S, FIELD_INTERVAL_GAPS, INITIAL_WINDOW_S, JointFilterSettings,
                                             JointFilterStream, JointModel, JointRows, RelativeOrientation,
                                             adapt_samples, field_interval, initial_relative, mean_rate)
from armtrack.pipeline.kinematics.feed import JointBlock
from armtrack.quaternion import matrix_from_quaternion, vertical_from_quaternion
from armtrack.units import DEG

#: the joint model's misfit (the joint filter's, rad) beyond which the sensors wobble on soft
#: tissue (rigid mounts leave 0.4-1 deg, straps wobbling 8 deg 4-6)
SOFT_TISSUE_SIGMA = 2.0 * DEG
#: the metadata record with the joint found
RECORD = "armtrack.joint"


@dataclass
class JointResult:
    """What the joint's steps found: the axes (None where arm.json gave them), the model (its
    axes' signs as the alignment chose them; ``filter_model``: as the filter took them, blind to
    the signs), the filter's error levels (rad), the centre and the mounts (None where not found),
    notes for the user, and (from :func:`track_joint`) the relative orientation q_S1<-S2."""

    axes: JointAxes | None
    model: JointModel
    filter_model: JointModel
    tilt_sigma: float
    joint_sigma: float
    center: JointCenter | None
    alignment: MotionAlignment | None
    notes: list[str] = field(default_factory=list)
    relative: RelativeOrientation | None = None

    def record(self) -> dict[str, str]:
        """The ``armtrack.joint`` metadata record (strings, units in the names)."""
        m = self.model
        d = {"kind": m.kind, "axis_upper_sensor": _vec(m.axis_upper), "axis_forearm_sensor": _vec(m.axis_forearm),
             "angle_between_axes_deg": f"{np.degrees(np.arccos(np.clip(m.cos_alpha, -1, 1))):.3f}",
             "joint_sigma_deg": f"{np.degrees(self.joint_sigma):.3f}",
             "tilt_sigma_deg": f"{np.degrees(self.tilt_sigma):.3f}"}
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


class _Queue:
    """Rows waiting for the joint filter's relative orientation (which lags its input by up to
    a block and its lag): each push of rows, then taken from the front as outputs come."""

    def __init__(self):
        self.parts: list[dict[str, np.ndarray]] = []

    def push(self, rows: dict[str, np.ndarray]) -> None:
        if len(next(iter(rows.values()))):
            self.parts.append(rows)

    def take(self, k: int) -> dict[str, np.ndarray] | None:
        """The first k rows waiting (None: k = 0)."""
        if not k:
            return None
        joined = {key: np.concatenate([p[key] for p in self.parts]) for key in self.parts[0]}
        first = next(iter(joined.values()))
        self.parts = [{key: v[k:] for key, v in joined.items()}] if len(first) > k else []
        return {key: v[:k] for key, v in joined.items()}


class JointTracking:
    """The joint of one recording, tracked in passes over its blocks (see the module docstring).

    geometry: the arm's (its axes where not fitted); fit: find the axes, centre and mounts from
    the motion; kind: ``auto``, ``hinge`` or ``elbow``; n: the recording's samples (the upper
    arm's orientations); average_samples: how the gyros sampled.
    """

    def __init__(self, geometry: ArmGeometry, *, fit: bool, kind: str, n: int, average_samples: bool,
                 settings: JointFilterSettings = JointFilterSettings()):
        self.geometry, self.fit, self.kind, self.n = geometry, fit, kind, n
        self.average_samples, self.settings = average_samples, settings
        self.windows = FitWindows() if fit else None
        self.start: list[JointBlock] = []  # the recording's first ADAPT_S seconds (and the sample after)
        self.start_rows: JointRows | None = None
        self.trusted_t: list[np.ndarray] = []  # the stamps of the first trusted field samples
        self.trusted = 0
        self.samples = 0
        self.t_first = self.t_last = None
        self.has_fields = False  # both segments' fields came (whether trusted or not)
        self.notes: list[str] = []

    # --- pass 1 -----------------------------------------------------------------------------

    def gather(self, b: JointBlock) -> None:
        """Pass 1, a block."""
        if len(b):
            t = b.t_s
            if self.t_first is None:
                self.t_first = float(t[0])
            self.t_last = float(t[-1])
            self.samples += len(b)
            if not self.start_rows_done():
                self.start.append(b)
            if self.windows is not None:
                self.windows.push(t, b.w1, b.w2, q1=b.q1, q2=b.q2, q1_gyro=b.q1_gyro, q2_gyro=b.q2_gyro)
            if b.field_ok is not None:
                self.has_fields = True
                ok = b.field_ok
                self.trusted += int(ok.sum())
                if sum(len(x) for x in self.trusted_t) <= FIELD_INTERVAL_GAPS:
                    self.trusted_t.append(t[ok])

    def start_rows_done(self) -> bool:
        return bool(self.start) and self.start[-1].t_s[-1] > self.start[0].t_s[0] + ADAPT_S

    def settle(self, gyro_heading: dict[str, bool]) -> None:
        """After pass 1: the axes (fitted, or arm.json's), the initial relative orientation and the
        filter's settings. gyro_heading: per segment, whether its fusion took a field's heading
        (the axes are then fitted to the heading the gyro alone gives)."""
        self.gyro_heading = gyro_heading
        if self.samples < 2:
            raise ArmtrackError("the joint filter needs at least 2 samples")
        start = _joined(self.start)
        t0 = start.t_s
        self.start_rows = _rows(start, adapt_samples(t0))
        self.axes = None
        if self.fit:
            self.axes = joint_axes_from(_fit_columns(self.windows, self.gyro_heading), self.kind)
            self.model = JointModel(self.axes.kind, self.axes.axis_upper, self.axes.axis_forearm, self.axes.cos_alpha)
            self.notes.append(self.axes.summary())
        else:
            self.model = model_from_geometry(self.geometry)
        first = np.flatnonzero(t0 - t0[0] <= INITIAL_WINDOW_S)
        self.q0 = initial_relative(t0[first], start.q1[first], start.q2[first], self.model)
        trusted = np.concatenate(self.trusted_t) if self.trusted_t else np.zeros(0)
        self.field_interval = field_interval(trusted, np.ones(len(trusted), bool))
        stream = self.filter()
        self.tilt_sigma, self.joint_sigma = stream.tilt_sigma, stream.joint_sigma
        self.notes.append(f"joint filter: error levels met, tilt {np.degrees(self.tilt_sigma):.2f} deg, joint model "
                          f"{np.degrees(self.joint_sigma):.2f} deg")
        if self.has_fields:
            weight = f", their direction taken as {np.degrees(stream.mag_sigma):.2f} deg" if self.trusted else ""
            self.notes.append(f"magnetometers: both trusted at {100 * self.trusted / self.samples:.0f} % of the samples{weight}")
        self.start = []

    def filter(self) -> JointFilterStream:
        """A joint filter for a pass over the recording (each gives the same values)."""
        return JointFilterStream(self.model, self.q0, self.settings, self.average_samples,
                                 rate_hz=mean_rate(self.samples, self.t_first, self.t_last), start=self.start_rows,
                                 field_interval=self.field_interval)

    # --- pass 2 (fit only) -----------------------------------------------------------------

    def begin_statistics(self) -> None:
        from armtrack.fusion.derivative import nominal_interval

        self.stream = self.filter()
        self.queue = _Queue()
        self.center_samples = CenterSamples(self.samples, nominal_interval(self.start_rows.t),
                                            soft_tissue=self.joint_sigma > SOFT_TISSUE_SIGMA)
        self.every = max(1, self.samples // STATISTICS_SAMPLES)
        self.picked = {"q": [], "q1": []}
        self.seen = 0

    def statistics(self, b: JointBlock | None) -> list[tuple[np.ndarray, dict[str, np.ndarray]]]:
        """Pass 2, a block (None: the end). Returns the samples the filter smoothed now: their
        relative orientation q_S1<-S2 with their rows (``t_ns``, ``q1``, ``q2``)."""
        if b is not None and len(b):
            self.queue.push({"t_ns": b.t_ns, "t": b.t_s, "q1": b.q1, "q2": b.q2, "w1": b.w1, "f1": b.f1, "w2": b.w2,
                             "f2": b.f2})
            out = self.stream.push(_rows(b))
        else:
            out = self.stream.finish()
        rows = self.queue.take(len(out[0]))
        done = []
        if rows is not None:
            q_rel = out[0]
            self.center_samples.push(rows["t"], q_rel, rows["w1"], rows["f1"], rows["w2"], rows["f2"])
            at = np.flatnonzero((self.seen + np.arange(len(q_rel))) % self.every == 0)
            self.picked["q"].append(q_rel[at])
            self.picked["q1"].append(rows["q1"][at])
            self.seen += len(q_rel)
            done.append((q_rel, rows))
        if b is None:
            self.center_samples.finish()
        return done

    def align(self) -> None:
        """After pass 2: the centre and the mounts."""
        model = self.model
        self.center = self.alignment = None
        try:
            self.center = center_from(self.center_samples,
                                      (model.axis_upper, model.axis_forearm) if model.kind == "hinge" else None)
            c = self.center
            self.notes.append(f"joint centre {np.linalg.norm(c.upper) * 100:.1f} cm from the upper-arm sensor, "
                              f"{np.linalg.norm(c.forearm) * 100:.1f} cm from the forearm sensor "
                              f"(residual {c.residual:.2f} m/s^2)")
        except InsufficientMotionError as e:
            self.notes.append(f"joint centre not found ({e})")
        q_rel, q1 = (np.concatenate(self.picked[k]) for k in ("q", "q1"))
        self.alignment = align_motion(model.kind, model.axis_upper, model.axis_forearm, q_rel, q1,
                                      self.geometry.upper_arm_length, self.center)
        self.notes.extend(self.alignment.notes)

    def result(self) -> JointResult:
        model = self.model
        alignment = getattr(self, "alignment", None)
        shown = model
        if alignment is not None and matrix_from_quaternion(alignment.upper_mount)[0] @ model.axis_upper < 0:
            # the axes as the mounts point them (positive flexion about +x of U); the filter is blind to it
            flipped = model.axis_forearm if model.kind == "elbow" else -model.axis_forearm
            shown = JointModel(model.kind, -model.axis_upper, flipped,
                               -model.cos_alpha if model.kind == "elbow" else model.cos_alpha)
        return JointResult(self.axes, shown, model, self.tilt_sigma, self.joint_sigma, getattr(self, "center", None),
                           alignment, list(self.notes))


def _joined(blocks: list[JointBlock]) -> JointBlock:
    names = [k for k in JointBlock.__dataclass_fields__ if getattr(blocks[0], k) is not None]
    return JointBlock(**{k: np.concatenate([getattr(b, k) for b in blocks]) for k in names})


def _rows(b: JointBlock, k: int | None = None) -> JointRows:
    """The joint filter's rows of a block (its first k)."""
    s = slice(0, k)
    return JointRows.of(b.t_s[s], b.w1[s], b.w2[s], vertical_from_quaternion(b.q1[s]), vertical_from_quaternion(b.q2[s]),
                        None if b.m1 is None else b.m1[s], None if b.m2 is None else b.m2[s],
                        None if b.field_ok is None else b.field_ok[s])


def _fit_columns(windows: FitWindows, gyro_heading: dict[str, bool]) -> FitWindows:
    """The fit windows with the orientations the axes are fitted to: each segment's with the
    gyro's heading where its fusion took a field's (:mod:`armtrack.kinematics.gyro_heading`)."""
    return windows.choose(q1="q1_gyro" if gyro_heading.get("upper_arm") else "q1",
                          q2="q2_gyro" if gyro_heading.get("forearm") else "q2")


def read_joint(source) -> tuple[JointBlock, dict[str, bool], bool]:
    """A fused recording's joint inputs whole, as one block, for :func:`track_joint`: (the block,
    per segment whether its fusion took a field's heading, whether its gyros average)."""
    from armtrack.pipeline.engine.source import open_whole
    from armtrack.pipeline.fuse import recorded_gyro_sampling
    from armtrack.pipeline.kinematics.feed import KinematicsFeed

    src = open_whole(source, None, required=False)
    average = recorded_gyro_sampling(src.rec) == "average"
    feed = KinematicsFeed(src, joint=True, average_samples=average, gyro_heading=True)
    blocks = [b for step in src.steps(list(feed.topics()), feed.topics())
              for b in (feed.push(step.pieces, step.known),) if b is not None]
    last = feed.finish()
    return _joined(blocks + ([last] if last is not None else [])), feed.gyro_heading(), average


def track_joint(x: JointBlock, geometry: ArmGeometry, *, fit: bool, kind: str = "auto",
                average_samples: bool = True, gyro_heading: dict[str, bool] | None = None,
                settings: JointFilterSettings = JointFilterSettings()) -> JointResult:
    """The joint of a recording in memory (one block): its relative orientation with it."""
    tracking = JointTracking(geometry, fit=fit, kind=kind, n=len(x), average_samples=average_samples,
                             settings=settings)
    tracking.gather(x)
    tracking.settle(gyro_heading or {})
    if fit:
        tracking.begin_statistics()
        tracking.statistics(x)
        tracking.statistics(None)
        tracking.align()
    stream = tracking.filter()
    parts = [stream.push(_rows(x)), stream.finish()]
    relative = RelativeOrientation(*(np.concatenate([p[i] for p in parts]) for i in range(5)), stream.tilt_sigma,
                                   stream.joint_sigma)
    result = tracking.result()
    result.relative = relative
    return result
