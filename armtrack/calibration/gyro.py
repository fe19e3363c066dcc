"""Gyroscope calibration: bias and noise from static intervals, scale and misalignment between poses.

Model (cal.json): ``calibrated = matrix @ (raw - bias)``, rad/s.

- :func:`fit_gyro_bias`: the bias is the mean rate over every static sample, per axis, with its
  standard error sigma / sqrt(N) (sigma pooled within the intervals, so that motion between them
  does not count); the white-noise density is sigma * sqrt(dt). The spread of the interval
  means beside it shows drift.
- :func:`fit_gyro_matrix`: after Tedaldi et al. (2014): between two consecutive static poses,
  the rates integrated with ``matrix`` must turn the gravity direction of the first pose into
  that of the second, both measured by the calibrated accelerometer. So the fitted matrix also
  aligns the gyroscope's axes with the accelerometer's.

The Allan deviation of a still recording is in :mod:`.allan`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armtrack.errors import ArmtrackError
from armtrack.quaternion import quaternion_from_rotation_vector, quaternion_multiply, quaternion_rotate, quaternion_conjugate
from armtrack.calibration.static_intervals import StaticIntervals
from armtrack.fusion.strapdown import rotation_increments


#: fewest pose-to-pose motions for the 9-parameter gyro matrix (2 constraints each, with margin)
MIN_MOTIONS = 6


@dataclass(frozen=True)
class GyroBias:
    """bias (3,) rad/s; std_error (3,) rad/s; noise_density (3,) rad/s/sqrt(Hz);
    interval_spread (3,) rad/s, standard deviation of the per-interval means; samples: N used."""

    bias: np.ndarray
    std_error: np.ndarray
    noise_density: np.ndarray
    interval_spread: np.ndarray
    samples: int
    intervals: int


def fit_gyro_bias(t_s: np.ndarray, gyro: np.ndarray, intervals: StaticIntervals) -> GyroBias:
    """Bias and noise of a gyroscope from its static intervals (see the module docstring)."""
    if len(intervals) == 0:
        raise ArmtrackError("no static intervals to fit the gyro bias from")
    labels = intervals.labels(len(t_s))
    used = labels >= 0
    k = len(intervals)
    counts = np.bincount(labels[used], minlength=k).astype(float)
    sums = np.stack([np.bincount(labels[used], weights=gyro[used, i], minlength=k) for i in range(3)], axis=1)
    means = sums / counts[:, None]
    resid = gyro[used] - means[labels[used]]
    n = int(used.sum())
    sigma = np.sqrt((resid**2).sum(axis=0) / max(n - k, 1))
    dt = float(np.median(np.diff(t_s)))
    bias = gyro[used].mean(axis=0)
    spread = means.std(axis=0, ddof=1) if k > 1 else np.zeros(3)
    return GyroBias(bias, sigma / np.sqrt(n), sigma * np.sqrt(dt), spread, n, k)


@dataclass(frozen=True)
class GyroMatrixFit:
    """matrix (3, 3); rms_error_deg: gravity-direction error after the fit, per motion, deg;
    motions: the number of pose-to-pose motions used."""

    matrix: np.ndarray
    rms_error_deg: float
    rms_error_before_deg: float
    motions: int


def _pose_directions(acc: np.ndarray, intervals: StaticIntervals) -> np.ndarray:
    means = np.stack([acc[a:b].mean(axis=0) for a, b in zip(intervals.start, intervals.stop)])
    return means / np.linalg.norm(means, axis=1, keepdims=True)


def _reduce_products(q: np.ndarray) -> np.ndarray:
    """Hamilton product along axis 1 of (k, L, 4) quaternions, by pairwise halving (vectorized)."""
    while q.shape[1] > 1:
        if q.shape[1] % 2:
            q = np.concatenate([q, np.broadcast_to([1.0, 0, 0, 0], (q.shape[0], 1, 4))], axis=1)
        q = quaternion_multiply(q[:, 0::2], q[:, 1::2])
    return q[:, 0]


def fit_gyro_matrix(t_s: np.ndarray, gyro_unbiased: np.ndarray, acc_calibrated: np.ndarray,
                    intervals: StaticIntervals, usable: np.ndarray | None = None,
                    max_motion_s: float = 30.0) -> GyroMatrixFit:
    """Scale and misalignment of a gyroscope whose bias is removed (Tedaldi et al. 2014).

    For each pair of consecutive static intervals no more than ``max_motion_s`` apart, the
    rotation from the end of one to the start of the next is integrated (three-sample rule)
    with ``matrix @ gyro``; the residual is the difference between the second pose's measured
    gravity direction and the first's carried through that rotation. Each motion constrains two
    of the nine parameters (a turn about gravity is invisible to it), so at least
    :data:`MIN_MOTIONS` motions are needed, about different axes. ``usable`` (n,) bool: motions with any other sample (a
    saturated rate, say) are left out, since their rotation cannot be integrated.
    """
    from scipy.optimize import least_squares  # here, not at import: the CLI starts faster
    k = len(intervals)
    dirs = _pose_directions(acc_calibrated, intervals) if k else np.zeros((0, 3))
    pairs = [(i, i + 1) for i in range(k - 1)
             if t_s[intervals.start[i + 1]] - t_s[intervals.stop[i] - 1] <= max_motion_s
             and (usable is None or usable[intervals.stop[i] - 1:intervals.start[i + 1] + 1].all())]
    if len(pairs) < MIN_MOTIONS:
        raise ArmtrackError(f"the gyro scale fit needs at least {MIN_MOTIONS} unsaturated motions between static "
                            f"poses; found {len(pairs)}")
    spans = [(intervals.stop[i] - 1, intervals.start[j] + 1) for i, j in pairs]
    g_first = dirs[[i for i, _ in pairs]]
    # The three-sample increment is linear in the rates but for its coning term, and
    # (M a) x (M b) = cof(M) (a x b): so with the raw rates' linear part and coning term
    # computed once, each trial matrix costs two matrix products. Motions are grouped by
    # length (powers of two) and padded with zero rotations within a group.
    groups: dict[int, list[int]] = {}
    for m, (a, b) in enumerate(spans):
        groups.setdefault(int(np.ceil(np.log2(max(b - a - 1, 1)))), []).append(m)
    parts = []
    for members in groups.values():
        length = max(spans[m][1] - spans[m][0] - 1 for m in members)
        linear = np.zeros((len(members), length, 3))
        coning = np.zeros((len(members), length, 3))
        for row, m in enumerate(members):
            a, b = spans[m]
            w = gyro_unbiased[a:b]
            h = np.diff(t_s[a:b])[:, None]
            coning[row, : b - a - 1] = (h**2 / 12.0) * np.cross(w[:-1], w[1:])
            linear[row, : b - a - 1] = rotation_increments(t_s[a:b], w) - coning[row, : b - a - 1]
        parts.append((np.array(members), linear, coning))

    def rotated(matrix: np.ndarray) -> np.ndarray:
        cofactor = np.linalg.det(matrix) * np.linalg.inv(matrix).T
        q = np.empty((len(spans), 4))
        for members, linear, coning in parts:
            q[members] = _reduce_products(quaternion_from_rotation_vector(linear @ matrix.T + coning @ cofactor.T))
        # q = q_first<-second: the first pose's up direction, seen in the frame of the second pose
        return quaternion_rotate(quaternion_conjugate(q), g_first)

    target = dirs[[j for _, j in pairs]]

    def residual(p: np.ndarray) -> np.ndarray:
        return (rotated(np.eye(3) + p.reshape(3, 3)) - target).ravel()

    before = residual(np.zeros(9))
    fit = least_squares(residual, np.zeros(9), method="lm", x_scale=0.01)
    err = lambda r: float(np.degrees(np.sqrt(np.mean(np.sum(r.reshape(-1, 3) ** 2, axis=1)))))
    return GyroMatrixFit(np.eye(3) + fit.x.reshape(3, 3), err(fit.fun), err(before), len(pairs))
