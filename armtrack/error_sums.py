"""The error figures of :mod:`armtrack.metrics`, summed a block of samples at a time.

A recording streamed in blocks gives each figure from running sums, so memory does not grow
with its length and the figure does not depend on where the blocks were cut (beyond the order
of floating-point additions, about 1e-15 relative):

- RMSE: the sum of squares and the count; peak: the running maximum;
- the mean rotation of an error (:func:`armtrack.metrics.quaternion_mean`): the eigenvector of
  the summed 4 x 4 matrix sum e e^T; the circular mean of an angle error: the summed exp(i e).

An offset-free figure is the RMSE of the error less that mean, which is known only once every
sample has been seen: it takes a second pass over the same samples (:meth:`RelativeSums.residual`,
:meth:`JointSums.residual`), exact, not binned.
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
    """:func:`armtrack.metrics.relative_orientation_errors`: :meth:`add` every block, then, with
    the offset known from them, :meth:`residual` every block again for the offset-free RMSE."""

    def __init__(self):
        self.angle = Squares()
        self.scatter = np.zeros((4, 4))  # sum e e^T
        self.offset: np.ndarray | None = None
        self.free = Squares()

    @staticmethod
    def _errors(q_rel_est, q_rel_true, mask):
        e = error_quaternion(quaternion_conjugate(np.asarray(q_rel_est, float)),
                             quaternion_conjugate(np.asarray(q_rel_true, float)))
        angle = rotation_angle(e)
        sel = _counted(angle, mask)
        return e[sel], angle[sel]

    def add(self, q_rel_est: np.ndarray, q_rel_true: np.ndarray, mask: np.ndarray | None = None) -> None:
        e, angle = self._errors(q_rel_est, q_rel_true, mask)
        self.angle.add(angle)
        self.scatter += e.T @ e

    def settle(self) -> None:
        """The mean error, once every block has been added."""
        self.offset = quaternion_mean_of_scatter(self.scatter) if self.angle.n else None

    def residual(self, q_rel_est: np.ndarray, q_rel_true: np.ndarray, mask: np.ndarray | None = None) -> None:
        if self.offset is None:
            return
        e, _ = self._errors(q_rel_est, q_rel_true, mask)
        self.free.add(rotation_angle(quaternion_multiply(quaternion_conjugate(self.offset), e)))

    def result(self) -> RelativeOrientationErrors:
        if not self.angle.n:
            return RelativeOrientationErrors(NAN, NAN, NAN, NAN, (NAN,) * 4, 0)
        return RelativeOrientationErrors(_deg(self.angle.rmse()), _deg(self.free.rmse()), _deg(self.angle.max()),
                                         _deg(rotation_angle(self.offset)), tuple(float(v) for v in self.offset),
                                         self.angle.n)


class JointSums:
    """:func:`armtrack.metrics.joint_angle_errors`: :meth:`add`, then :meth:`residual` as for
    :class:`RelativeSums`."""

    def __init__(self):
        self.error = Squares()
        self.phasor = 0j  # sum exp(i e)
        self.offset: float | None = None
        self.free = Squares()

    @staticmethod
    def _errors(angle_est, angle_true, mask):
        e = np.angle(np.exp(1j * (np.asarray(angle_est, float) - np.asarray(angle_true, float))))
        return e[_counted(e, mask)]

    def add(self, angle_est: np.ndarray, angle_true: np.ndarray, mask: np.ndarray | None = None) -> None:
        e = self._errors(angle_est, angle_true, mask)
        self.error.add(e)
        self.phasor += complex(np.exp(1j * e).sum())

    def settle(self) -> None:
        self.offset = float(np.angle(self.phasor)) if self.error.n else None

    def residual(self, angle_est: np.ndarray, angle_true: np.ndarray, mask: np.ndarray | None = None) -> None:
        if self.offset is None:
            return
        e = self._errors(angle_est, angle_true, mask)
        self.free.add(np.angle(np.exp(1j * (e - self.offset))))

    def result(self) -> JointAngleErrors:
        if not self.error.n:
            return JointAngleErrors(NAN, NAN, 0, NAN, NAN)
        return JointAngleErrors(_deg(self.error.rmse()), _deg(self.error.max()), self.error.n, _deg(self.free.rmse()),
                                _deg(self.offset))
