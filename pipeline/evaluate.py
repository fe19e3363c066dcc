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

import copy
import json
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from armtrack.error_sums import JointSums, OrientationSums, RelativeSums, Squares
from armtrack.errors import ArmtrackError
from armtrack.kinematics.joint_angles import GIMBAL_LOCK_DEG
from armtrack.metrics import (JointAngleErrors, OrientationErrors, RelativeOrientationErrors, relative_orientation,
                              unit_quaternions)
from armtrack.pipeline.engine.source import WholeSource, run_streamed
from armtrack.pipeline.engine.spill import beside
from armtrack.pipeline.engine.joined import Follow, Joined, JoinedBlock, run_pass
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

    Streamed (:mod:`armtrack.pipeline.engine.source`): one pass over an indexed file's blocks,
    in memory that does not grow with the recording (running sums; the joint's errors kept on
    disk for its offset-free figures). With ``truth`` the recording is read whole: the
    alignment of a motion-capture reference takes every sample.
    """
    truth_map = parse_truth_options(truth)
    if not truth_map:
        return run_streamed(lambda src: Scoring(src).evaluation(), source, evaluated_topic, segment_map,
                            required=False, hashed=False)
    decoded, raw = truth_topics(truth_map)
    rec = read_input(source, lambda t: evaluated_topic(t) or t in decoded, segment_map, required=True,
                     raw=sorted(raw))
    alignments, references = align_truth(rec, truth_map)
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
    return Scoring(whole_with_references(rec, references), set(references or {}), mocap).evaluation()


def whole_with_references(rec, references: dict | None) -> WholeSource:
    """``rec`` as a one-step source, each estimate's own reference in it as ``/truth<estimate>``."""
    whole = copy.copy(rec)
    whole.topics = {**rec.topics, **{f"/truth{t}": d for t, d in (references or {}).items()}}
    return WholeSource(whole)


