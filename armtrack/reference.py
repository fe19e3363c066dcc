"""A motion-capture reference on its own clock and in its own frames, aligned to an IMU's estimate.

An optical reference (motion capture, "mocap") measures the orientation of a marker body, not of
the IMU, in the mocap's world, not the fusion's, and stamps it on its own clock. Before the BROAD
metric (:mod:`armtrack.metrics`) can score an IMU's fused orientation against it, three constants
must be found from the data:

- ``tau``, the time offset, s: ``t_ref = t_imu + tau`` (the mocap stamp of the instant the IMU
  stamped ``t_imu``);
- ``A = q_M<-W`` (:attr:`ReferenceAlignment.mocap_from_world`), the constant rotation from the
  fusion's world W (ENU) to the mocap world M;
- ``B = q_S<-B`` (:attr:`ReferenceAlignment.sensor_from_marker`), the constant rotation from the
  marker body B to the sensor S (how the IMU sits on the marker body).

For a perfect estimate ``q_ref(t + tau) = A (x) q_est(t) (x) B``.

Conventions (docs/conventions.md): Hamilton quaternions, scalar first ``[w, x, y, z]``, ``q_X<-Y``
rotates Y-frame vectors into X (``v_X = q v_Y q*``); returned quaternions have ``w >= 0``. Times
are float seconds on each device's own clock (``t_ns / 1e9``); rates rad/s; angles in names ending
``_deg`` are degrees. The reference ``q_ref`` is ``q_M<-B``; the estimate ``q_est`` is ``q_W<-S``;
the gyro reads the sensor-frame rate ``w_S`` plus a small constant bias.

How (:func:`align_reference`), in the order the unknowns separate:

1. **tau** from the angular rates. Their magnitudes depend on neither A nor B: ``|w_S|`` from
   the gyro and ``|w_B|`` from consecutive reference quaternions, ``w_B = log(q_k* (x) q_k+1) / dt``.
   That difference quotient is the mean body rate over the frame interval, so the gyro is
   compared as its mean over the same interval (differences of its cumulative integral): both
   sides are filtered alike, whatever the two sample rates. A normalized cross-correlation of the
   magnitudes on a common grid (one IMU interval) over +-``max_offset_s`` finds the peak to one
   grid step; maximizing the same correlation with tau continuous refines it below one IMU
   sample; last, maximizing the correlation of the rate *vectors* through the best rotation at
   each tau (the Procrustes fit of step 2) refines it within +-1 sample, where the magnitude's
   nonlinearity no longer blurs a noisy reference. tau is the offset between the gyro's stamps
   and the reference's: a delay inside the IMU (its filters) is part of it.
2. **B** from the rates: ``w_B = R_B<-S (w_S - bias)``, an orthogonal Procrustes (Kabsch) problem
   with a constant offset, solved with the bias jointly (centred rates). It is determined only if
   the rotation excites two independent axes: the rms rates about the principal axes of the gyro
   rates' covariance (:attr:`ReferenceAlignment.rate_rms_rad_s`) must have at least two above
   ``min_rotation_rad_s``. Rotation about one axis only leaves B free about that axis (any such
   error is absorbed by A, and hides the estimate's errors about it). The fit must also explain
   the rates (correlation at least ``min_correlation``, scale within 1.25 either way).
3. **A** from the orientations: ``A_k = q_ref(s_k) (x) B* (x) q_est(s_k - tau)*`` at every
   reference sample, averaged as the principal eigenvector of ``sum A_k A_k^T`` (sign-free); the
   rms angle of the ``A_k`` from their mean is the spread. A takes up the estimate's mean error
   in the world frame: for a 6-axis estimate (no magnetometer, arbitrary heading) that includes
   its heading offset, and a drifting heading shows as spread. The metric against the aligned
   reference is therefore free of the estimate's constant error; to keep it in, align with an
   independent estimate (the smoother's, say) and score the other against that alignment.

:func:`reference_in_estimate_frame` then maps the reference into the estimate's frames and clock,
``q_gt(t) = A* (x) q_ref(t + tau) (x) B*`` (q_W<-S at the IMU's times), ready for
:func:`armtrack.metrics.evaluate_orientation`.

Gaps: rows of the reference with a non-finite stamp or quaternion are left out; consecutive
samples farther apart than 1.5 median intervals (or ``max_gap_s``) bound a gap, across which
nothing is differenced or interpolated. The same holds for non-finite gyro or estimate rows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar
from scipy.signal import correlate, correlation_lags

from armtrack.device.timing import GAP_FACTOR  # one gap for the whole package
from armtrack.errors import ArmtrackError
from armtrack.metrics import align_to, quaternion_mean
from armtrack.quaternion import (
    quaternion_conjugate,
    quaternion_from_matrix,
    quaternion_multiply,
    rotation_angle,
    rotation_vector_from_quaternion,
)

__all__ = ["ReferenceAlignment", "align_reference", "reference_in_estimate_frame"]

#: fewest reference frame intervals (rate samples) an estimate takes
MIN_RATE_SAMPLES = 50
#: the longest median sample interval taken for seconds, s
MAX_INTERVAL_S = 1.0
#: a world spread (rms, deg) above which the alignment says the estimate and reference disagree
WORLD_SPREAD_WARN_DEG = 5.0
#: the ratio of reference to gyro rate (either way) beyond which the two do not read the same unit
MAX_SCALE = 1.25


@dataclass(frozen=True, eq=False)
class ReferenceAlignment:
    """What :func:`align_reference` found: ``q_ref(t + offset_s) = A (x) q_est(t) (x) B``.

    offset_s: tau, s (``t_ref = t_imu + tau``); :attr:`offset_ms` in ms.
    offset_correlation: the peak normalized correlation (-1..1) of the two rate magnitudes.
    mocap_from_world: A = q_M<-W, (4,), w >= 0; mocap_from_world_deg: its rotation angle, deg.
    world_spread_deg: rms angle (deg) of the per-sample A_k from A: the quality of A (includes the
      estimate's own errors, beyond their mean).
    sensor_from_marker: B = q_S<-B, (4,), w >= 0; sensor_from_marker_deg: its angle, deg.
    gyro_bias_rad_s: (3,) rad/s, sensor frame: the gyro bias solved jointly with B.
    rate_rms_rad_s: (3,) rad/s, descending: rms gyro rate about the principal axes of its
      covariance (the square roots of its eigenvalues); two must reach min_rotation_rad_s for B.
    rate_correlation: how well one rotation maps the centred gyro rates onto the reference's (1:
      perfectly; noise in the reference, differenced, lowers it).
    rate_scale: the reference's rate over the gyro's along the fit (1 where both read rad/s).
    rate_residual_rad_s: rms of |w_B - R_B<-S (w_S - bias)|, rad/s, over the rate samples
      (mostly the reference's noise, differenced).
    rate_samples: reference frame intervals used for tau and B; world_samples: reference samples
      used for A.
    offset_determined / body_determined / world_determined: whether the data fix each; where one
      is false, ``problems`` says why (``problems`` also holds warnings that clear no flag).
    """

    offset_s: float
    offset_correlation: float
    mocap_from_world: np.ndarray
    mocap_from_world_deg: float
    world_spread_deg: float
    sensor_from_marker: np.ndarray
    sensor_from_marker_deg: float
    gyro_bias_rad_s: np.ndarray
    rate_rms_rad_s: np.ndarray
    rate_correlation: float
    rate_scale: float
    rate_residual_rad_s: float
    rate_samples: int
    world_samples: int
    offset_determined: bool
    body_determined: bool
    world_determined: bool
    problems: tuple[str, ...] = ()

    @property
    def offset_ms(self) -> float:
        return 1e3 * self.offset_s

    @property
    def determined(self) -> bool:
        """All three constants are fixed by the data."""
        return self.offset_determined and self.body_determined and self.world_determined


# --- inputs -----------------------------------------------------------------------------------


def _times(t, name: str, *, finite: bool) -> np.ndarray:
    t = np.asarray(t)
    if t.ndim != 1:
        raise ArmtrackError(f"{name} must be one-dimensional (seconds), got shape {t.shape}")
    if t.dtype.kind not in "iuf":
        raise ArmtrackError(f"{name} must be numeric seconds, got dtype {t.dtype}")
    t = t.astype(float)
    if finite and not np.all(np.isfinite(t)):
        raise ArmtrackError(f"{name} holds non-finite stamps (first at row {int(np.argmin(np.isfinite(t)))})")
    return t


def _rows(x, n: int, k: int, name: str, what: str) -> np.ndarray:
    x = np.asarray(x)
    if x.dtype.kind not in "iuf":
        raise ArmtrackError(f"{name} must be numeric ({what}), got dtype {x.dtype}")
    if x.shape != (n, k):
        raise ArmtrackError(f"{name} must have shape ({n}, {k}) ({what}, one row per stamp), got {x.shape}")
    return x.astype(float)


def _increasing(t: np.ndarray, name: str, rows: np.ndarray | None = None) -> None:
    """Stamps strictly increasing, at least 1 Hz: a median interval of seconds or more means
    nanoseconds or milliseconds were passed where seconds are meant. ``rows``: the input row of
    each stamp, for the message (default 0, 1, ...)."""
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        i = int(bad[0])
        row = np.arange(len(t)) if rows is None else rows
        raise ArmtrackError(
            f"{name} must be strictly increasing: row {row[i + 1]} ({float(t[i + 1])!r} s) does not follow row {row[i]} "
            f"({float(t[i])!r} s); sort the samples and drop repeated stamps first (armtrack.device.timing.repair_stamps)"
        )
    if len(t) > 1 and np.median(np.diff(t)) > MAX_INTERVAL_S:
        raise ArmtrackError(f"{name} has a median sample interval of {np.median(np.diff(t)):.4g} s: pass seconds "
                            f"(t_ns / 1e9), not nanoseconds or milliseconds")


def _unit_rows(q: np.ndarray) -> np.ndarray:
    """Rows of q normalized; rows non-finite or of zero norm NaN."""
    with np.errstate(invalid="ignore", divide="ignore"):
        u = q / np.linalg.norm(q, axis=1, keepdims=True)
    u[~np.all(np.isfinite(u), axis=1)] = np.nan
    return u


def _valid_reference(t_ref_s, q_ref) -> tuple[np.ndarray, np.ndarray]:
    """The reference's usable rows: finite stamp and quaternion, stamps strictly increasing."""
    t = _times(t_ref_s, "t_ref_s", finite=False)
    q = _unit_rows(_rows(q_ref, len(t), 4, "q_ref", "quaternions q_M<-B, [w, x, y, z]"))
    ok = np.isfinite(t) & np.all(np.isfinite(q), axis=1)
    t, q = t[ok], q[ok]
    _increasing(t, "t_ref_s (its rows with a finite stamp and quaternion)", np.flatnonzero(ok))
    if len(t) < MIN_RATE_SAMPLES:
        raise ArmtrackError(f"the reference has {len(t)} usable samples (finite stamp and quaternion); "
                            f"at least {MIN_RATE_SAMPLES} are needed")
    return t, q


def _gap_limit(t: np.ndarray, max_gap_s: float | None) -> float:
    if max_gap_s is not None:
        if not (np.isfinite(max_gap_s) and max_gap_s > 0):
            raise ArmtrackError(f"max_gap_s must be a positive number of seconds, got {max_gap_s!r}")
        return float(max_gap_s)
    return GAP_FACTOR * float(np.median(np.diff(t)))


# --- the gyro as interval means ---------------------------------------------------------------


@dataclass(frozen=True)
class _GyroIntegral:
    """The gyro's cumulative trapezoid integral (rad) over its finite rows, and its gaps, so that
    its mean over any interval is two interpolations, vectorized over intervals: the same mean a
    reference's difference quotient takes over its frame interval."""

    t: np.ndarray  # (n,) s
    angle: np.ndarray  # (n, 3) rad, the integral from t[0]
    gaps_before: np.ndarray  # (n,) how many gaps lie before each sample

    @classmethod
    def of(cls, t_s: np.ndarray, gyro: np.ndarray) -> "_GyroIntegral":
        ok = np.all(np.isfinite(gyro), axis=1)
        t, w = t_s[ok], gyro[ok]
        if len(t) < 2:
            raise ArmtrackError("the gyro has fewer than 2 finite rows")
        dt = np.diff(t)
        gap = dt > GAP_FACTOR * np.median(dt)
        # nothing is integrated across a gap: the interval means that span one are refused anyway
        step = np.where(gap[:, None], 0.0, 0.5 * (w[1:] + w[:-1]) * dt[:, None])
        angle = np.vstack([np.zeros(3), np.cumsum(step, axis=0)])
        return cls(t, angle, np.r_[0, np.cumsum(gap)])

    def mean_rate(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Mean gyro rate (k, 3) rad/s over the intervals [a, b] (k,) s (see :meth:`usable`)."""
        angle = np.stack([np.interp(b, self.t, c) - np.interp(a, self.t, c) for c in self.angle.T], axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return angle / (b - a)[:, None]

    def usable(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(k,) bool: whether the interval [a, b] lies inside the gyro's span and spans no gap."""
        last = len(self.t) - 1
        ia = np.clip(np.searchsorted(self.t, a, side="right") - 1, 0, last)
        ib = np.clip(np.searchsorted(self.t, b, side="left"), 0, last)
        inside = (a >= self.t[0]) & (b <= self.t[-1]) & (b > a)
        return inside & (self.gaps_before[ib] == self.gaps_before[ia])


# --- the reference's body rates ---------------------------------------------------------------


@dataclass(frozen=True)
class _ReferenceRates:
    """Body rates w_B (k, 3) rad/s over the reference's frame intervals [start, end] (k,) s."""

    start: np.ndarray
    end: np.ndarray
    rate: np.ndarray

    @classmethod
    def of(cls, t: np.ndarray, q: np.ndarray, max_gap: float) -> "_ReferenceRates":
        dt = np.diff(t)
        keep = dt <= max_gap
        # q_k+1 = q_k (x) exp(w_B dt / 2): the body-frame increment, independent of the world frame
        step = quaternion_multiply(quaternion_conjugate(q[:-1][keep]), q[1:][keep])
        rate = rotation_vector_from_quaternion(step) / dt[keep][:, None]
        return cls(t[:-1][keep], t[1:][keep], rate)


def _pearson(x: np.ndarray, y: np.ndarray) -> float:
    x = x - x.mean()
    y = y - y.mean()
    den = np.sqrt(np.dot(x, x) * np.dot(y, y))
    return float(np.dot(x, y) / den) if den > 0 else float("nan")


def _masked_ncc(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normalized cross-correlation of x and y (NaN: missing) for every lag L, pairing x_i with
    y_(i+L): Pearson's r over the pairs where both exist (Padfield's masked form, by FFT).
    Returns (lags, r, overlap counts)."""
    mx, my = np.isfinite(x), np.isfinite(y)
    x0, y0 = np.where(mx, x - np.nanmean(x), 0.0), np.where(my, y - np.nanmean(y), 0.0)
    fx, fy = mx.astype(float), my.astype(float)

    def xc(b, a):  # sum_i a_i b_(i+L), for every lag L
        return correlate(b, a, mode="full", method="fft")

    n = np.rint(xc(fy, fx))
    with np.errstate(invalid="ignore", divide="ignore"):
        sx, sy = xc(fy, x0), xc(y0, fx)
        cov = xc(y0, x0) - sx * sy / n
        vx = xc(fy, x0 * x0) - sx * sx / n
        vy = xc(y0 * y0, fx) - sy * sy / n
        r = cov / np.sqrt(vx * vy)
    r[~np.isfinite(r) | (n < MIN_RATE_SAMPLES)] = np.nan
    return correlation_lags(len(y), len(x), mode="full"), r, n


def _coarse_offset(gyro: _GyroIntegral, ref: _ReferenceRates, max_offset_s: float) -> tuple[float, float, str | None]:
    """tau (s) to one grid step (an IMU interval), the rate magnitudes' correlation there, and why
    it is not to be trusted (None: it is): the masked cross-correlation of the magnitudes on two
    grids of the same step."""
    h = float(np.median(np.diff(gyro.t)))
    width = float(np.median(ref.end - ref.start))
    # the gyro as mean rates over windows as long as a reference frame, on an IMU-clock grid
    u = np.arange(gyro.t[0] + width / 2, gyro.t[-1] - width / 2, h)
    g, ok = gyro.mean_rate(u - width / 2, u + width / 2), gyro.usable(u - width / 2, u + width / 2)
    x = np.where(ok, np.linalg.norm(g, axis=1), np.nan)
    # the reference's rate magnitudes on a mocap-clock grid of the same step, NaN in its gaps
    mid = 0.5 * (ref.start + ref.end)
    s = np.arange(mid[0], mid[-1], h)
    j = np.clip(np.searchsorted(mid, s, side="right"), 1, len(mid) - 1)
    y = np.interp(s, mid, np.linalg.norm(ref.rate, axis=1))
    y[mid[j] - mid[j - 1] > GAP_FACTOR * width] = np.nan
    if np.isfinite(x).sum() < MIN_RATE_SAMPLES or np.isfinite(y).sum() < MIN_RATE_SAMPLES:
        return 0.0, float("nan"), "the recordings are too short, or too gapped, to correlate their rates"

    lags, r, n = _masked_ncc(x, y)
    tau_of_lag = (s[0] - u[0]) + lags * h
    window = np.abs(tau_of_lag) <= max_offset_s
    # a lag counts if its pairs are at least half the most any lag in the window has: at the far
    # edges a few pairs correlate well by chance
    r = np.where(window & (n >= 0.5 * np.max(n[window], initial=0)), r, np.nan)
    if not np.any(np.isfinite(r)):
        return 0.0, float("nan"), (f"no offset within +-{max_offset_s:g} s leaves enough reference and gyro "
                                   f"samples side by side, with rates that change, to correlate them")
    best = int(np.nanargmax(r))
    edge = None
    if abs(tau_of_lag[best]) > max_offset_s - 2 * h:
        edge = (f"the rate correlation peaks at the edge of the search window "
                f"({tau_of_lag[best] * 1e3:+.1f} ms of +-{max_offset_s:g} s): widen max_offset_s")
    return float(tau_of_lag[best]), float(r[best]), edge


def _refine_offset(gyro: _GyroIntegral, ref: _ReferenceRates, centre: float, half_width: float, score) -> tuple[float, float]:
    """The tau (s) in centre +- half_width that maximizes ``score(gyro means (k, 3), reference rates
    (k, 3))``, the gyro averaged over exactly the reference's frame intervals at that tau, and the
    score there. Only intervals usable at every tau in the bracket take part, so that the
    objective does not jump as samples come and go."""
    lo, hi = centre - half_width, centre + half_width
    keep = gyro.usable(ref.start - lo, ref.end - lo) & gyro.usable(ref.start - hi, ref.end - hi)
    if keep.sum() < MIN_RATE_SAMPLES:
        return centre, float("nan")
    start, end, rate = ref.start[keep], ref.end[keep], ref.rate[keep]

    def loss(tau):
        return -score(gyro.mean_rate(start - tau, end - tau), rate)

    best = minimize_scalar(loss, bounds=(lo, hi), method="bounded", options={"xatol": 1e-7})
    return float(best.x), float(-best.fun)


def _magnitude_correlation(g: np.ndarray, w: np.ndarray) -> float:
    return _pearson(np.linalg.norm(g, axis=1), np.linalg.norm(w, axis=1))


def _kabsch(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The rotation R (3, 3) minimizing sum |y_k - R x_k|^2 over rows x, y (k, 3)."""
    u, _, vt = np.linalg.svd(x.T @ y)
    d = np.sign(np.linalg.det(vt.T @ u.T))  # a proper rotation, not a reflection
    return vt.T @ np.diag([1.0, 1.0, d]) @ u.T


@dataclass(frozen=True)
class _RateFit:
    """w_B = R (w_S - bias) fitted to rate rows: R = R_B<-S (3, 3), bias (3,) rad/s; correlation:
    sum w_c . R g_c / sqrt(sum |g_c|^2 sum |w_c|^2) of the centred rates (1: a perfect fit);
    scale: sum w_c . R g_c / sum |g_c|^2 (1 where both read rad/s); residual: rms |w_B - R (g - bias)|,
    rad/s; rate_rms (3,) rad/s, descending, and main_axis (3,): the principal axes of the gyro's
    covariance."""

    body_from_sensor: np.ndarray
    bias: np.ndarray
    correlation: float
    scale: float
    residual: float
    rate_rms: np.ndarray
    main_axis: np.ndarray

    @classmethod
    def of(cls, g: np.ndarray, w: np.ndarray) -> "_RateFit":
        g_mean, w_mean = g.mean(axis=0), w.mean(axis=0)
        gc, wc = g - g_mean, w - w_mean
        # centring both sides solves for the bias jointly: w_B - w_mean = R (g - g_mean)
        r = _kabsch(gc, wc)
        bias = g_mean - r.T @ w_mean
        eig, axes = np.linalg.eigh(gc.T @ gc / len(gc))
        along = np.sum(wc * (gc @ r.T))
        sxx, syy = np.sum(gc * gc), np.sum(wc * wc)
        residual = float(np.sqrt(np.mean(np.sum((w - (g - bias) @ r.T) ** 2, axis=1))))
        with np.errstate(invalid="ignore", divide="ignore"):  # no rotation at all: NaN, said by the caller
            corr, scale = along / np.sqrt(sxx * syy), along / sxx
        return cls(r, bias, float(corr), float(scale), residual, np.sqrt(np.clip(eig[::-1], 0.0, None)), axes[:, -1])


def _vector_correlation(g: np.ndarray, w: np.ndarray) -> float:
    return _RateFit.of(g, w).correlation


def _axis_text(v: np.ndarray) -> str:
    """An axis (3,), whose sign is arbitrary, shown with its largest component positive."""
    v = v if v[np.argmax(np.abs(v))] > 0 else -v
    return "[" + ", ".join(f"{c:+.2f}" for c in v) + "]"


def _resample(t_new: np.ndarray, t: np.ndarray, q: np.ndarray, max_gap: float | None) -> np.ndarray:
    """Unit quaternions q (n, 4) at times t (s, increasing), slerped at t_new (k,) s: NaN outside
    t's span and where the finite samples around are farther apart than ``max_gap`` (default 1.5
    of their median intervals), so that a gap or a NaN row is never bridged."""
    ok = np.all(np.isfinite(q), axis=1)
    t, q = t[ok], q[ok]
    if len(t) < 2:
        return np.full((len(t_new), 4), np.nan)
    if max_gap is None:
        max_gap = GAP_FACTOR * float(np.median(np.diff(t)))
    # align_to pairs an estimate with a reference; here only its first half, the slerp, is wanted
    return align_to(t, q, t_new, np.ones((len(t_new), 4)), method="slerp", max_gap_ns=max_gap)[0]


def align_reference(
    t_imu_s: np.ndarray,
    gyro: np.ndarray,
    q_est: np.ndarray,
    t_ref_s: np.ndarray,
    q_ref: np.ndarray,
    *,
    max_offset_s: float = 2.0,
    min_rotation_rad_s: float = 0.2,
    min_correlation: float = 0.5,
    max_gap_s: float | None = None,
) -> ReferenceAlignment:
    """The time offset, world rotation and body rotation that map a mocap reference onto an IMU.

    t_imu_s: (n,) s, IMU clock, strictly increasing.
    gyro: (n, 3) rad/s, sensor frame (a small constant bias is solved for); non-finite rows are gaps.
    q_est: (n, 4) the fused estimate q_W<-S, [w, x, y, z]; non-finite rows are left out.
    t_ref_s: (m,) s, mocap clock; rows with a non-finite stamp are left out, the rest must increase.
    q_ref: (m, 4) the reference q_M<-B of the marker body, [w, x, y, z]; non-finite rows are gaps.
    max_offset_s: s, the time offset is searched in [-max_offset_s, +max_offset_s].
    min_rotation_rad_s: rad/s, the rms rate (about a principal axis) that counts as excitation: the
      offset needs the rate magnitude to vary by this much (rms), the body rotation needs two
      principal axes with this much.
    min_correlation: the correlation (0..1) below which the offset (of the rate magnitudes, at the
      peak) or the body rotation (of the rate vectors through it) counts as undetermined.
    max_gap_s: s, reference samples farther apart bound a gap; default 1.5 median intervals.

    Returns a :class:`ReferenceAlignment`. Bad shapes, dtypes or stamps raise
    :class:`~armtrack.errors.ArmtrackError`; data that cannot determine a constant do not raise:
    its flag is false and ``problems`` says why. An undetermined offset is taken as 0.
    """
    t_imu = _times(t_imu_s, "t_imu_s", finite=True)
    _increasing(t_imu, "t_imu_s")
    gyro = _rows(gyro, len(t_imu), 3, "gyro", "rad/s, sensor frame")
    q_est = _unit_rows(_rows(q_est, len(t_imu), 4, "q_est", "quaternions q_W<-S, [w, x, y, z]"))
    for name, value in (("max_offset_s", max_offset_s), ("min_rotation_rad_s", min_rotation_rad_s)):
        if not (np.isfinite(value) and value > 0):
            raise ArmtrackError(f"{name} must be a positive number, got {value!r}")
    if not (np.isfinite(min_correlation) and -1 <= min_correlation <= 1):
        raise ArmtrackError(f"min_correlation must lie in [-1, 1], got {min_correlation!r}")
    t_ref, q_ref = _valid_reference(t_ref_s, q_ref)
    max_gap = _gap_limit(t_ref, max_gap_s)
    integral = _GyroIntegral.of(t_imu, gyro)
    rates = _ReferenceRates.of(t_ref, q_ref, max_gap)
    if len(rates.rate) < MIN_RATE_SAMPLES:
        raise ArmtrackError(f"the reference has {len(rates.rate)} frame intervals without a gap; "
                            f"at least {MIN_RATE_SAMPLES} are needed")
    problems: list[str] = []

    # 1. the time offset: coarse and fine from the magnitudes, which need neither A nor B; then
    # from the rate vectors through the best rotation at each tau, which the magnitude's
    # nonlinearity does not blur where the reference is noisy
    # the gyro's, not the reference's: differencing makes the reference's rates noisy even at rest
    speed_rms = float(np.std(np.linalg.norm(gyro[np.all(np.isfinite(gyro), axis=1)], axis=1)))
    step = float(np.median(np.diff(integral.t)))
    tau, corr, distrust = _coarse_offset(integral, rates, max_offset_s)
    if np.isfinite(corr):
        fine_tau, fine_corr = _refine_offset(integral, rates, tau, 1.5 * step, _magnitude_correlation)
        if np.isfinite(fine_corr):
            tau, corr = fine_tau, fine_corr
    if speed_rms < min_rotation_rad_s:
        distrust = (f"the rate magnitude hardly varies ({speed_rms:.3f} rad/s rms, below min_rotation_rad_s "
                    f"{min_rotation_rad_s:g})")
    elif distrust is None and not corr >= min_correlation:
        distrust = f"the rate magnitudes correlate at {corr:.2f} at best (below min_correlation {min_correlation:g})"
    offset_ok = distrust is None
    if offset_ok:
        tau = _refine_offset(integral, rates, tau, step, _vector_correlation)[0]
    else:
        problems.append(f"the time offset cannot be determined: {distrust}; it is taken as 0")
        tau = 0.0

    # 2. the body rotation, with the gyro bias, over the frame intervals at the corrected times
    ok = integral.usable(rates.start - tau, rates.end - tau)
    g = integral.mean_rate(rates.start[ok] - tau, rates.end[ok] - tau)
    if ok.sum() < MIN_RATE_SAMPLES:
        raise ArmtrackError(f"only {int(ok.sum())} reference frame intervals fall inside the gyro's recording at "
                            f"the offset {tau * 1e3:+.1f} ms; at least {MIN_RATE_SAMPLES} are needed")
    fit = _RateFit.of(g, rates.rate[ok])
    rms_text = ", ".join(f"{v:.3f}" for v in fit.rate_rms)
    body_problem = None
    if fit.rate_rms[0] < min_rotation_rad_s:
        body_problem = (f"the sensor hardly turned (rms rate {fit.rate_rms[0]:.3f} rad/s about its main axis, "
                        f"below min_rotation_rad_s {min_rotation_rad_s:g})")
    elif fit.rate_rms[1] < min_rotation_rad_s:
        body_problem = (f"the sensor turned about one axis only (sensor axis {_axis_text(fit.main_axis)}; rms "
                        f"rates about the principal axes {rms_text} rad/s, two must reach {min_rotation_rad_s:g}), "
                        f"which leaves the rotation about that axis free: the world rotation absorbs it, and "
                        f"hides the estimate's errors about it")
    elif not fit.correlation >= min_correlation:
        body_problem = (f"the reference's rates do not follow the gyro's through one rotation (correlation "
                        f"{fit.correlation:.2f}, below min_correlation {min_correlation:g}): another sensor, "
                        f"or clocks that drift apart")
    elif not 1 / MAX_SCALE <= fit.scale <= MAX_SCALE:
        body_problem = (f"the reference turns {1 / fit.scale:.3g} times as fast as the gyro says: are both "
                        f"in rad/s?")
    body_ok = body_problem is None
    if not body_ok:
        problems.append(f"the body rotation cannot be determined: {body_problem}")
    body = quaternion_from_matrix(fit.body_from_sensor.T)  # q_S<-B

    # 3. the world rotation, at the reference's samples (the IMU is usually the denser of the two)
    est_at_ref = _resample(t_ref - tau, t_imu, q_est, None)
    have = np.all(np.isfinite(est_at_ref), axis=1)
    a_k = quaternion_multiply(quaternion_multiply(q_ref[have], quaternion_conjugate(body)),
                              quaternion_conjugate(est_at_ref[have]))
    world_ok = bool(have.sum() >= MIN_RATE_SAMPLES)
    if world_ok:
        world = quaternion_mean(a_k)
        spread = float(np.degrees(np.sqrt(np.mean(rotation_angle(quaternion_multiply(quaternion_conjugate(world), a_k)) ** 2))))
        if spread > WORLD_SPREAD_WARN_DEG:
            problems.append(f"the world rotation varies by {spread:.1f} deg rms over the recording: the estimate "
                            f"drifts (its heading, if 6-axis) or disagrees with the reference; only the mean is removed")
    else:
        world, spread = np.array([1.0, 0.0, 0.0, 0.0]), float("nan")
        problems.append(f"the world rotation cannot be determined: only {int(have.sum())} reference samples "
                        f"meet a finite estimate (at least {MIN_RATE_SAMPLES} are needed)")
    if world_ok and not body_ok:
        world_ok = False
        problems.append("the world rotation is determined only together with the body rotation, which is not")

    return ReferenceAlignment(
        offset_s=float(tau), offset_correlation=float(corr),
        mocap_from_world=world, mocap_from_world_deg=float(np.degrees(rotation_angle(world))), world_spread_deg=spread,
        sensor_from_marker=body, sensor_from_marker_deg=float(np.degrees(rotation_angle(body))),
        gyro_bias_rad_s=fit.bias, rate_rms_rad_s=fit.rate_rms, rate_correlation=fit.correlation,
        rate_scale=fit.scale, rate_residual_rad_s=fit.residual, rate_samples=int(ok.sum()), world_samples=int(have.sum()),
        offset_determined=offset_ok, body_determined=body_ok, world_determined=world_ok,
        problems=tuple(problems),
    )


def reference_in_estimate_frame(
    alignment: ReferenceAlignment,
    t_imu_s: np.ndarray,
    t_ref_s: np.ndarray,
    q_ref: np.ndarray,
    *,
    max_gap_s: float | None = None,
) -> np.ndarray:
    """The reference as the estimate would be if perfect: q_gt = A* (x) q_ref(t + tau) (x) B*.

    alignment: from :func:`align_reference` (A = ``mocap_from_world``, B = ``sensor_from_marker``,
      tau = ``offset_s``).
    t_imu_s: (n,) s, IMU clock: the times to give the reference at (need not be increasing).
    t_ref_s: (m,) s, mocap clock; q_ref: (m, 4) q_M<-B, [w, x, y, z], as for :func:`align_reference`.
    max_gap_s: s, reference samples farther apart bound a gap; default 1.5 median intervals.

    Returns q_gt (n, 4), q_W<-S at ``t_imu_s``: the reference slerped at t_imu + tau, NaN where
    that falls outside the reference, in one of its gaps, or between two samples farther apart than
    ``max_gap_s``. With the estimate's stamps in ns, ``evaluate_orientation(t_ns, q_est, t_ns, q_gt,
    mask)`` scores the estimate (NaN rows are skipped).
    """
    t_imu = _times(t_imu_s, "t_imu_s", finite=True)
    t_ref, q_ref = _valid_reference(t_ref_s, q_ref)
    q_at = _resample(t_imu + alignment.offset_s, t_ref, q_ref, _gap_limit(t_ref, max_gap_s))
    world_inv = quaternion_conjugate(alignment.mocap_from_world)
    return quaternion_multiply(quaternion_multiply(world_inv, q_at), quaternion_conjugate(alignment.sensor_from_marker))
