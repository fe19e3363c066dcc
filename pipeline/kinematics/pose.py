"""``kinematics --align npose|tpose``: the mounts from a still calibration pose and the elbow's
motion (:func:`armtrack.kinematics.alignment.align`).

The pose may lie anywhere in the recording, and the elbow's axes are fitted to all of its
motion, so this alignment gathers the recording's orientations, rates and IMU samples whole
before it writes: about 220 bytes a sample (160 MB an hour at 200 Hz). The motion alignment
(``--align motion``) streams.
"""

from __future__ import annotations

import numpy as np

from armtrack.calibration.static_intervals import static_intervals
from armtrack.errors import ArmtrackError
from armtrack.kinematics.alignment import Alignment, align, elbow_axes, pose_segments
from armtrack.pipeline.kinematics.feed import SEGMENTS, topic_of
from armtrack.quaternion import matrix_from_quaternion

#: the shortest still stretch taken as the calibration pose, s
MIN_POSE_S = 1.0
#: how far the sensors' up directions may be from the pose's to take a still stretch for it, deg,
#: and how far the sensors' relative orientation from the pose's elbow (two mounts' worth)
POSE_MATCH_DEG = 25.0
ELBOW_MATCH_DEG = 35.0


def align_to_pose(src, blocks, pose: str, pose_at: float | None, fit_axes: bool,
                  heading: float | None) -> tuple[Alignment, str, list[str]]:
    """The alignment to ``pose`` from the source ``src`` and its kinematics blocks ``blocks``
    (a :class:`~armtrack.pipeline.kinematics.feed.KinematicsFeed`'s, with the joint's rates
    where ``fit_axes``): (the alignment, the method's words, notes)."""
    got = list(blocks)
    t_ns = np.concatenate([b.t_ns for b in got])
    q1, q2 = (np.concatenate([getattr(b, k) for b in got]) for k in ("q1", "q2"))
    window = pose_window(_imus(src), t_ns, q1, q2, pose, pose_at)
    notes = []
    axes = None
    if fit_axes:
        w1, w2 = (np.concatenate([getattr(b, k) for b in got]) for k in ("w1", "w2"))
        axes = elbow_axes(q1, w1, q2, w2)
        notes.append(f"elbow axes: {axes.samples} moving samples, residual {axes.rms_residual:.3f} rad/s, "
                     f"angle between the axes {axes.angle_deg:.1f} deg")
    result = align(q1[window], q2[window], pose, axes=axes, heading=heading)
    t_pose = (t_ns[window] - t_ns[0]) / 1e9
    return result, f"{result.method}, pose {t_pose[0]:.2f}-{t_pose[-1]:.2f} s", notes


def _imus(src) -> dict:
    """Each segment's IMU samples as recorded (stamps, rates, specific forces), whole."""
    names = {}
    for seg in SEGMENTS:
        name, _ = topic_of(src, seg, "imu")
        if name is None:
            raise ArmtrackError(f"finding the still pose needs /{seg}/imu, which the file lacks")
        names[seg] = name
    parts: dict[str, list] = {seg: [] for seg in SEGMENTS}
    fields = {name: {"angular_velocity", "linear_acceleration"} for name in names.values()}
    for step in src.steps(list(names.values()), fields):
        for seg, name in names.items():
            p = step.pieces.get(name)
            if p is not None and len(p):
                parts[seg].append((p.t, p["angular_velocity"], p["linear_acceleration"]))
    return {seg: tuple(np.concatenate(c) for c in zip(*parts[seg])) for seg in SEGMENTS}


def pose_window(imus: dict, t_ns: np.ndarray, q1: np.ndarray, q2: np.ndarray, pose: str,
                pose_at: float | None) -> np.ndarray:
    """(n,) bool: the calibration pose's samples: both modules still for MIN_POSE_S, and either
    starting at ``pose_at`` s or the first such stretch that looks like the pose, taking the
    sensors as roughly along their segments: their up directions within POSE_MATCH_DEG of the
    pose's, and their relative orientation within ELBOW_MATCH_DEG of the pose's elbow.

    imus: per segment its IMU's (stamps ns, rates, specific forces), as recorded."""
    still = np.ones(len(t_ns), bool)
    for seg in SEGMENTS:
        t_imu, gyro, acc = imus[seg]
        iv = static_intervals(t_imu / 1e9, gyro, acc)
        still &= np.interp(t_ns, t_imu, iv.mask(len(t_imu)).astype(float)) > 0.5
    t = (t_ns - t_ns[0]) / 1e9
    edges = np.diff(np.r_[0, still.astype(np.int8), 0])
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    long_enough = [(a, b) for a, b in zip(starts, stops) if t[b - 1] - t[a] >= MIN_POSE_S]
    ru_pose, rf_pose = pose_segments(pose)
    expected = [ru_pose.T @ [0.0, 0.0, 1.0], rf_pose.T @ [0.0, 0.0, 1.0]]
    rel_pose = ru_pose.T @ rf_pose
    seen = []
    for a, b in long_enough:
        if pose_at is not None:
            if t[a] - 0.5 <= pose_at <= t[b - 1]:
                window = np.zeros(len(t), bool)
                window[max(a, int(np.searchsorted(t, pose_at))):b] = True
                return window
            continue
        r1, r2 = matrix_from_quaternion(q1[a:b]), matrix_from_quaternion(q2[a:b])
        ups = [(r.transpose(0, 2, 1) @ [0.0, 0.0, 1.0]).mean(axis=0) for r in (r1, r2)]
        off = max(np.degrees(np.arccos(np.clip(u @ e / np.linalg.norm(u), -1, 1))) for u, e in zip(ups, expected))
        # the elbow too: a turn about the vertical (shoulder rotation, pronation) keeps the up directions
        rel = (r1.transpose(0, 2, 1) @ r2).mean(axis=0) @ rel_pose.T
        elbow_off = np.degrees(np.arccos(np.clip((np.trace(rel) - 1) / 2, -1, 1)))
        seen.append(f"{t[a]:.1f} s ({off:.0f} / {elbow_off:.0f} deg)")
        if off <= POSE_MATCH_DEG and elbow_off <= ELBOW_MATCH_DEG:
            window = np.zeros(len(t), bool)
            window[a:b] = True
            return window
    if pose_at is not None:
        raise ArmtrackError(f"no still pose at {pose_at:g} s: the alignment needs both sensors still for at least "
                            f"{MIN_POSE_S:g} s there")
    raise ArmtrackError(
        f"no still stretch looks like the {pose} (both sensors still for {MIN_POSE_S:g} s, tilted within "
        f"{POSE_MATCH_DEG:g} deg of it and the elbow within {ELBOW_MATCH_DEG:g} deg; still stretches, tilt / elbow: "
        f"{', '.join(seen) or 'none'}): give the pose's start with --pose-at, or record one"
    )
