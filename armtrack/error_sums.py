"""The error figures of :mod:`armtrack.metrics`, summed a block of samples at a time.

A recording streamed in blocks gives each figure from running sums, so memory does not grow
with its length and the figure does not depend on where the blocks were cut (beyond the order
of floating-point additions, about 1e-15 relative):

- RMSE: the sum of squares and the count; peak: the running maximum;
- the mean rotation of an error (:func:`armtrack.metrics.quaternion_mean`): the eigenvector of
  the summed 4 x 4 matrix sum e e^T; the circular mean of an angle error: the summed exp(i e).

An offset-free figure is the RMSE of the error less that mean, which is known only once every
sample has been seen: each block's errors are handed back by ``add`` for the caller to keep
(``armtrack evaluate`` keeps them on disk) and to give again to ``residual`` once the mean is
known (:meth:`RelativeSums.residual`, :meth:`JointSums.residual`): exact, not binned.
"""

from __future__ import annotations

import numpy as np

from armtrack.metrics import (JointAngleErrors, OrientationErrors, RelativeOrientationErrors, _counted,
                              error_quaternion, orientation_error, quaternion_mean_of_scatter)
from armtrack.quaternion import quaternion_conjugate, quaternion_multiply, rotation_angle

NAN = float("nan")


class Squares:
    """RMSE and peak of one error (rad or m, any unit: the figures are in that unit)."""

    def __init__(self):
        self.sum2 = 0.0
        self.peak = -np.inf
        self.n = 0

    def add(self, err: np.ndarray) -> None:
        """err (k,): the samples that count, all finite (summed in float64 whatever they are stored in)."""
        err = np.asarray(err, float)
        if len(err):
            self.sum2 += float((err * err).sum())  # not np.dot: BLAS threads spin on a busy machine
            self.peak = max(self.peak, float(np.max(np.abs(err))))
            self.n += len(err)

    def rmse(self) -> float:
        return float(np.sqrt(self.sum2 / self.n)) if self.n else NAN

    def max(self) -> float:
        return self.peak if self.n else NAN


def _deg(x: float) -> float:
    return float(np.degrees(x))


class OrientationSums:
    """:func:`armtrack.metrics.evaluate_orientation` of an estimate against its reference."""

    def __init__(self):
        self.parts = {name: Squares() for name in ("total", "heading", "inclination")}
        self.n = 0

    def add(self, q_at: np.ndarray, q_ref: np.ndarray, mask: np.ndarray | None = None) -> None:
        """q_at, q_ref (k, 4) as :func:`armtrack.metrics.align_to` gives them; mask (k,) bool."""
        errors = dict(zip(("total", "heading", "inclination"), orientation_error(q_at, q_ref)))
        sel = _counted(errors["total"], mask)
        self.n += int(sel.sum())
        for name, err in errors.items():
            self.parts[name].add(err[sel & np.isfinite(err)])

    def result(self, six_axis: bool = False) -> OrientationErrors:
        total, heading, incl = (self.parts[k] for k in ("total", "heading", "inclination"))
        incl_rmse, incl_peak = _deg(incl.rmse()), _deg(incl.max())
        if six_axis:
            return OrientationErrors(None, None, incl_rmse, None, None, incl_peak, self.n, True)
        return OrientationErrors(_deg(total.rmse()), _deg(heading.rmse()), incl_rmse, _deg(total.max()),
                                 _deg(heading.max()), incl_peak, self.n, False)


