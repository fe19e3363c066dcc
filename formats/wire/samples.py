"""What every protocol's parser yields: samples in SI, one row per sample time of a module.

A row carries an IMU sample (``imu``: angular rate and specific force), a magnetometer sample
(``mag_fresh``), or both (armtrack's frame: the field rides on the IMU sample that follows it).
``sequence`` counts a module's IMU samples (uint16, wrapping): the device's own counter, or the
parser's where the protocol has none, so a step of k is k - 1 IMU samples lost. ``t_us`` is the
module's clock in microseconds (uint32, wrapping): the device's, or one the parser derives
(WitMotion: the sample count over the rate). ``saturated`` marks samples at a sensor's rail.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from armtrack.device.wire_profile import FULL_SCALE, WireProfile
from armtrack.formats.wire.binary import FLAG_MAG_FRESH, Frames


@dataclass
class Samples:
    """module (n,) uint8, sequence (n,) uint16, t_us (n,) uint32, imu (n,) bool, mag_fresh (n,) bool,
    gyro (n, 3) rad/s, acc (n, 3) m/s^2, mag (n, 3) T (or the device's relative unit), saturated (n,) bool."""

    module: np.ndarray
    sequence: np.ndarray
    t_us: np.ndarray
    imu: np.ndarray
    mag_fresh: np.ndarray
    gyro: np.ndarray
    acc: np.ndarray
    mag: np.ndarray
    saturated: np.ndarray

    def __len__(self) -> int:
        return len(self.module)

    @classmethod
    def empty(cls) -> "Samples":
        v = np.zeros((0, 3))
        return cls(np.zeros(0, np.uint8), np.zeros(0, np.uint16), np.zeros(0, np.uint32), np.zeros(0, bool),
                   np.zeros(0, bool), v, v, v, np.zeros(0, bool))

    @classmethod
    def concatenate(cls, parts: list["Samples"]) -> "Samples":
        if not parts:
            return cls.empty()
        return cls(*(np.concatenate([getattr(p, f.name) for p in parts]) for f in fields(cls)))

    def select(self, rows) -> "Samples":
        return Samples(*(getattr(self, f.name)[rows] for f in fields(self)))

    @property
    def imu_count(self) -> int:
        return int(self.imu.sum())


def counts_to_samples(module, sequence, t_us, imu, mag_fresh, counts: np.ndarray, wire: WireProfile) -> Samples:
    """Samples from int16 counts (ax ay az gx gy gz mx my mz) with the wire profile's scales; a gyro or
    accelerometer count on a rail (+32767 or -32768) is a saturated sample."""
    gyro, acc, mag = wire.to_si(counts)
    saturated = ((counts[:, :6] >= FULL_SCALE - 1) | (counts[:, :6] <= -FULL_SCALE)).any(axis=1) & imu
    return Samples(np.asarray(module, np.uint8), np.asarray(sequence, np.uint16), np.asarray(t_us, np.uint32),
                   np.asarray(imu, bool), np.asarray(mag_fresh, bool), gyro, acc, mag, saturated)


def frames_to_samples(frames: Frames, wire: WireProfile) -> Samples:
    """armtrack's frames (binary or CSV): every frame an IMU sample, the field fresh where flagged."""
    return counts_to_samples(frames.module, frames.sequence, frames.t_us, np.ones(len(frames), bool),
                             (frames.flags & FLAG_MAG_FRESH) != 0, frames.counts, wire)
