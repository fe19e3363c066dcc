"""Orientation of one IMU: strapdown plus the paper's error-state Kalman filter, forward or smoothed.

Settings (:class:`~armtrack.fusion.settings.FusionSettings`) are kept apart from the
coefficients derived from them (:mod:`.coefficients`, :class:`~armtrack.fusion.ekf_steps.Coefficients`) and from
the filter state, which lives only inside the kernels (:mod:`.kernel` forwards, :mod:`.rts`
backwards).

- Forward (:func:`estimate_orientation`): causal. Each sample is used with what came before it:
  the magnetometer's delay estimated from the past, the reference field taken from the first
  samples and then learned, disturbances detected as they come, rest from a trailing window.
  It is :class:`armtrack.fusion.stream.ForwardFilter` fed the whole recording at once, which
  ``fuse`` feeds block by block, with the same result.
- Smoothed (``smoother=True``, :func:`smooth_orientation`): offline, with the whole recording
  known. A first forward pass gives the inclination; with it the reference field is the
  recording's mode, the disturbed intervals are found from both ends, and the delay from all
  of it; a second forward pass uses only the undisturbed field, and the Rauch-Tung-Striebel
  pass carries every sample's information back, so that the gyro bridges a disturbance from
  both sides. It is :class:`armtrack.fusion.smoother_stream.BlockSmoother` fed the whole
  recording at once, its blocks kept in memory; ``fuse --smoother`` feeds it block by block,
  its blocks on disk, with the same result.
"""

from __future__ import annotations

from armtrack.errors import ArmtrackError
from armtrack.fusion.block_store import MemoryStore
from armtrack.fusion.observation import initial_attitude
from armtrack.fusion.result import FusionResult, concatenate_results
from armtrack.fusion.settings import SAMPLING, FusionSettings
from armtrack.fusion.smoother_stream import BlockSmoother
from armtrack.fusion.stream import ForwardFilter

__all__ = ["FusionResult", "estimate_orientation", "initial_attitude", "smooth_orientation"]


def estimate_orientation(t_s, gyro, acc, mag=None, *, settings: FusionSettings | None = None,
                         acc_world_offset=None, acc_ok=None, mag_ok=None, gyro_saturated=None, q0=None,
                         smoother: bool = False) -> FusionResult:
    """Fuse one IMU: t_s (n,) s, gyro (n, 3) rad/s, acc (n, 3) m/s^2, mag (n, 3) any unit or None.

    acc_world_offset: (n, 3) m/s^2 world-frame acceleration to remove from the accelerometer
    (the elbow's, for the forearm). acc_ok / mag_ok: which samples may be observations
    (saturated ones may not). gyro_saturated: (n, 3) bool, clipped gyro axes (see
    FusionSettings.saturated_rate_sigma). q0: the initial attitude; default from the first samples.
    smoother: offline, the Rauch-Tung-Striebel smoother over the whole recording.
    """
    s = settings or FusionSettings()
    if s.gyro_sampling not in SAMPLING:
        raise ArmtrackError(f"gyro_sampling must be one of {', '.join(SAMPLING)}, not {s.gyro_sampling!r}")
    if len(t_s) < 2:
        raise ArmtrackError("fusion needs at least 2 samples of gyro and accelerometer, (n, 3) each")
    kw = dict(acc_world_offset=acc_world_offset, acc_ok=acc_ok, mag_ok=mag_ok, gyro_saturated=gyro_saturated)
    if not smoother:  # the forward filter is the stream's, fed everything at once
        f = ForwardFilter(s, has_mag=mag is not None, acc_world_offset=acc_world_offset is not None, q0=q0)
        return f.push(t_s, gyro, acc, mag, last=True, **kw)
    with MemoryStore() as store:
        smoothing = BlockSmoother(s, has_mag=mag is not None, store=store,
                                  acc_world_offset=acc_world_offset is not None, q0=q0)
        smoothing.push(t_s, gyro, acc, mag, **kw)
        return concatenate_results([result for _, result in smoothing.finish()])


def smooth_orientation(t_s, gyro, acc, mag=None, *, settings: FusionSettings | None = None,
                       acc_world_offset=None, acc_ok=None, mag_ok=None, gyro_saturated=None) -> FusionResult:
    """Offline: the Rauch-Tung-Striebel smoother over the recording (gaps handled as forwards)."""
    return estimate_orientation(t_s, gyro, acc, mag, settings=settings, acc_world_offset=acc_world_offset,
                                acc_ok=acc_ok, mag_ok=mag_ok, gyro_saturated=gyro_saturated, smoother=True)
