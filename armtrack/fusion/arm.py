"""Both arm segments fused, with or without lever-arm compensation (paper section 4.2).

The upper arm is fused first: its compensation needs only its own rates (eq. 11). The forearm
then uses the upper arm's attitude, rates and angular acceleration at its own sample times for
the elbow's acceleration (eqs. 13-15), which the filter removes with its own attitude.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armtrack.arm import ArmGeometry
from armtrack.fusion.arm_smoother import SmoothedArmStream, SmoothedSegmentStream
from armtrack.fusion.arm_stream import ArmStream, SegmentStream, StreamOutput, samples
from armtrack.fusion.block_store import MemoryStore
from armtrack.fusion.result import FusionResult
from armtrack.fusion.settings import FusionSettings


@dataclass
class SegmentInput:
    """One sensor module, SI, sensor frame: IMU samples, and the field at the same times."""

    t_s: np.ndarray
    gyro: np.ndarray
    acc: np.ndarray
    mag: np.ndarray | None = None
    acc_ok: np.ndarray | None = None
    mag_ok: np.ndarray | None = None
    gyro_saturated: np.ndarray | None = None  # (n, 3) bool, clipped gyro axes


@dataclass
class SegmentOutput:
    result: FusionResult
    epsilon_raw: np.ndarray  # (n,) m/s^2, |a| - g of the raw specific force
    specific_force: np.ndarray  # (n, 3) m/s^2, the accelerometer as given
    compensated: np.ndarray  # (n, 3) m/s^2, after compensation (the input when there was none)


def sample_places(t_new: np.ndarray, t: np.ndarray) -> slice | np.ndarray | None:
    """Where the stamps t_new (rising) are all stamps of t (rising): a slice where they are a run
    of them (two topics of one device), else their indices; None where some are not (sampled
    alike, an interpolation at them gives those samples)."""
    first = int(np.searchsorted(t, t_new[0])) if len(t_new) else 0
    if first + len(t_new) <= len(t) and np.array_equal(t[first:first + len(t_new)], t_new):
        return slice(first, first + len(t_new))
    places = np.searchsorted(t, t_new)
    if places[-1] < len(t) and np.array_equal(t[places], t_new):
        return places
    return None


def interpolate_rows(t_new, t, values):
    """Each column of ``values`` (n, k), sampled at ``t``, linearly interpolated at ``t_new``."""
    at = sample_places(t_new, t)
    if at is not None:
        return np.array(values[at], float)
    return np.stack([np.interp(t_new, t, values[:, i]) for i in range(values.shape[1])], axis=1)


def _rows(x: SegmentInput, elbow=None):
    return samples(x.t_s, x.gyro, x.acc, x.mag, x.acc_ok, x.mag_ok, x.gyro_saturated, elbow)


def _output(o: StreamOutput) -> SegmentOutput:
    return SegmentOutput(o.result, o.epsilon_raw, o.rows["acc"], o.compensated)


def fuse_segment(x: SegmentInput, settings: FusionSettings, r=None, elbow_world=None,
                 smoother: bool = False) -> SegmentOutput:
    """Fuse one segment; with ``r`` (sensor position, m) compensate its own lever arm.

    It is :class:`armtrack.fusion.arm_stream.SegmentStream` fed everything at once (smoothed:
    :class:`armtrack.fusion.arm_smoother.SmoothedSegmentStream`, its blocks in memory).
    """
    if not smoother:
        stream = SegmentStream(settings, r=r, has_mag=x.mag is not None, has_elbow=elbow_world is not None)
        return _output(StreamOutput.join([stream.push(_rows(x, elbow_world)), stream.finish()]))
    with MemoryStore() as store:
        smoothed = SmoothedSegmentStream(settings, store=store, r=r, has_mag=x.mag is not None,
                                         has_elbow=elbow_world is not None)
        smoothed.push(_rows(x, elbow_world))
        return _output(StreamOutput.join(list(smoothed.finish())))


def fuse_arm(upper: SegmentInput, forearm: SegmentInput, geometry: ArmGeometry, settings: FusionSettings,
             compensated: bool = True, smoother: bool = False) -> tuple[SegmentOutput, SegmentOutput]:
    """Upper arm, then forearm (compensated with the upper arm's estimates, where both have a
    field: :func:`armtrack.fusion.arm_stream.shares_heading`); ``compensated`` False: each on its
    own with :meth:`FusionSettings.uncompensated` of ``settings``.

    It is :class:`armtrack.fusion.arm_stream.ArmStream` fed everything at once (smoothed:
    :class:`armtrack.fusion.arm_smoother.SmoothedArmStream`, its blocks in memory).
    """
    if not compensated:
        off = settings.uncompensated()
        return fuse_segment(upper, off, smoother=smoother), fuse_segment(forearm, off, smoother=smoother)
    if not smoother:
        stream = ArmStream(geometry, settings, upper_mag=upper.mag is not None, forearm_mag=forearm.mag is not None)
        u1, f1 = stream.push(_rows(upper), _rows(forearm))
        u2, f2 = stream.finish()
        return _output(StreamOutput.join([u1, u2])), _output(StreamOutput.join([f1, f2]))
    with MemoryStore() as store:
        smoothed = SmoothedArmStream(geometry, settings, upper_mag=upper.mag is not None,
                                     forearm_mag=forearm.mag is not None, store=store)
        smoothed.push(_rows(upper), _rows(forearm))
        outs: dict[str, list[StreamOutput]] = {"upper_arm": [], "forearm": []}
        for seg, out in smoothed.finish():
            outs[seg].append(out)
    return _output(StreamOutput.join(outs["upper_arm"])), _output(StreamOutput.join(outs["forearm"]))
