"""``armtrack evaluate``: every orientation topic against its ``/truth`` twin (BROAD metric), and
the joint: the forearm sensor's orientation relative to the upper arm's, and the joint angles.

Relative orientation (:func:`armtrack.metrics.relative_orientation_errors`): each forearm estimate
``/forearm/orientation[/SUFFIX]`` is taken relative to the upper arm's of the same suffix, else to
``/upper_arm/orientation``, at the forearm estimate's samples, and scored against the truths'
relative orientation there: the file's ``/truth/<segment>/orientation`` (slerped), or, with
``--truth`` for both segments, the two motion-capture references on the IMU's clock and turned
onto their sensors (tau, B), related in the mocap's own world (no world rotation A enters:
:func:`armtrack.pipeline.truth.sensor_in_mocap_world`).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field

import numpy as np

from armtrack.fusion.arm import interpolate_rows
from armtrack.errors import ArmtrackError
from armtrack.kinematics.joint_angles import GIMBAL_LOCK_DEG
from armtrack.metrics import (JointAngleErrors, OrientationErrors, RelativeOrientationErrors, align_to,
                              evaluate_orientation, joint_angle_errors, relative_orientation,
                              relative_orientation_errors)
from armtrack.pipeline.engine.stage_io import read_input
from armtrack.pipeline.truth import (TruthAlignment, alignment_dict, alignment_lines, align_truth,
                                     parse_truth_options, sensor_in_mocap_world, truth_topics)

#: the joint's two segments: the relative orientation is the distal sensor's in the proximal's frame
PROXIMAL, DISTAL = "upper_arm", "forearm"


@dataclass(frozen=True)
class PositionErrors:
    rmse_m: float
    peak_m: float
    samples: int


@dataclass(frozen=True)
class RelativePair:
    """A forearm estimate taken relative to an upper-arm one: its figures, or why it has none."""

    distal: str  # the forearm estimate topic
    proximal: str | None  # the upper-arm estimate topic it is taken against
    errors: RelativeOrientationErrors | None = None
    skipped: str | None = None  # why it was not scored

    def as_dict(self) -> dict:
        d = {"proximal": self.proximal}
        d.update(asdict(self.errors) if self.errors is not None else {"skipped": self.skipped})
        return d


@dataclass
class Evaluation:
    rows: list[tuple[str, OrientationErrors]]
    positions: list[tuple[str, PositionErrors]] = field(default_factory=list)
    # samples: outside gimbal lock, where the angle is defined on its own
    joints: list[tuple[str, JointAngleErrors]] = field(default_factory=list)
    alignments: list[TruthAlignment] = field(default_factory=list)  # with --truth
    relative: list[RelativePair] = field(default_factory=list)

    def to_text(self) -> str:
        head = f"{'topic':<38} {'total':>8} {'heading':>8} {'incl.':>8} {'peak':>8}  (RMSE, deg)"
        lines = alignment_lines(self.alignments) + [head]
        for topic, e in self.rows:
            total = "-" if e.total_rmse_deg is None else f"{e.total_rmse_deg:8.3f}"
            heading = "-" if e.heading_rmse_deg is None else f"{e.heading_rmse_deg:8.3f}"
            peak = "-" if e.total_peak_deg is None else f"{e.total_peak_deg:8.2f}"
            lines.append(f"{topic:<38} {total:>8} {heading:>8} {e.inclination_rmse_deg:8.3f} {peak:>8}")
        if self.positions:
            lines.append(f"{'position':<38} {'RMSE cm':>8} {'peak cm':>8}")
            lines += [f"{t:<38} {e.rmse_m * 100:8.2f} {e.peak_m * 100:8.2f}" for t, e in self.positions]
        if self.relative:
            lines.append(f"{'relative orientation':<38} {'RMSE':>8} {'offset-free':>12} {'peak':>8} {'samples':>8}"
                         f"  (deg; forearm sensor in upper-arm sensor)")
            for p in self.relative:
                e = p.errors
                lines.append(f"{p.distal:<38} not scored: {p.skipped}" if e is None else
                             f"{p.distal:<38} {e.rmse_deg:8.3f} {e.offset_free_rmse_deg:12.3f} {e.peak_deg:8.2f} "
                             f"{e.samples:8d}  in {p.proximal}")
        if self.joints:
            lines.append(f"{'joint angle':<38} {'RMSE':>8} {'offset-free':>12} {'offset':>8} {'peak':>8}  (deg)")
            lines += [f"{j:<38} {e.rmse_deg:8.3f} {e.offset_free_rmse_deg:12.3f} {e.offset_deg:+8.3f} {e.peak_deg:8.2f}"
                      for j, e in self.joints]
        return "\n".join(lines)

    def to_json(self) -> str:
        d = {t: asdict(e) for t, e in self.rows}
        d.update({t: asdict(e) for t, e in self.positions})
        if self.joints:
            d["joints"] = {j: asdict(e) for j, e in self.joints}
        if self.relative:
            d["relative_orientation"] = {p.distal: p.as_dict() for p in self.relative}
        if self.alignments:
            d["alignment"] = {ta.estimate: alignment_dict(ta) for ta in self.alignments}
        return json.dumps(d, indent=2, default=float)


def evaluated_topic(topic: str) -> bool:
    """The topics evaluate reads: estimates, references, the arm (not the sensors: no /tf)."""
    parts = topic.strip("/").split("/")
    return (topic.startswith("/truth/") or topic.startswith("/arm/")
            or (len(parts) >= 2 and parts[1] == "orientation"))


def evaluate_file(source, truth=(), segment_map=()) -> Evaluation:
    """Every orientation topic of ``source`` against its reference.

    truth: ``--truth`` values (:mod:`armtrack.pipeline.truth`): a motion-capture reference per
    segment, aligned in time and frames first; without, the file's ``/truth/<segment>/...`` topics.
    segment_map: ``--segment`` values (:mod:`armtrack.pipeline.engine.segments`).
    """
    truth_map = parse_truth_options(truth)
    decoded, raw = truth_topics(truth_map)
    rec = read_input(source, lambda t: evaluated_topic(t) or t in decoded, segment_map,
                     required=bool(truth_map), raw=sorted(raw))
    alignments, references = align_truth(rec, truth_map) if truth_map else ([], {})
    # tau and B are the segment's, whichever estimate they were found with: take the first
    mocap = {}
    for ta in alignments:
        mocap.setdefault(ta.source.segment, ta)
    ev = evaluate_recording(rec, references, mocap)
    ev.alignments = alignments
    return ev


def evaluate_recording(rec, references: dict | None = None, mocap: dict[str, TruthAlignment] | None = None) -> Evaluation:
    """:func:`evaluate_file` on a recording already read (all topics).

    references: per estimate topic, its own reference (TopicData), instead of the segment's
    ``/truth/<segment>/orientation``.
    mocap: per segment with a motion-capture reference, one of its alignments (with the
    reference as read), for the relative orientation; without, that is not scored where a
    segment's reference is a motion-capture one.
    """
    references = references or {}
    rows = []
    for topic in sorted(rec.topics):
        parts = topic.strip("/").split("/")
        if topic.startswith("/truth/") or len(parts) < 2 or parts[1] != "orientation":
            continue
        truth = f"/truth/{parts[0]}/orientation"
        if topic not in references and truth not in rec.topics:
            continue
        est, ref = rec.topic(topic), references.get(topic) or rec.topic(truth)
        mask = None
        movement = f"/truth/{parts[0]}/movement"
        if movement in rec.topics and topic not in references:
            mv = rec.topic(movement)
            mask = np.interp(ref.t, mv.t, mv["data"].astype(float)) > 0.5
        rows.append((topic, evaluate_orientation(est.t, est["quaternion"], ref.t, ref["quaternion"], mask=mask)))
    positions = []
    for topic in ("/arm/elbow", "/arm/wrist"):
        if topic in rec.topics and f"/truth{topic}" in rec.topics:
            est, ref = rec.topic(topic), rec.topic(f"/truth{topic}")
            err = np.linalg.norm(est["point"] - interpolate_rows(est.t, ref.t, ref["point"]), axis=1)
            positions.append((topic, PositionErrors(float(np.sqrt(np.mean(err**2))), float(err.max()), len(err))))
    joints = _joint_errors(rec) if "/arm/joint_angles" in rec.topics and "/truth/arm/joint_angles" in rec.topics else []
    mocap_segments = {t.split("/")[1] for t in references}
    relative = _relative_pairs(rec, mocap_segments, mocap or {})
    if not rows and not positions and not joints and not relative:
        raise ArmtrackError(
            f"{rec.source} has no orientation topic with a /truth/<segment>/orientation twin; "
            f"run armtrack fuse on a file with reference data first"
        )
    if not (any(e.n_samples for _, e in rows) or positions or joints or any(p.errors for p in relative)):
        skipped: dict[str, list[str]] = {}  # one reason, once, for the pairs it stops
        for p in relative:
            skipped.setdefault(p.skipped, []).append(p.distal)
        reasons = [f"{', '.join(topics)} relative to the upper arm: {why}" for why, topics in skipped.items()]
        if rows:
            reasons.insert(0, f"no sample of {', '.join(t for t, _ in rows)} falls where its truth has one")
        raise ArmtrackError(f"{rec.source}: nothing to score: {'; '.join(reasons)}")
    return Evaluation(rows, positions, joints, relative=relative)


def _estimates(rec, segment: str) -> list[str]:
    """``/<segment>/orientation`` and its variants (``.../constrained``, ``.../uncompensated``, ...) in ``rec``."""
    main = f"/{segment}/orientation"
    return sorted(t for t in rec.topics if t == main or t.startswith(main + "/"))


def _relative_pairs(rec, mocap_segments: set[str], mocap: dict[str, TruthAlignment]) -> list[RelativePair]:
    """Each forearm estimate relative to its upper-arm estimate, against the truths' relative
    orientation (module docstring). Considered where the file has a forearm estimate, an
    upper-arm estimate or truth, and a truth for either segment; a pair that cannot be scored
    says why."""
    distal, proximal = _estimates(rec, DISTAL), _estimates(rec, PROXIMAL)
    segments = (PROXIMAL, DISTAL)
    file_truth = {seg: f"/truth/{seg}/orientation" in rec.topics and seg not in mocap_segments for seg in segments}
    has_truth = {seg: file_truth[seg] or seg in mocap_segments for seg in segments}
    if not distal or not (proximal or has_truth[PROXIMAL]) or not any(has_truth.values()):
        return []
    reason = _relative_truth_problem(mocap_segments, mocap, file_truth)
    out = []
    for d in distal:
        same = f"/{PROXIMAL}/orientation" + d[len(f"/{DISTAL}/orientation"):]
        p = same if same in proximal else f"/{PROXIMAL}/orientation" if f"/{PROXIMAL}/orientation" in proximal else None
        if p is None:
            out.append(RelativePair(d, None, skipped=f"no upper-arm estimate (/{PROXIMAL}/orientation) to relate it "
                                                     f"to: fuse the file with both sensors"))
        elif reason:
            out.append(RelativePair(d, p, skipped=reason))
        else:
            # no problem: both references are motion capture, or neither is
            out.append(_relative_pair(rec, d, p, mocap if PROXIMAL in mocap_segments else None))
    return out


def _relative_truth_problem(mocap_segments: set[str], mocap: dict[str, TruthAlignment], file_truth: dict) -> str | None:
    """Why the truths cannot give the relative orientation, or None."""
    given = [seg for seg in (PROXIMAL, DISTAL) if seg in mocap_segments]
    if len(given) == 1:
        other = DISTAL if given[0] == PROXIMAL else PROXIMAL
        return (f"--truth gives a reference for {given[0]} only; give --truth {other}=TOPIC as well (the relative "
                f"orientation needs both segments' references, in one world)")
    if given:
        for seg in given:
            if seg not in mocap:
                return f"the {seg} reference's alignment is not at hand"
            a = mocap[seg].alignment
            missing = [what for what, ok in (("time offset", a.offset_determined), ("body rotation", a.body_determined))
                       if not ok]
            if missing:
                return (f"the {seg} reference's {' and '.join(missing)} cannot be determined (see the warnings above), "
                        f"so its sensor's orientation is not known")
        return None
    for seg in (PROXIMAL, DISTAL):
        if not file_truth[seg]:
            return f"no /truth/{seg}/orientation; name a reference with --truth {seg}=TOPIC"
    return None


def _relative_pair(rec, distal: str, proximal: str, mocap: dict[str, TruthAlignment] | None) -> RelativePair:
    """The relative orientation of ``distal`` in ``proximal`` scored at ``distal``'s samples."""
    est, prox = rec.topic(distal), rec.topic(proximal)
    q_prox, q_dist = align_to(prox.t, prox["quaternion"], est.t, est["quaternion"])
    if mocap is not None:
        q_true = relative_orientation(*(sensor_in_mocap_world(mocap[seg], est.t) for seg in (PROXIMAL, DISTAL)))
        mask = None
    else:
        truths = [rec.topic(f"/truth/{seg}/orientation") for seg in (PROXIMAL, DISTAL)]
        q_true = relative_orientation(*(align_to(tr.t, tr["quaternion"], est.t, q_dist)[0] for tr in truths))
        mask = np.ones(len(est.t), bool)
        for seg in (PROXIMAL, DISTAL):
            if f"/truth/{seg}/movement" in rec.topics:
                mv = rec.topic(f"/truth/{seg}/movement")
                mask &= np.interp(est.t, mv.t, mv["data"].astype(float)) > 0.5
    errors = relative_orientation_errors(relative_orientation(q_prox, q_dist), q_true, mask)
    if errors.samples:
        return RelativePair(distal, proximal, errors)
    return RelativePair(distal, proximal, skipped=_no_overlap(rec, distal, proximal, mocap))


