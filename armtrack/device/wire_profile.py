"""How a device's frames map to SI and to segments: counts per unit and module ids.

Each sensor's int16 counts span its full range: one count is range / 32768 (the device profile's
range, :mod:`armtrack.device.profiles`), so +32767 / -32768 are the rails and a count there is a saturated
sample. Module ids name segments (the paper's two modules: 1 upper arm, 2 forearm).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from armtrack.device.profiles import profile as device_profile
from armtrack.errors import ArmtrackError

FULL_SCALE = 32768.0


@dataclass(frozen=True)
class WireProfile:
    """gyro_lsb rad/s, acc_lsb m/s^2, mag_lsb T per count; modules: id -> segment name."""

    gyro_lsb: float
    acc_lsb: float
    mag_lsb: float
    modules: dict[int, str] = field(default_factory=lambda: {1: "upper_arm", 2: "forearm"})

    @classmethod
    def from_device(cls, name: str = "paper") -> "WireProfile":
        d = device_profile(name)
        return cls(d.gyro.range / FULL_SCALE, d.accel.range / FULL_SCALE, d.mag.range / FULL_SCALE)

    def module_id(self, segment: str) -> int:
        for mid, seg in self.modules.items():
            if seg == segment:
                return mid
        raise ArmtrackError(f"the device profile has no module for segment {segment!r} (modules: {self.modules})")

    def to_counts(self, gyro: np.ndarray, acc: np.ndarray, mag: np.ndarray) -> np.ndarray:
        """(n, 9) int16 counts of SI samples, rounded and clipped to the rails."""
        scaled = np.column_stack([acc / self.acc_lsb, gyro / self.gyro_lsb, mag / self.mag_lsb])
        return np.clip(np.rint(scaled), -FULL_SCALE, FULL_SCALE - 1).astype(np.int16)

    def to_si(self, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """gyro, acc, mag (n, 3) SI from (n, 9) counts (ax ay az gx gy gz mx my mz)."""
        c = counts.astype(np.float64)
        return c[:, 3:6] * self.gyro_lsb, c[:, 0:3] * self.acc_lsb, c[:, 6:9] * self.mag_lsb
