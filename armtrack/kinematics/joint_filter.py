"""The joint filter: two sensors' relative orientation across a joint, without a magnetometer.

Two 6-axis orientation filters know each sensor's tilt but not their relative heading, which
drifts; a joint knows it: a hinge keeps its axis in both sensors, an elbow keeps the angle
between its flexion axis (fixed in the upper arm) and its pronation axis (fixed in the
forearm). :func:`relative_orientation` estimates q_S1<-S2 from both gyros (the prediction),
both fused tilts, the joint's axes (:mod:`.joint_axes`) and, where the caller trusts both
fields, the magnetometers; an error-state Kalman filter forwards, then a fixed-lag
Rauch-Tung-Striebel pass backwards (:mod:`.joint_kernel`). The joint filter does not assume
the mounts are rigid, nor how good each filter's tilt is: both error levels are measured in
the recording (the forward pass's residuals) and the filter runs again with them, so a
wobbling sensor (soft tissue, straps) is followed by its gyro and pulled towards the model
only as far as the model holds, and a lever-arm compensated tilt is trusted more than a
plain one. A trusted field's error level is measured there too, against the joint without
it: the field pulls as hard as it agrees with what the joint and the tilts say.

This is the magnetometer-free relative heading of Laidig et al. (2017, hinge; 2019, elbow)
as one filter: where their methods estimate a heading offset over windows, this one
estimates the whole relative orientation, so that the joint also corrects each filter's
tilt errors about the axes it constrains.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armtrack.errors import ArmtrackError
from armtrack.kinematics.joint_heading import heading_offsets
from armtrack.kinematics.joint_kernel import ELBOW, FLAG_MAG, HINGE, JointCoefficients, joint_forward, smooth_range
from armtrack.quaternion import matrix_from_quaternion, quaternion_conjugate, quaternion_multiply
from armtrack.units import DEG

KINDS = {"hinge": HINGE, "elbow": ELBOW}
#: s of the recording's start whose joint sets the initial relative heading
INITIAL_WINDOW_S = 30.0
#: s of the recording's start over which the error levels are measured (settings.adapt)
ADAPT_S = 600.0


@dataclass(frozen=True)
class JointFilterSettings:
    """Tuning of the joint filter. Units SI; every figure per axis.

    gyro_noise_density: rad/s/sqrt(Hz), each gyro's white rate noise.
    gyro_scale_sigma: fraction, 1-sigma gyro scale-factor error (fast turns trust the gyros less).
    tilt_sigma: rad, the fused tilt's error (each of the two filters'; a 6-axis filter's
        inclination is good to 1-2 deg in motion, a lever-arm compensated one to a few tenths) ...
    tilt_tau_s: s, ... and its correlation time (its errors come from accelerations that last
        about a movement).
    joint_sigma: rad, how far the sensors leave the joint model (a wobbling mount, a joint that
        is not quite ideal, the axes' own error) ...
    joint_tau_s: s, ... and its correlation time.
    adapt: the two error levels above are first guesses: a forward pass's residuals (the
        angle between the tilts the gyros predict and the two filters give, and the joint
        model's misfit) over the recording's first ADAPT_S seconds measure them in the
        recording itself, and the filter runs with those (each kept within [sigma_min, sigma_max]).
    sigma_min, sigma_max: rad, the bounds of an adapted error level.
    mag_sigma: rad, the error of a trusted field's direction (a first guess too: with ``adapt``,
        the fields' residuals against the filter without them, each averaged over windows of
        mag_window_s s, less the share of the per-sample noise, measure it; kept within
        [mag_sigma_min, sigma_max]); mag_tau_s: s, its correlation time;
    mag_window_s: s, those windows (the white noise of the magnetometers averages out in them,
        what stays over a window is what pulls the heading);
    mag_sigma_min: rad, the least error an adapted field's direction is given (the hard- and
        soft-iron residuals of a calibrated magnetometer: a few tenths of a degree over seconds,
        more than a short recording can tell apart from the joint's own error);
    mag_gate: rad, the two fields' directions seen through the predicted relative orientation
        must agree within this, or the sample is left out (a disturbance near one sensor turns
        its field while its norm and dip may pass every other check).
    lag_s: s, how far past a sample the smoother looks (the window); block_s: s, the blocks
        the smoothing runs over (a sample uses data up to lag_s past its block's end).
    init_heading_sigma: rad, 1-sigma of the initial relative heading (from the first window's
        estimate, :func:`initial_relative`), init_tilt_sigma: rad, of the initial relative tilt.
    """

    gyro_noise_density: float = 0.035 * DEG
    gyro_scale_sigma: float = 0.02
    tilt_sigma: float = 1.0 * DEG
    tilt_tau_s: float = 0.5
    joint_sigma: float = 1.0 * DEG
    joint_tau_s: float = 0.1
    adapt: bool = True
    sigma_min: float = 0.1 * DEG
    sigma_max: float = 10.0 * DEG
    mag_sigma: float = 5.0 * DEG
    mag_tau_s: float = 2.0
    mag_gate: float = 8.0 * DEG
    mag_window_s: float = 0.5
    mag_sigma_min: float = 0.5 * DEG
    lag_s: float = 5.0
    block_s: float = 10.0
    init_heading_sigma: float = 20.0 * DEG
    init_tilt_sigma: float = 5.0 * DEG


@dataclass(frozen=True)
class JointModel:
    """kind: ``hinge`` or ``elbow``; axis_upper: j1 (3,) in the proximal sensor's frame (the
    flexion axis); axis_forearm: j2 (3,) in the distal sensor's frame (hinge: the same flexion
    axis; elbow: the pronation axis); cos_alpha: elbow, the cosine of the angle between the two
    axes."""

    kind: str
    axis_upper: np.ndarray
    axis_forearm: np.ndarray
    cos_alpha: float = 0.0


@dataclass(frozen=True)
class RelativeOrientation:
    """q (n, 4): q_S1<-S2 smoothed; q_forward (n, 4): the forward pass alone (what a live view
    shows); residual (n,) rad: the joint model's misfit; tilt_residual (n,) rad: the two
    filters' tilts against the gyros' prediction; flags (n,) uint8 (joint_kernel.FLAG_*);
    tilt_sigma, joint_sigma: rad, the error levels the last pass used."""

    q: np.ndarray
    q_forward: np.ndarray
    residual: np.ndarray
    tilt_residual: np.ndarray
    flags: np.ndarray
    tilt_sigma: float
    joint_sigma: float


def coefficients(settings: JointFilterSettings, model: JointModel, average_samples: bool, tilt_sigma: float,
                 joint_sigma: float, mag_sigma: float) -> JointCoefficients:
    """The kernel's coefficients: each correlated error (sigma, tau) as the white-noise density
    2 tau sigma^2 that acts on the estimate alike (mag_sigma 0: the fields measured, not taken)."""
    s = settings
    return JointCoefficients(
        gyro_var=s.gyro_noise_density**2, scale_var=s.gyro_scale_sigma**2,
        tilt_var=2.0 * s.tilt_tau_s * tilt_sigma**2, joint_var=2.0 * s.joint_tau_s * joint_sigma**2,
        mag_var=2.0 * s.mag_tau_s * mag_sigma**2, cos_mag_gate=float(np.cos(s.mag_gate)),
        kind=KINDS[model.kind], cos_alpha=float(model.cos_alpha),
        average_samples=average_samples)


def _contiguous(a, shape_tail) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=float)
    if a.shape[1:] != shape_tail:
        raise ArmtrackError(f"joint filter: expected (n, {', '.join(map(str, shape_tail))}) arrays, got {a.shape}")
    return a


def initial_relative(t_s: np.ndarray, q1: np.ndarray, q2: np.ndarray, model: JointModel,
                     window_s: float = INITIAL_WINDOW_S) -> np.ndarray:
    """q_S1<-S2 at t_s[0] (4,): each filter's orientation there, the forearm's turned about the
    vertical by the heading offset that fits the joint over the first ``window_s`` seconds
    (:func:`armtrack.kinematics.joint_heading.heading_offsets`; for a hinge, the offset of the
    first window whose axis was far enough from vertical to tell)."""
    first = np.flatnonzero(t_s - t_s[0] <= window_s)
    r1, r2 = matrix_from_quaternion(q1[first]), matrix_from_quaternion(q2[first])
    u, v = r1 @ model.axis_upper, r2 @ model.axis_forearm
    _, delta = heading_offsets(t_s[first], u, v, model.kind, model.cos_alpha)
    if model.kind == "hinge":
        window = np.unique(((t_s[first] - t_s[0]) // 1.0).astype(np.int64), return_inverse=True)[1]
        horizontal = np.bincount(window, np.hypot(u[:, 0], u[:, 1]) * np.hypot(v[:, 0], v[:, 1])) / np.bincount(window)
        informative = np.flatnonzero(horizontal >= 0.25)
        d = float(delta[informative[0]] if len(informative) else delta[0])
    else:
        d = float(delta[0])
    turn = np.array([np.cos(d / 2), 0.0, 0.0, np.sin(d / 2)])
    return quaternion_multiply(quaternion_conjugate(q1[0]), quaternion_multiply(turn, q2[0]))


def initial_covariance(settings: JointFilterSettings, up2: np.ndarray) -> np.ndarray:
    """P0 (3, 3): the tilt's variance about every axis, the heading's about the vertical (up2 in S2)."""
    u = np.asarray(up2, float) / np.linalg.norm(up2)
    return settings.init_tilt_sigma**2 * np.eye(3) + (settings.init_heading_sigma**2 - settings.init_tilt_sigma**2) * np.outer(u, u)


#: a trusted field sample stands for at most the median interval between the first this many of
#: them (a statistic of the recording's start, the same however it is cut into blocks)
FIELD_INTERVAL_GAPS = 100_000


def relative_orientation(t_s: np.ndarray, w1: np.ndarray, w2: np.ndarray, up1: np.ndarray, up2: np.ndarray,
                         model: JointModel, q0: np.ndarray, settings: JointFilterSettings = JointFilterSettings(), *,
                         field1: np.ndarray | None = None, field2: np.ndarray | None = None,
                         field_ok: np.ndarray | None = None, average_samples: bool = True) -> RelativeOrientation:
    """q_S1<-S2 at every sample: :class:`JointFilterStream` fed the whole recording at once.

    t_s (n,) s; w1, w2 (n, 3) rad/s, bias-corrected, in S1 and S2; up1, up2 (n, 3): the world's
    up in S1 and S2 from each sensor's fused attitude (R^T e_z); q0 (4,): the relative
    orientation at t_s[0] (:func:`initial_relative`);
    field1, field2 (n, 3) and field_ok (n,) bool: the magnetometers, where both are trusted.
    average_samples: the gyros' samples are means over their period (a digital IMU).
    """
    t = np.ascontiguousarray(t_s, dtype=float)
    n = len(t)
    if n < 2:
        raise ArmtrackError("the joint filter needs at least 2 samples")
    rows = JointRows.of(t, w1, w2, up1, up2, field1, field2, field_ok)
    stream = JointFilterStream(model, q0, settings, average_samples, rate_hz=mean_rate(n, t[0], t[-1]),
                               start=rows.take(0, adapt_samples(t)), field_interval=field_interval(t, rows.ok))
    parts = [stream.push(rows), stream.finish()]
    return RelativeOrientation(*(np.concatenate([p[i] for p in parts]) for i in range(5)), stream.tilt_sigma,
                               stream.joint_sigma)


def mean_rate(n: int, t_first: float, t_last: float) -> float:
    """Hz: a recording's sample count less one over its span (what the filter's block and lag are
    counted in)."""
    return (n - 1) / max(t_last - t_first, 1e-9)


def adapt_samples(t: np.ndarray) -> int:
    """How many of the samples at t (s, from the recording's first) the error levels are
    measured over: those of the first ADAPT_S seconds, and the one after."""
    return min(len(t), int(np.searchsorted(t, t[0] + ADAPT_S)) + 1)


def field_interval(t: np.ndarray, ok: np.ndarray) -> float:
    """The interval a trusted field sample stands for at most: the median interval between the
    first :data:`FIELD_INTERVAL_GAPS` trusted samples (0: fewer than two)."""
    at = np.flatnonzero(ok)[:FIELD_INTERVAL_GAPS + 1]
    return float(np.median(np.diff(t[at]))) if len(at) >= 2 else 0.0


@dataclass
class JointRows:
    """The joint filter's inputs for some samples, as its kernel takes them: t (n,) s; w1, w2
    (n, 3) rad/s; u1, u2 (n, 3) unit up directions in S1, S2; m1, m2 (n, 3) unit fields (zeros
    without); ok (n,) bool, where both fields are trusted."""

    t: np.ndarray
    w1: np.ndarray
    w2: np.ndarray
    u1: np.ndarray
    u2: np.ndarray
    m1: np.ndarray
    m2: np.ndarray
    ok: np.ndarray

    NAMES = ("t", "w1", "w2", "u1", "u2", "m1", "m2", "ok")

    @classmethod
    def of(cls, t, w1, w2, up1, up2, field1=None, field2=None, field_ok=None) -> "JointRows":
        t = np.ascontiguousarray(t, dtype=float)
        n = len(t)
        u1 = _contiguous(up1 / np.linalg.norm(up1, axis=1, keepdims=True), (3,))
        u2 = _contiguous(up2 / np.linalg.norm(up2, axis=1, keepdims=True), (3,))
        if field_ok is None or field1 is None or field2 is None:
            m1 = m2 = np.zeros((n, 3))
            ok = np.zeros(n, bool)
        else:
            m1 = _contiguous(field1 / np.maximum(np.linalg.norm(field1, axis=1, keepdims=True), 1e-300), (3,))
            m2 = _contiguous(field2 / np.maximum(np.linalg.norm(field2, axis=1, keepdims=True), 1e-300), (3,))
            ok = np.asarray(field_ok, bool) & np.isfinite(m1).all(axis=1) & np.isfinite(m2).all(axis=1)
        return cls(t, _contiguous(w1, (3,)), _contiguous(w2, (3,)), u1, u2, m1, m2, ok)

    def __len__(self) -> int:
        return len(self.t)

    def take(self, a: int, b: int | None = None) -> "JointRows":
        return JointRows(*(getattr(self, k)[a:b] for k in self.NAMES))

    def join(self, other: "JointRows") -> "JointRows":
        return JointRows(*(np.concatenate([getattr(self, k), getattr(other, k)]) for k in self.NAMES))


class JointFilterStream:
    """The joint filter fed in blocks: forwards (:func:`~armtrack.kinematics.joint_kernel.joint_forward`,
    its state carried from block to block), then the fixed-lag pass backwards over each block of
    ``settings.block_s`` once ``settings.lag_s`` past it has been filtered. The same result
    however the recording is cut.

    model, q0, settings, average_samples: as :func:`relative_orientation`; rate_hz: the
    recording's :func:`mean_rate`; start: the recording's first samples (:func:`adapt_samples`,
    JointRows), over which the error levels are measured (``settings.adapt``); field_interval:
    s, :func:`field_interval`.

    Memory: a block and its lag of samples (15 s), whatever the recording's length.
    """

    def __init__(self, model: JointModel, q0, settings: JointFilterSettings, average_samples: bool, *,
                 rate_hz: float, start: JointRows, field_interval: float):
        self.j1 = np.ascontiguousarray(model.axis_upper, dtype=float)
        self.j2 = np.ascontiguousarray(model.axis_forearm, dtype=float)
        self.typical = field_interval
        self.q = np.asarray(q0, float)
        self.P = initial_covariance(settings, start.u2[0])
        tilt_sigma, joint_sigma, mag_sigma = settings.tilt_sigma, settings.joint_sigma, settings.mag_sigma
        if settings.adapt:
            # the error levels, met by a first forward pass over the recording's first ADAPT_S
            # seconds; the fields measured there, not taken: their residuals against the joint
            # and the tilts alone are their error (and the joint's: a field never pulls harder
            # than it agrees with the joint)
            c = coefficients(settings, model, average_samples, tilt_sigma, joint_sigma, 0.0)
            first = self._forward(start, c, self.q, self.P, 0, _intervals(start, None, self.typical))[0]
            tilt_sigma = float(np.clip(np.sqrt(np.mean(first["tilt_residual"] ** 2) / 2), settings.sigma_min,
                                       settings.sigma_max))
            joint_sigma = float(np.clip(np.sqrt(np.mean(first["residual"] ** 2)), settings.sigma_min,
                                        settings.sigma_max))
            taken = (first["flags"] & FLAG_MAG) > 0
            if taken.sum() >= 2 and field_interval > 0:
                level = field_level(start.t[taken], first["mag_residual"][taken], field_interval, settings.mag_window_s)
                mag_sigma = float(np.clip(level, settings.mag_sigma_min, settings.sigma_max))
        self.tilt_sigma, self.joint_sigma, self.mag_sigma = tilt_sigma, joint_sigma, mag_sigma
        self.c = coefficients(settings, model, average_samples, tilt_sigma, joint_sigma, mag_sigma)
        self.block = max(1, int(round(settings.block_s * rate_hz)))
        self.lag = max(0, int(round(settings.lag_s * rate_hz)))
        self.before: JointRows | None = None  # the last two samples filtered (the increments reach back)
        self.waiting: JointRows | None = None  # the recording's first sample, until its second comes
        self.last_trusted: float | None = None  # the stamp of the last trusted field sample
        self.filtered: dict[str, np.ndarray] | None = None  # from the first sample not yet smoothed on
        self.first = 0  # that sample's index in the recording

    def _forward(self, rows: JointRows, c, q, P, start: int, mag_dt: np.ndarray):
        """joint_forward over rows[start:] from the state (q, P); (outputs of those, q, P after)."""
        n = len(rows)
        out = {"q_f": np.empty((n, 4)), "p_f": np.empty((n, 6)), "q_p": np.empty((n, 4)), "p_p": np.empty((n, 6)),
               "d2": np.empty((n, 4)), "residual": np.empty(n), "tilt_residual": np.empty(n),
               "mag_residual": np.empty((n, 3)), "flags": np.zeros(n, np.uint8)}
        q_end, P_end = joint_forward(rows.t, rows.w1, rows.w2, rows.u1, rows.u2, rows.m1, rows.m2, mag_dt, self.j1,
                                     self.j2, c, q, P, start, out["q_f"], out["p_f"], out["q_p"], out["p_p"],
                                     out["d2"], out["residual"], out["tilt_residual"], out["mag_residual"], out["flags"])
        return {k: v[start:] for k, v in out.items()}, q_end, P_end

    def push(self, rows: JointRows) -> tuple:
        """Filter these samples; returns (q, q_forward, residual, tilt_residual, flags) of the
        samples smoothed now, in order."""
        if self.before is None and self.waiting is not None:
            rows = self.waiting.join(rows)
            self.waiting = None
        if self.before is None and len(rows) == 1:
            self.waiting = rows  # the first sample's step is the interval to the second
            rows = rows.take(0, 0)
        if len(rows):
            mag_dt = _intervals(rows, self.last_trusted, self.typical)
            if rows.ok.any():
                self.last_trusted = float(rows.t[np.flatnonzero(rows.ok)[-1]])
            carried = 0 if self.before is None else len(self.before)
            block = rows if self.before is None else self.before.join(rows)
            out, self.q, self.P = self._forward(block, self.c, self.q, self.P, carried,
                                                np.r_[np.zeros(carried), mag_dt])
            self.before = block.take(max(0, len(block) - 2))
            self.filtered = out if self.filtered is None else {k: np.concatenate([self.filtered[k], v])
                                                               for k, v in out.items()}
        return self._smooth(final=False)

    def finish(self) -> tuple:
        if self.waiting is not None:  # a recording of one sample
            rows, self.waiting = self.waiting, None
            out, self.q, self.P = self._forward(rows, self.c, self.q, self.P, 0,
                                                _intervals(rows, self.last_trusted, self.typical))
            self.filtered = out
        return self._smooth(final=True)

    def _smooth(self, final: bool) -> tuple:
        parts = []
        f = self.filtered
        while f is not None and len(f["q_f"]):
            a = self.first
            block_end = (a // self.block + 1) * self.block  # blocks counted from the recording's first sample
            have = len(f["q_f"])
            if not final and have < block_end + self.lag - a:
                break  # the lag past this block is not filtered yet
            last = min(block_end + self.lag - a, have) - 1
            q_s = np.empty((last + 1, 4))
            smooth_range(f["q_f"], f["p_f"], f["q_p"], f["p_p"], f["d2"], 0, last, q_s)
            k = min(block_end - a, have)
            parts.append((q_s[:k], f["q_f"][:k], f["residual"][:k], f["tilt_residual"][:k], f["flags"][:k]))
            f = {key: v[k:] for key, v in f.items()}
            self.first += k
        self.filtered = f
        if not parts:
            return np.zeros((0, 4)), np.zeros((0, 4)), np.zeros(0), np.zeros(0), np.zeros(0, np.uint8)
        return tuple(np.concatenate([p[i] for p in parts]) for i in range(5))


def _intervals(rows: JointRows, last_trusted: float | None, typical: float) -> np.ndarray:
    """(n,) s: for each trusted field sample the interval it stands for (since the trusted one
    before it, ``last_trusted`` for the first; at most ``typical``: across a gap a sample stands
    for itself); 0 elsewhere."""
    out = np.zeros(len(rows))
    at = np.flatnonzero(rows.ok)
    if not len(at) or typical <= 0:
        return out
    before = typical if last_trusted is None else rows.t[at[0]] - last_trusted
    out[at] = np.minimum(np.r_[before, np.diff(rows.t[at])], typical)
    return out


def field_level(t: np.ndarray, residual: np.ndarray, interval: float, window_s: float) -> float:
    """rad per axis: what of the fields' residuals (n, 3) at t (n,) s stays over windows of
    ``window_s`` s, their samples ``interval`` s apart: the windows' mean residuals' variance
    less the share the per-sample noise leaves in a mean of m samples,
    (var(mean) - var(sample) / m) / (1 - 1 / m) (the residual's slow part, which a filter
    integrating the field over seconds would follow). Fields sampled too sparsely for a window
    to hold a few: the per-sample residual."""
    per_sample = float(np.mean(np.sum(residual * residual, axis=1)) / 2)
    window = np.unique(((t - t[0]) // window_s).astype(np.int64), return_inverse=True)[1]
    counts = np.bincount(window).astype(float)
    full = counts >= 0.5 * window_s / interval
    m = float(np.mean(counts[full])) if full.any() else 1.0
    if m < 2.0:
        return float(np.sqrt(per_sample))
    means = np.stack([np.bincount(window, residual[:, i]) for i in range(3)], axis=1)[full] / counts[full, None]
    slow = float(np.mean(np.sum(means * means, axis=1)) / 2)
    return float(np.sqrt(max(slow - per_sample / m, 0.0) / (1.0 - 1.0 / m)))