class Scoring:
    """Evaluate's figures of a source (:mod:`armtrack.pipeline.engine.source`), streamed.

    referenced: the estimate topics that have their own reference (``/truth<estimate>``, a
    motion-capture one) rather than their segment's ``/truth/<segment>/orientation``; mocap: as
    :func:`evaluate_recording` takes it. offset_free: the offset-free figures of the joint
    (the errors kept on disk for them, :mod:`armtrack.pipeline.engine.spill`); without (the
    report's summary, which shows none), the joint angles' offsets and offset-free figures are NaN
    and the relative orientation is not scored. scored: which estimate topics get a row (every one where
    None; the report shows only some, and each row is a topic read and aligned).
    """

    def __init__(self, src, referenced: set[str] = frozenset(), mocap: dict | None = None, offset_free: bool = True,
                 scored: Callable[[str], bool] | None = None):
        self.src = src
        self.names = {t for t in src.names() if evaluated_topic(t)}
        self.referenced = set(referenced)
        self.mocap = mocap or {}
        self.offset_free = offset_free
        self.rows = {}  # estimate -> (reference topic, movement topic or None)
        for topic in sorted(self.names):
            parts = topic.strip("/").split("/")
            if topic.startswith("/truth/") or len(parts) < 2 or parts[1] != "orientation":
                continue
            if scored is not None and not scored(topic):
                continue
            ref = f"/truth{topic}" if topic in self.referenced else f"/truth/{parts[0]}/orientation"
            if ref not in self.names:
                continue
            movement = f"/truth/{parts[0]}/movement"
            self.rows[topic] = (ref, movement if movement in self.names and topic not in self.referenced else None)
        self.relative_mocap = False
        self.positions = [t for t in ("/arm/elbow", "/arm/wrist") if t in self.names and f"/truth{t}" in self.names]
        self.joints = "/arm/joint_angles" in self.names and "/truth/arm/joint_angles" in self.names
        self.pairs = self._pairs() if offset_free else []
        self.sums: dict = {}
        self.store = None  # the errors kept for the offset-free figures (a DiskStore), and their keys
        self.kept_keys: list = []

    # what is scored
    def _pairs(self) -> list[RelativePair]:
        """Each forearm estimate relative to its upper-arm estimate, against the truths' relative
        orientation (module docstring). Considered where the file has a forearm estimate, an
        upper-arm estimate or truth, and a truth for either segment; a pair that cannot be scored
        says why (its errors are filled in by the passes)."""
        mocap_segments = {t.split("/")[1] for t in self.referenced}
        self.relative_mocap = PROXIMAL in mocap_segments
        distal, proximal = self._estimates(DISTAL), self._estimates(PROXIMAL)
        segments = (PROXIMAL, DISTAL)
        file_truth = {seg: f"/truth/{seg}/orientation" in self.names and seg not in mocap_segments for seg in segments}
        has_truth = {seg: file_truth[seg] or seg in mocap_segments for seg in segments}
        if not distal or not (proximal or has_truth[PROXIMAL]) or not any(has_truth.values()):
            return []
        reason = _relative_truth_problem(mocap_segments, self.mocap, file_truth)
        out = []
        for d in distal:
            same = f"/{PROXIMAL}/orientation" + d[len(f"/{DISTAL}/orientation"):]
            p = same if same in proximal else f"/{PROXIMAL}/orientation" if f"/{PROXIMAL}/orientation" in proximal else None
            if p is None:
                out.append(RelativePair(d, None, skipped=f"no upper-arm estimate (/{PROXIMAL}/orientation) to relate "
                                                         f"it to: fuse the file with both sensors"))
            else:
                out.append(RelativePair(d, p, skipped=reason))  # no reason: scored by the passes
        return out

    def _estimates(self, segment: str) -> list[str]:
        """``/<segment>/orientation`` and its variants (``.../constrained``, ``.../uncompensated``, ...)."""
        main = f"/{segment}/orientation"
        return sorted(t for t in self.names if t == main or t.startswith(main + "/"))

    # the passes
    def joins(self) -> list:
        """(Joined, consume) pairs of the pass over the recording."""
        out = []
        for topic, (ref, movement) in self.rows.items():
            follows = {"est": Follow(topic, "quaternion", "slerp")}
            if movement:
                follows["movement"] = Follow(movement, "data")
            sums = self.sums.setdefault(topic, OrientationSums())
            out.append((Joined(ref, ("quaternion",), follows), self._row(sums)))
        for topic in self.positions:
            sums = self.sums.setdefault(topic, Squares())
            out.append((Joined(topic, ("point",), {"truth": Follow(f"/truth{topic}", "point")}), self._position(sums)))
        if self.joints:
            joined = Joined("/arm/joint_angles", ("position",),
                            {"truth": Follow("/truth/arm/joint_angles", "position", unwrap=True)})
            out.append((joined, self._joint(joined)))
        for pair in self.pairs:
            if pair.skipped is None:
                follows = {"prox": Follow(pair.proximal, "quaternion", "slerp")}
                if not self.relative_mocap:
                    for seg in (PROXIMAL, DISTAL):
                        follows[seg] = Follow(f"/truth/{seg}/orientation", "quaternion", "slerp")
                        if f"/truth/{seg}/movement" in self.names:
                            follows[f"movement {seg}"] = Follow(f"/truth/{seg}/movement", "data")
                joined = Joined(pair.distal, ("quaternion",), follows)
                key = ("relative", pair.distal)
                out.append((joined, self._relative(self.sums.setdefault(key, RelativeSums()), key)))
        return out

    def _keep(self, key, errors: np.ndarray) -> None:
        """A block's errors, for the offset-free figures once the mean errors are known."""
        if self.offset_free:
            if self.store is None:
                self.store = beside("-", what="evaluate's error files")
            self.store.append("errors", {"errors": np.ascontiguousarray(errors, float)})
            self.kept_keys.append(key)

    def _row(self, sums: OrientationSums):
        def consume(b: JoinedBlock):
            mask = b.values["movement"] > 0.5 if "movement" in b.values else None
            sums.add(b.values["est"], unit_quaternions(b.clock["quaternion"]), mask)
        return consume

    @staticmethod
    def _position(sums: Squares):
        def consume(b: JoinedBlock):
            err = np.linalg.norm(b.clock["point"] - b.values["truth"], axis=1)
            sums.add(err)
        return consume

    def _joint(self, joined: Joined):
        def consume(b: JoinedBlock):
            truth_strings = joined.followers["truth"].strings
            idx = {n: i for i, n in enumerate(truth_strings["name"])} if truth_strings else {}
            names = [(i, n) for i, n in enumerate(joined.strings["name"]) if n in idx]
            if not names:
                return
            truth = b.values["truth"]
            lock = np.sin(np.radians(GIMBAL_LOCK_DEG))
            chain_ok = np.cos(truth[:, idx["shoulder_elevation"]]) >= lock if "shoulder_elevation" in idx else None
            isb_ok = np.sin(truth[:, idx["shoulder_isb_elevation"]]) >= lock if "shoulder_isb_elevation" in idx else None
            paired = {"shoulder_horizontal": chain_ok, "shoulder_rotation": chain_ok,
                      "shoulder_isb_plane_of_elevation": isb_ok, "shoulder_isb_axial_rotation": isb_ok}
            inside = b.inside["truth"]
            mask = np.column_stack([inside if paired.get(n) is None else inside & paired[n] for _, n in names])
            sums = self.sums.setdefault("joints", (JointSums(len(names), offset=self.offset_free),
                                                   [n for _, n in names]))[0]
            est = b.clock["position"][:, [i for i, _ in names]]
            self._keep("joints", sums.add(est, truth[:, [idx[n] for _, n in names]], mask))
        return consume

    def _relative(self, sums: RelativeSums, key):
        def consume(b: JoinedBlock):
            q_dist = unit_quaternions(b.clock["quaternion"])
            if self.relative_mocap:
                q_true = relative_orientation(*(sensor_in_mocap_world(self.mocap[seg], b.t) for seg in (PROXIMAL, DISTAL)))
                mask = None
            else:
                q_true = relative_orientation(b.values[PROXIMAL], b.values[DISTAL])
                mask = np.ones(len(b), bool)
                for seg in (PROXIMAL, DISTAL):
                    if f"movement {seg}" in b.values:
                        mask &= b.values[f"movement {seg}"] > 0.5
            self._keep(key, sums.add(relative_orientation(b.values["prox"], q_dist), q_true, mask))
        return consume

    def evaluation(self) -> Evaluation:
        """The pass, and the figures."""
        first = self.joins()
        run_pass(self.src, first)
        return self.conclude(first)

    def conclude(self, first: list) -> Evaluation:
        """The figures, once the pass has fed ``first`` (:meth:`joins`): the mean errors, then the
        offset-free figures from the errors kept."""
        try:
            for sums in self.sums.values():
                if isinstance(sums, tuple):  # the joint angles', with their names
                    sums = sums[0]
                if isinstance(sums, (JointSums, RelativeSums)):
                    sums.settle()
            blocks = self.store.blocks("errors") if self.store is not None else ()
            for key, block in zip(self.kept_keys, blocks):
                sums = self.sums[key]
                (sums[0] if isinstance(sums, tuple) else sums).residual(block["errors"])
        finally:
            if self.store is not None:
                self.store.close()
        return self._result(first)

    def _result(self, joins: list) -> Evaluation:
        source = self.src.rec.source
        rows = [(t, self.sums[t].result()) for t in self.rows]
        positions = [(t, PositionErrors(s.rmse(), s.max(), s.n)) for t in self.positions for s in (self.sums[t],)]
        joints = []
        if "joints" in self.sums:
            sums, names = self.sums["joints"]
            joints = [(name, sums.result(j)) for j, name in enumerate(names) if sums.n[j]]
        spans = {}
        for joined, _ in joins:
            spans[joined.clock] = joined.span()
            for fl in joined.followers.values():
                spans[fl.follow.topic] = fl.span()
        relative = []
        for p in self.pairs:
            if p.skipped is None:
                e = self.sums["relative", p.distal].result()
                p = replace(p, errors=e) if e.samples else replace(p, skipped=self._no_overlap(p, spans))
            relative.append(p)
        if not rows and not positions and not joints and not relative:
            raise ArmtrackError(
                f"{source} has no orientation topic with a /truth/<segment>/orientation twin; "
                f"run armtrack fuse on a file with reference data first"
            )
        if not (any(e.n_samples for _, e in rows) or positions or joints or any(p.errors for p in relative)):
            skipped: dict[str, list[str]] = {}  # one reason, once, for the pairs it stops
            for p in relative:
                skipped.setdefault(p.skipped, []).append(p.distal)
            reasons = [f"{', '.join(topics)} relative to the upper arm: {why}" for why, topics in skipped.items()]
            if rows:
                reasons.insert(0, f"no sample of {', '.join(t for t, _ in rows)} falls where its truth has one")
            raise ArmtrackError(f"{source}: nothing to score: {'; '.join(reasons)}")
        return Evaluation(rows, positions, joints, relative=relative)

    def _no_overlap(self, pair: RelativePair, spans: dict) -> str:
        """Why no sample counted: the spans (s) of the estimates and truths, which do not meet."""
        def span(first_last):
            first, last = first_last
            return f"{first / 1e9:.3f} to {last / 1e9:.3f} s" if first is not None else "empty"

        parts = [f"{topic} {span(spans.get(topic, (None, None)))}" for topic in (pair.proximal, pair.distal)]
        for seg in (PROXIMAL, DISTAL):
            if self.relative_mocap:
                m = self.mocap[seg]
                t = m.t_ref_ns - int(round(m.alignment.offset_s * 1e9))
                parts.append(f"{seg} truth {span((t[0], t[-1]) if len(t) else (None, None))} (on the IMU's clock)")
            else:
                parts.append(f"{seg} truth {span(spans.get(f'/truth/{seg}/orientation', (None, None)))}")
        return "the estimates and the truths have no sample in common in time (" + "; ".join(parts) + ")"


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