def _no_overlap(rec, distal: str, proximal: str, mocap) -> str:
    """Why no sample counted: the spans (s) of the estimates and truths, which do not meet."""
    def span(t):
        return f"{t[0] / 1e9:.3f} to {t[-1] / 1e9:.3f} s" if len(t) else "empty"

    spans = [f"{topic} {span(rec.topic(topic).t)}" for topic in (proximal, distal)]
    for seg in (PROXIMAL, DISTAL):
        t = mocap[seg].t_ref_ns - int(round(mocap[seg].alignment.offset_s * 1e9)) if mocap else \
            rec.topic(f"/truth/{seg}/orientation").t
        spans.append(f"{seg} truth {span(t)}" + (" (on the IMU's clock)" if mocap else ""))
    return "the estimates and the truths have no sample in common in time (" + "; ".join(spans) + ")"


def _joint_errors(rec) -> list[tuple[str, JointAngleErrors]]:
    """Per joint, the wrapped angle error against the truth; the pairs that gimbal lock joins
    (chain: horizontal and rotation; ISB: plane of elevation and axial rotation) are scored only
    where the truth is outside the lock."""
    est, ref = rec.topic("/arm/joint_angles"), rec.topic("/truth/arm/joint_angles")
    names_est, names_ref = list(est.strings["name"]), list(ref.strings["name"])
    idx = {n: i for i, n in enumerate(names_ref)}
    truth = interpolate_rows(est.t, ref.t, np.unwrap(ref["position"], axis=0))
    lock = np.sin(np.radians(GIMBAL_LOCK_DEG))
    chain_ok = np.cos(truth[:, idx["shoulder_elevation"]]) >= lock if "shoulder_elevation" in idx else None
    isb_ok = np.sin(truth[:, idx["shoulder_isb_elevation"]]) >= lock if "shoulder_isb_elevation" in idx else None
    paired = {"shoulder_horizontal": chain_ok, "shoulder_rotation": chain_ok,
              "shoulder_isb_plane_of_elevation": isb_ok, "shoulder_isb_axial_rotation": isb_ok}
    inside = (est.t >= ref.t[0]) & (est.t <= ref.t[-1])
    out = []
    for i, name in enumerate(names_est):
        if name not in idx:
            continue
        ok = paired.get(name)
        e = joint_angle_errors(est["position"][:, i], truth[:, idx[name]], inside if ok is None else inside & ok)
        if e.samples:
            out.append((name, e))
    return out
