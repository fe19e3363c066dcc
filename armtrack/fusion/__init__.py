"""Orientation from inertial sensors: strapdown, the paper's error-state Kalman filter, lever-arm compensation.

One IMU: :func:`estimate_orientation` (forward) and :func:`smooth_orientation` (offline), tuned by
:class:`FusionSettings`. Both arm segments, with or without the compensation of the
accelerometers (paper section 4.2): :func:`fuse_arm`.
"""

from armtrack.fusion.settings import FusionSettings
from armtrack.fusion.filter import FusionResult, estimate_orientation, initial_attitude, smooth_orientation
from armtrack.fusion.arm import SegmentInput, SegmentOutput, fuse_arm, fuse_segment
from armtrack.fusion.lever_arm import angular_acceleration, compensate, lever_acceleration

__all__ = [
    "FusionSettings", "FusionResult", "estimate_orientation", "initial_attitude", "smooth_orientation",
    "SegmentInput", "SegmentOutput", "fuse_arm", "fuse_segment", "angular_acceleration", "compensate",
    "lever_acceleration",
]
