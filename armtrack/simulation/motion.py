"""Seeded, smooth, band-limited joint-angle motions with exact derivatives.

A motion is a sequence of pieces, each starting and ending at rest at a known pose, so the
whole sequence is twice continuously differentiable: holds, quintic (minimum-jerk-like)
transitions between poses, and oscillations (sums of sinusoids in a frequency band) faded in
and out with a quintic window. Every piece returns angles, rates and accelerations computed
analytically at the requested times; nothing is differenced.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from armtrack.arm import JOINTS
from armtrack.errors import ArmtrackError
from armtrack.units import DEG

N_JOINTS = len(JOINTS)
#: Arm hanging at the side, elbow slightly bent (rad).
REST_POSE = np.array([0.0, -80.0, 0.0, 20.0, 0.0]) * DEG


def _smoothstep(u: np.ndarray):
    """S(u) = 10u^3 - 15u^4 + 6u^5 on [0, 1] and its first two derivatives (zero at both ends)."""
    u = np.clip(u, 0.0, 1.0)
    return (
        u**3 * (10 - 15 * u + 6 * u**2),
        30 * u**2 * (1 - u) ** 2,
        60 * u * (1 - u) * (1 - 2 * u),
    )


@dataclass(frozen=True)
class Piece:
    """One piece of a motion: ``duration`` seconds, from pose ``start`` to pose ``end``."""

    duration: float
    start: np.ndarray
    end: np.ndarray
    amplitudes: np.ndarray | None = None  # (k, 5) rad: oscillation terms, or None
    frequencies: np.ndarray | None = None  # (k, 5) Hz
    phases: np.ndarray | None = None  # (k, 5) rad
    fade: float = 1.0  # s, oscillation fade in/out

    def evaluate(self, tau: np.ndarray):
        """Angles, rates and accelerations (n, 5) at local times tau in [0, duration]."""
        s, ds, dds = _smoothstep(tau / self.duration)
        delta = (self.end - self.start)[None, :]
        q = self.start[None, :] + s[:, None] * delta
        qd = (ds / self.duration)[:, None] * delta
        qdd = (dds / self.duration**2)[:, None] * delta
        if self.amplitudes is not None:
            w, dw, ddw = _window(tau, self.duration, self.fade)
            om = 2 * np.pi * self.frequencies  # (terms, joints) rad/s
            arg = om[None] * tau[:, None, None] + self.phases[None]
            sin, cos = np.sin(arg), np.cos(arg)
            a = self.amplitudes
            osc = np.einsum("ntj,tj->nj", sin, a)
            dosc = np.einsum("ntj,tj->nj", cos, a * om)
            ddosc = -np.einsum("ntj,tj->nj", sin, a * om**2)
            q = q + w[:, None] * osc
            qd = qd + dw[:, None] * osc + w[:, None] * dosc
            qdd = qdd + ddw[:, None] * osc + 2 * dw[:, None] * dosc + w[:, None] * ddosc
        return q, qd, qdd


def _window(tau, duration, fade):
    fade = min(fade, duration / 2)
    up, dup, ddup = _smoothstep(tau / fade)
    down, ddown, dddown = _smoothstep((duration - tau) / fade)
    return up * down, dup / fade * down - up * ddown / fade, (
        ddup / fade**2 * down - 2 * dup / fade * ddown / fade + up * dddown / fade**2
    )


@dataclass(frozen=True)
class Motion:
    """A sequence of pieces; evaluate at any times (s) from 0 to ``duration``."""

    pieces: tuple[Piece, ...]

    @property
    def duration(self) -> float:
        return float(sum(p.duration for p in self.pieces))

    def evaluate(self, t: np.ndarray):
        t = np.asarray(t, float)
        ends = np.cumsum([p.duration for p in self.pieces])
        which = np.minimum(np.searchsorted(ends, t, side="right"), len(self.pieces) - 1)
        starts = ends - [p.duration for p in self.pieces]
        q = np.empty((len(t), N_JOINTS))
        qd = np.empty_like(q)
        qdd = np.empty_like(q)
        for i, p in enumerate(self.pieces):
            sel = which == i
            if sel.any():
                q[sel], qd[sel], qdd[sel] = p.evaluate(np.clip(t[sel] - starts[i], 0, p.duration))
        return q, qd, qdd

    def __add__(self, other: "Motion") -> "Motion":
        return Motion(self.pieces + other.pieces)

    def holding(self, joint: int, value: float = 0.0) -> "Motion":
        """The same motion with one joint (an index of JOINTS) held at ``value``, rad, throughout
        (a hinge elbow: the pronation held at 0)."""
        pieces = []
        for p in self.pieces:
            start, end = p.start.copy(), p.end.copy()
            start[joint] = end[joint] = value
            amplitudes = None
            if p.amplitudes is not None:
                amplitudes = p.amplitudes.copy()
                amplitudes[:, joint] = 0.0
            pieces.append(replace(p, start=start, end=end, amplitudes=amplitudes))
        return Motion(tuple(pieces))


# --- building blocks ------------------------------------------------------------------------


def hold(pose, duration: float) -> Motion:
    pose = np.asarray(pose, float)
    return Motion((Piece(duration, pose, pose),))


def move(start, end, duration: float) -> Motion:
    return Motion((Piece(duration, np.asarray(start, float), np.asarray(end, float)),))


def oscillate(center, amplitudes_deg, band_hz, duration: float, rng: np.random.Generator,
              terms: int = 4, fade: float = 1.5, extra=()) -> Motion:
    """Band-limited random motion about ``center``: per joint, ``terms`` sinusoids with random
    frequencies in ``band_hz`` whose amplitudes add up to ``amplitudes_deg``. ``extra`` adds
    further (amplitudes_deg, band_hz) groups, e.g. small quick components on top of large slow
    ones."""
    amps, freqs, phases = [], [], []
    for a_deg, (lo, hi) in [(amplitudes_deg, band_hz), *extra]:
        freqs.append(rng.uniform(lo, hi, (terms, N_JOINTS)))
        share = rng.dirichlet(np.ones(terms), N_JOINTS).T  # (terms, joints), columns sum to 1
        amps.append(share * np.asarray(a_deg, float)[None, :] * DEG)
        phases.append(rng.uniform(0, 2 * np.pi, (terms, N_JOINTS)))
    c = np.asarray(center, float)
    return Motion((Piece(duration, c, c, np.concatenate(amps), np.concatenate(freqs),
                         np.concatenate(phases), fade),))


# --- the named motions --------------------------------------------------------------------


def _static(duration, rng):
    return hold(REST_POSE, duration)


def _slow(duration, rng):
    center = np.array([0, -45, 0, 45, 0]) * DEG
    return move(REST_POSE, center, 2.0) + oscillate(center, [30, 30, 25, 30, 40], (0.03, 0.2), max(duration - 4, 2), rng) + move(center, REST_POSE, 2.0)


FAST_SLOW_DEG = [25, 25, 25, 25, 35]
FAST_QUICK_DEG = [11, 11, 6, 3, 3]


def _fast(duration, rng):
    # the paper's "random arm motion": peak |a| - g well above 0.6 g at the sensors
    # Large slow swings plus small quick ones: the quick part gives the tangential (w' x r)
    # accelerations of real random motion while the rates stay within the paper's +-300 deg/s.
    center = np.array([0, -35, 0, 60, 0]) * DEG
    osc = oscillate(center, FAST_SLOW_DEG, (0.2, 0.7), max(duration - 2, 2), rng, fade=1.0,
                    extra=[(FAST_QUICK_DEG, (1.5, 2.5))])
    return move(REST_POSE, center, 1.0) + osc + move(center, REST_POSE, 1.0)


def _swing(duration, rng):
    center = REST_POSE.copy()
    piece = Piece(max(duration, 2), center, center, amplitudes=np.array([[0, 35, 0, 10, 0]]) * DEG,
                  frequencies=np.full((1, N_JOINTS), 0.8), phases=np.zeros((1, N_JOINTS)), fade=1.5)
    return Motion((piece,))


#: Static poses for the accelerometer's multi-position calibration (deg, joint order above):
#: distinct sensor attitudes on both segments, with gravity along many sensor directions.
CALIBRATION_POSES_DEG = np.array([
    [0, -80, 0, 20, 0], [0, -80, 90, 20, 90], [0, -80, -90, 20, -90], [0, 0, 0, 0, 0],
    [0, 0, 90, 0, 90], [0, 0, -90, 0, -90], [0, 0, 180, 0, 180], [60, 45, 0, 90, 0],
    [-60, 45, 45, 90, -45], [0, 80, 0, 30, 0], [0, 80, 90, 30, 90], [45, -30, -45, 120, 45],
    [-45, -30, 135, 60, -135], [90, 0, 0, 45, 0], [0, -60, 0, 140, 90], [0, 30, -135, 10, 180],
])


#: fastest joint rate of the calibration's moves between poses, rad/s
CALIBRATION_JOINT_RATE = 90.0 * DEG


def calibration(rng: np.random.Generator, hold_s: float = 3.0, move_s: float = 1.5,
                tumble_s: float = 40.0, static_s: float = 30.0, poses: int = 16) -> Motion:
    """Poses with holds (accelerometer), a slow tumble (magnetometer), a long static (gyro bias)."""
    poses = CALIBRATION_POSES_DEG[:poses] * DEG

    def slow_move(a, b):
        # a careful calibration turns no joint faster than CALIBRATION_JOINT_RATE (the quintic's
        # peak rate is 1.875 x its mean), so that the sensors' rates stay within range
        return move(a, b, max(move_s, 1.875 * float(np.abs(b - a).max()) / CALIBRATION_JOINT_RATE))

    m = hold(REST_POSE, 2.0) + slow_move(REST_POSE, poses[0])
    for a, b in zip(poses[:-1], poses[1:]):
        m = m + hold(a, hold_s) + slow_move(a, b)
    m = m + hold(poses[-1], hold_s) + slow_move(poses[-1], REST_POSE)
    center = np.array([0, 0, 0, 60, 0]) * DEG
    m = m + move(REST_POSE, center, 2.0)
    m = m + oscillate(center, [120, 80, 150, 50, 150], (0.02, 0.08), tumble_s, rng, terms=3, fade=4.0)
    return m + move(center, REST_POSE, 2.0) + hold(REST_POSE, static_s)


def _calibration(duration, rng):
    return calibration(rng)


#: the N-pose: arm hanging, elbow straight, palm facing the thigh (rad)
N_POSE = np.array([0.0, -90.0, 0.0, 0.0, 0.0]) * DEG


def alignment(rng: np.random.Generator, hold_s: float = 3.0, bend_s: float = 12.0) -> Motion:
    """For sensor-to-segment alignment: from the rest pose into an N-pose held still, then the
    elbow bent and the forearm turned (slowly, 0.2-0.5 Hz) with the upper arm still hanging, then
    the N-pose again, and back to rest."""
    bent = np.array([0.0, -90.0, 0.0, 60.0, 0.0]) * DEG
    m = move(REST_POSE, N_POSE, 1.5) + hold(N_POSE, hold_s) + move(N_POSE, bent, 1.5)
    m = m + oscillate(bent, [0, 0, 0, 45, 70], (0.2, 0.5), bend_s, rng, terms=3, fade=2.0)
    return m + move(bent, N_POSE, 1.5) + hold(N_POSE, 2.0) + move(N_POSE, REST_POSE, 1.5)


def _alignment(duration, rng):
    return alignment(rng)


def _session(duration, rng):
    # a compact calibration (12 poses held 1.5 s, a 12 s tumble, 6 s still), then activity
    cal = calibration(rng, hold_s=1.5, move_s=1.0, tumble_s=12.0, static_s=6.0, poses=12)
    rest = max(duration - cal.duration, 20.0)
    return cal + _fast(rest * 0.6, rng) + _slow(rest * 0.4, rng)


#: The joint motion's ranges, deg, in the order of JOINTS: the upper arm turned and tilted widely,
#: the elbow from nearly straight to 140 deg (its limits are 0 and 145), the forearm turned.
JOINT_RANGES_DEG = np.array([[-60.0, 90.0], [-90.0, 60.0], [-60.0, 60.0], [5.0, 140.0], [-70.0, 70.0]])
#: What a user does with the arm day to day, each a box of poses (deg, rows: JOINTS, columns:
#: low, high), inside JOINT_RANGES_DEG: the joint motion moves from one to the next.
ACTIVITIES_DEG = {
    "hang": [[-20, 20], [-90, -75], [-20, 20], [5, 25], [-20, 20]],
    "reach forward": [[-20, 40], [-30, 20], [-30, 30], [5, 40], [-70, 0]],
    "reach up": [[-10, 40], [30, 60], [-20, 40], [10, 60], [-40, 40]],
    "hand to mouth": [[0, 40], [-70, -40], [-60, -10], [125, 140], [0, 70]],
    "comb hair": [[30, 90], [0, 50], [20, 60], [110, 140], [-30, 30]],
    "reach across": [[60, 90], [-40, 10], [-60, 0], [40, 100], [-70, -20]],
    "reach aside": [[-60, -30], [-50, 0], [20, 60], [5, 60], [-30, 50]],
    "table work": [[0, 30], [-70, -50], [-40, 0], [70, 110], [-70, -30]],
}
#: The joint motion's speeds: the busiest joint of a move peaks at a rate drawn from this range,
#: deg/s, the move lasting 0.5-5 s (0.1-1 Hz as half a cycle), with a ripple of up to 10 deg
#: at 0.3-1 Hz on every joint; at the pose, with this probability, work (3-4 s of 0.3-1 Hz
#: motion of up to 25 deg per joint: stirring, turning a key, drinking); and a still pause of
#: 1-3 s once 5-12 s have passed since the last.
JOINT_PEAK_RATE_DEG_S = (100.0, 400.0)
JOINT_MOVE_S = (0.5, 5.0)
JOINT_RIPPLE_DEG = 10.0
JOINT_RIPPLE_HZ = (0.3, 1.0)
JOINT_WORK_DEG = 25.0
JOINT_WORK_S = (3.0, 4.0)
JOINT_WORK_PROBABILITY = 0.5
JOINT_PAUSE_S = (1.0, 3.0)
JOINT_PAUSE_EVERY_S = (5.0, 12.0)
#: the shortest joint motion, s: one move out and home (no move takes over 2.9 s: 150 deg at 100 deg/s)
JOINT_MIN_S = 6.0


#: s still at the joint motion's start
JOINT_START_S = 1.5


def _joint_piece(a: np.ndarray, b: np.ndarray, duration: float, ripple_deg: float,
                 rng: np.random.Generator) -> Motion:
    """From pose a to pose b (rad) in ``duration`` s, with a ripple of up to ``ripple_deg`` per
    joint that keeps every joint within JOINT_RANGES_DEG (no joint ripples by more than its room
    to the limits)."""
    lo, hi = JOINT_RANGES_DEG.T * DEG
    room = np.maximum(np.minimum(np.minimum(a, b) - lo, hi - np.maximum(a, b)), 0.0)
    terms = 2
    amplitude = np.minimum(rng.uniform(0, ripple_deg, N_JOINTS) * DEG, room)
    share = rng.dirichlet(np.ones(terms), N_JOINTS).T
    freqs = rng.uniform(*JOINT_RIPPLE_HZ, (terms, N_JOINTS))
    phases = rng.uniform(0, 2 * np.pi, (terms, N_JOINTS))
    return Motion((Piece(duration, a, b, share * amplitude, freqs, phases, fade=1.0),))


def _joint_move(a: np.ndarray, b: np.ndarray, rng: np.random.Generator) -> Motion:
    peak = rng.uniform(*JOINT_PEAK_RATE_DEG_S) * DEG
    duration = float(np.clip(1.875 * np.abs(b - a).max() / peak, *JOINT_MOVE_S))  # quintic: peak 1.875 x mean
    return _joint_piece(a, b, duration, JOINT_RIPPLE_DEG, rng)


def _joint(duration, rng):
    # what a user does to exercise the elbow and the whole chain: moves between daily-activity
    # poses (every activity once, in a random order, before any comes again), some followed by
    # work at the pose or a still pause, until the next move and the way home would not fit;
    # then home, and still
    if duration < JOINT_MIN_S:
        raise ArmtrackError(f"the joint motion needs a --duration of at least {JOINT_MIN_S:g} s")
    boxes = np.array(list(ACTIVITIES_DEG.values())) * DEG  # (activities, joints, 2)
    order: list[int] = []
    # a recording starts with the arm still (the user presses record, then moves)
    m, pose = hold(REST_POSE, JOINT_START_S), REST_POSE
    moved = False
    home = _joint_move(pose, REST_POSE, rng)
    next_pause = rng.uniform(*JOINT_PAUSE_EVERY_S)
    while True:
        if not order:
            order = list(rng.permutation(len(boxes)))
        box = boxes[order.pop()]
        target = rng.uniform(box[:, 0], box[:, 1])
        step, back = _joint_move(pose, target, rng), _joint_move(target, REST_POSE, rng)
        if moved and m.duration + step.duration + back.duration > duration:
            break
        m, pose, home, moved = m + step, target, back, True
        work = _joint_piece(pose, pose, rng.uniform(*JOINT_WORK_S), JOINT_WORK_DEG, rng)
        if rng.uniform() < JOINT_WORK_PROBABILITY and m.duration + work.duration + home.duration <= duration:
            m = m + work
        pause = hold(pose, rng.uniform(*JOINT_PAUSE_S))
        if m.duration >= next_pause and m.duration + pause.duration + home.duration <= duration:
            m = m + pause
            next_pause = m.duration + rng.uniform(*JOINT_PAUSE_EVERY_S)
    slack = duration - m.duration - home.duration
    if slack < JOINT_PAUSE_S[0]:  # stretch the way home rather than add a short hold
        return m + Motion((replace(home.pieces[0], duration=home.duration + slack),))
    return m + home + hold(REST_POSE, slack)


MOTIONS = {
    "static": _static,
    "slow": _slow,
    "fast": _fast,
    "swing": _swing,
    "calibration": _calibration,
    "alignment": _alignment,
    "session": _session,
    "joint": _joint,
}


def named_motion(names: str, duration: float, rng: np.random.Generator) -> Motion:
    """A motion by name, or several joined with '+' (e.g. ``calibration+fast``): each named
    part gets ``duration`` seconds, except calibration and alignment, whose lengths are fixed."""
    parts = [p.strip() for p in names.split("+") if p.strip()]
    unknown = [p for p in parts if p not in MOTIONS]
    if not parts or unknown:
        raise ArmtrackError(f"unknown motion {', '.join(unknown) or names!r}; motions: {', '.join(MOTIONS)}")
    if not 0 < duration < np.inf:  # NaN too
        raise ArmtrackError(f"duration must be positive and finite (seconds), got {duration:g}")
    m = MOTIONS[parts[0]](duration, rng)
    for p in parts[1:]:
        m = m + MOTIONS[p](duration, rng)
    return m