class RelativeSums:
    """:func:`armtrack.metrics.relative_orientation_errors`: :meth:`add` every block (it returns
    the block's counted errors), then, with the offset known from them all, :meth:`residual` of
    each block's errors again for the offset-free RMSE."""

    def __init__(self):
        self.angle = Squares()
        self.scatter = np.zeros((4, 4))  # sum e e^T
        self.offset: np.ndarray | None = None
        self.free = Squares()

    def add(self, q_rel_est: np.ndarray, q_rel_true: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """The block's errors e (k, 4) that count (finite, in the mask), for :meth:`residual`."""
        e = error_quaternion(quaternion_conjugate(np.asarray(q_rel_est, float)),
                             quaternion_conjugate(np.asarray(q_rel_true, float)))
        angle = rotation_angle(e)
        sel = _counted(angle, mask)
        e = e[sel]
        self.angle.add(angle[sel])
        self.scatter += e.T @ e
        return e

    def settle(self) -> None:
        """The mean error, once every block has been added."""
        self.offset = quaternion_mean_of_scatter(self.scatter) if self.angle.n else None

    def residual(self, e: np.ndarray) -> None:
        """e: errors as :meth:`add` returned them."""
        if self.offset is not None and len(e):
            self.free.add(rotation_angle(quaternion_multiply(quaternion_conjugate(self.offset), e)))

    def result(self) -> RelativeOrientationErrors:
        if not self.angle.n:
            return RelativeOrientationErrors(NAN, NAN, NAN, NAN, (NAN,) * 4, 0)
        return RelativeOrientationErrors(_deg(self.angle.rmse()), _deg(self.free.rmse()), _deg(self.angle.max()),
                                         _deg(rotation_angle(self.offset)), tuple(float(v) for v in self.offset),
                                         self.angle.n)


def wrapped(x: np.ndarray) -> np.ndarray:
    """Angles (rad) wrapped into [-pi, pi)."""
    return np.remainder(x + np.pi, 2 * np.pi) - np.pi


class JointSums:
    """:func:`armtrack.metrics.joint_angle_errors` of ``k`` joint angles at once: :meth:`add`,
    then :meth:`residual`, as for :class:`RelativeSums`. The error is wrapped into [-pi, pi)
    (the metric's np.angle gives (-pi, pi]: the same squares and magnitudes). offset: whether
    the mean error (and so the offset-free figures) is wanted: without, its sums (a cosine and a
    sine per sample and angle) are not taken, and the offset is NaN."""

    def __init__(self, k: int, offset: bool = True):
        self.sum2, self.peak, self.n = np.zeros(k), np.full(k, -np.inf), np.zeros(k, np.int64)
        self.with_offset = offset
        self.cos, self.sin = np.zeros(k), np.zeros(k)
        self.offset: np.ndarray | None = None
        self.free2 = np.zeros(k)
        self.replayed = False  # residual has been given the errors

    def add(self, angle_est: np.ndarray, angle_true: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """angle_est, angle_true: (n, k) rad; mask: (n, k) bool, the samples that count. Returns
        the errors (n, k), NaN where they do not count, for :meth:`residual`."""
        e = wrapped(np.asarray(angle_est, float) - np.asarray(angle_true, float))
        sel = np.isfinite(e) & mask
        e = np.where(sel, e, np.nan)
        z = np.where(sel, e, 0.0)
        self.sum2 += (z * z).sum(axis=0)
        self.peak = np.maximum(self.peak, np.where(sel, np.abs(z), -np.inf).max(axis=0, initial=-np.inf))
        self.n += sel.sum(axis=0)
        if self.with_offset:
            self.cos += np.where(sel, np.cos(z), 0.0).sum(axis=0)
            self.sin += np.where(sel, np.sin(z), 0.0).sum(axis=0)
        return e

    def settle(self) -> None:
        self.offset = np.arctan2(self.sin, self.cos) if self.with_offset else None

    def residual(self, e: np.ndarray) -> None:
        """e: errors as :meth:`add` returned them."""
        r = np.nan_to_num(wrapped(e - self.offset), nan=0.0)
        self.free2 += (r * r).sum(axis=0)
        self.replayed = True

    def result(self, j: int) -> JointAngleErrors:
        """The figures of angle ``j``."""
        n = int(self.n[j])
        if not n:
            return JointAngleErrors(NAN, NAN, 0, NAN, NAN)
        free = _deg(np.sqrt(self.free2[j] / n)) if self.replayed else NAN
        return JointAngleErrors(_deg(np.sqrt(self.sum2[j] / n)), _deg(self.peak[j]), n, free,
                                _deg(self.offset[j]) if self.offset is not None else NAN)
