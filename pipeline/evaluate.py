"""``armtrack evaluate``: every orientation topic against its ``/truth`` twin (BROAD metric)."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field

import numpy as np

from armtrack.fusion.arm import interpolate_rows
from armtrack.errors import ArmtrackError
from armtrack.kinematics.joint_angles import GIMBAL_LOCK_DEG
from armtrack.metrics import OrientationErrors, evaluate_orientation
from armtrack.pipeline.stage_io import read_input
from armtrack.pipeline.truth import (TruthAlignment, alignment_dict, alignment_lines, align_truth,
                                     parse_truth_options, truth_topics)


@dataclass(frozen=True)
class PositionErrors:
    rmse_m: float
    peak_m: float
    samples: int


@dataclass(frozen=True)
class JointErrors:
    rmse_deg: float
    peak_deg: float
    samples: int  # outside gimbal lock, where the angle is defined on its own


@dataclass
class Evaluation:
    rows: list[tuple[str, OrientationErrors]]
    positions: list[tuple[str, PositionErrors]] = field(default_factory=list)
    joints: list[tuple[str, JointErrors]] = field(default_factory=list)
    alignments: list[TruthAlignment] = field(default_factory=list)  # with --truth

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
        if self.joints:
            lines.append(f"{'joint angle':<38} {'RMSE deg':>8} {'peak deg':>8}")
            lines += [f"{j:<38} {e.rmse_deg:8.3f} {e.peak_deg:8.2f}" for j, e in self.joints]
        return "\n".join(lines)

    def to_json(self) -> str:
        d = {t: asdict(e) for t, e in self.rows}
        d.update({t: asdict(e) for t, e in self.positions})
        if self.joints:
            d["joints"] = {j: asdict(e) for j, e in self.joints}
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
    segment_map: ``--segment`` values (:mod:`armtrack.pipeline.segments`).
    """
    truth_map = parse_truth_options(truth)
    decoded, raw = truth_topics(truth_map)
    rec = read_input(source, lambda t: evaluated_topic(t) or t in decoded, segment_map,
                     required=bool(truth_map), raw=sorted(raw))
    alignments, references = align_truth(rec, truth_map) if truth_map else ([], {})
    ev = evaluate_recording(rec, references)
    ev.alignments = alignments
    return ev


def evaluate_recording(rec, references: dict | None = None) -> Evaluation:
    """:func:`evaluate_file` on a recording already read (all topics).

    references: per estimate topic, its own reference (TopicData), instead of the segment's
    ``/truth/<segment>/orientation``.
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
    if not rows and not positions:
        raise ArmtrackError(
            f"{rec.source} has no orientation topic with a /truth/<segment>/orientation twin; "
            f"run armtrack fuse on a file with reference data first"
        )
    return Evaluation(rows, positions, joints)


def _joint_errors(rec) -> list[tuple[str, JointErrors]]:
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
    out = []
    for i, name in enumerate(names_est):
        if name not in idx:
            continue
        err = np.abs((est["position"][:, i] - truth[:, idx[name]] + np.pi) % (2 * np.pi) - np.pi)
        ok = paired.get(name)
        if ok is not None:
            err = err[ok]
        if len(err):
            deg = np.degrees(err)
            out.append((name, JointErrors(float(np.sqrt(np.mean(deg**2))), float(deg.max()), len(deg))))
    return out
