"""How one recording's clock reads against the reference recording's: an offset and a drift.

    t_file = epoch + offset + (t_ref - epoch) * (1 + drift)

``epoch`` is an instant on the reference clock (the reference recording's first IMU stamp), so
that ``offset`` is the difference of the two clocks there and the drift does not multiply the
clocks' distance from their zero. Stamps are mapped, never resampled.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armtrack.errors import ArmtrackError


@dataclass(frozen=True)
class ClockMap:
    """offset_s: s, the file's clock minus the reference's at ``epoch_ns``; drift_ppm: how much
    faster the file's clock runs (1e-6); epoch_ns: ns on the reference clock."""

    offset_s: float
    drift_ppm: float
    epoch_ns: int

    @classmethod
    def identity(cls, epoch_ns: int = 0) -> "ClockMap":
        return cls(0.0, 0.0, int(epoch_ns))

    @property
    def rate(self) -> float:
        return 1.0 + self.drift_ppm * 1e-6

    def to_reference(self, t_file_ns: np.ndarray) -> np.ndarray:
        """Stamps of the file's clock on the reference clock, int64 ns."""
        rel = (np.asarray(t_file_ns, np.int64) - self.epoch_ns).astype(np.float64) - self.offset_s * 1e9
        return self.epoch_ns + np.rint(rel / self.rate).astype(np.int64)

    def to_file(self, t_ref_ns: np.ndarray) -> np.ndarray:
        """Stamps of the reference clock on the file's clock, int64 ns."""
        rel = (np.asarray(t_ref_ns, np.int64) - self.epoch_ns).astype(np.float64) * self.rate + self.offset_s * 1e9
        return self.epoch_ns + np.rint(rel).astype(np.int64)

    def reference_s(self, t_file_s: np.ndarray) -> np.ndarray:
        """The same map on seconds relative to the epoch (float), for the estimators."""
        return (np.asarray(t_file_s, float) - self.offset_s) / self.rate


def fit_clock(t_ref_s: np.ndarray, t_file_s: np.ndarray, epoch_ns: int, *, drift: bool = True,
              drift_ppm: float = 0.0, weights: np.ndarray | None = None) -> tuple[ClockMap, np.ndarray]:
    """The ClockMap that takes matched event times on the reference clock to the file's (both in
    s from ``epoch_ns``), by least squares; and the residuals (s, the file clock's).

    drift: fit the drift too (needs two events or more); else ``drift_ppm`` is taken as known.
    weights: how much each event counts (default: all alike).
    """
    t_ref_s = np.asarray(t_ref_s, float)
    t_file_s = np.asarray(t_file_s, float)
    if len(t_ref_s) < (2 if drift else 1):
        raise ArmtrackError("too few matched events to fit the clocks")
    diff = t_file_s - t_ref_s  # = offset + drift * t_ref
    w = np.ones_like(t_ref_s) if weights is None else np.asarray(weights, float)
    root = np.sqrt(w)
    if drift:
        a = np.stack([np.ones_like(t_ref_s), t_ref_s], axis=1)
        (offset, d), *_ = np.linalg.lstsq(a * root[:, None], diff * root, rcond=None)
    else:
        d = drift_ppm * 1e-6
        offset = float(np.average(diff - d * t_ref_s, weights=w))
    clock = ClockMap(float(offset), float(d * 1e6), int(epoch_ns))
    return clock, diff - (offset + d * t_ref_s)
