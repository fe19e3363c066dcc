"""Orientation of one IMU: strapdown plus the paper's error-state Kalman filter.

Settings (:class:`~armtrack.fusion.settings.FusionSettings`) are kept apart from the
coefficients derived from them here and from the filter state, which lives only inside the
kernel (:mod:`.kernel`).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from armtrack.errors import ArmtrackError
from armtrack.fusion.kernel import FLAG_RESET, eskf_run
from armtrack.fusion.settings import DEG, FusionSettings
from armtrack.quaternion import (
    quaternion_conjugate,
    quaternion_from_matrix,
    quaternion_from_rotation_vector,
    quaternion_multiply,
    rotation_vector_from_quaternion,
)


@dataclass
class FusionResult:
    q: np.ndarray  # (n, 4) q_W<-S, scalar first
    bias: np.ndarray  # (n, 3) rad/s
    epsilon: np.ndarray  # (n,) m/s^2: |a| - g of the observation used
    innovation: np.ndarray  # (n, 3): tilt (2) and heading (rad) residuals, NaN where unused
    nis: np.ndarray  # (n,)
    flags: np.ndarray  # (n,) uint8, see kernel.FLAG_*
    attitude_var: np.ndarray  # (n, 3) rad^2, diagonal of the attitude error covariance


def initial_attitude(acc: np.ndarray, mag: np.ndarray | None) -> np.ndarray:
    """q_W<-S from mean specific force (up) and field (north), TRIAD; heading 0 without mag."""
    up = np.asarray(acc, float).mean(axis=0)
    up /= np.linalg.norm(up)
    if mag is not None:
        m = np.asarray(mag, float).mean(axis=0)
        east = np.cross(m, up)
    else:  # no heading information: take the sensor x axis, made horizontal, as east
        east = np.array([1.0, 0, 0]) - up[0] * up
        if np.linalg.norm(east) < 1e-6:
            east = np.array([0.0, 1, 0]) - up[1] * up
    east /= np.linalg.norm(east)
    north = np.cross(up, east)
    # R_W<-S has the world axes, in sensor coordinates, as its rows
    return quaternion_from_matrix(np.stack([east, north, up]))


def _field_reference(mag: np.ndarray, acc: np.ndarray) -> tuple[float, float]:
    """Median field norm and dip over the recording (the local field's reference).

    Every 10th sample is enough for a median and costs a tenth."""
    mag, acc = mag[::10], acc[::10]
    norm = np.linalg.norm(mag, axis=1)
    up = acc / np.linalg.norm(acc, axis=1, keepdims=True)
    dip = np.arcsin(np.clip(-(mag * up).sum(axis=1) / np.where(norm > 0, norm, 1), -1, 1))
    return float(np.median(norm)), float(np.median(dip))


def estimate_orientation(t_s, gyro, acc, mag=None, *, settings: FusionSettings | None = None,
                         acc_world_offset=None, acc_ok=None, mag_ok=None, gyro_saturated=None, q0=None,
                         smoother: bool = False) -> FusionResult:
    """Fuse one IMU: t_s (n,) s, gyro (n, 3) rad/s, acc (n, 3) m/s^2, mag (n, 3) T or None.

    acc_world_offset: (n, 3) m/s^2 world-frame acceleration to remove from the accelerometer
    (the elbow's, for the forearm). acc_ok / mag_ok: which samples may be observations
    (saturated ones may not). gyro_saturated: (n, 3) bool, clipped gyro axes (see
    FusionSettings.saturated_rate_sigma). q0: the initial attitude; default from the first samples.
    smoother: combine with a backward pass (:func:`smooth_orientation`); offline only.
    """
    s = settings or FusionSettings()
    args = (t_s, gyro, acc, mag, acc_world_offset, acc_ok, mag_ok, gyro_saturated)
    run = _smoothed if smoother else _forward
    pieces = [(0, len(t_s))] if q0 is not None else _pieces(np.asarray(t_s, float), s.reinit_gap_s)
    if len(pieces) == 1:
        return run(*args, s, q0)
    # after a long gap the attitude is unknown: each piece starts again from its first samples
    parts = [run(*(None if x is None else np.asarray(x)[a:b] for x in args), s, None) for a, b in pieces]
    joined = FusionResult(*(np.concatenate([getattr(p, f) for p in parts]) for f in FusionResult.__dataclass_fields__))
    joined.flags[[a for a, _ in pieces[1:]]] |= FLAG_RESET
    return joined


def _pieces(t: np.ndarray, gap_s: float) -> list[tuple[int, int]]:
    """Index ranges between sampling gaps longer than gap_s, each at least 2 samples long."""
    cuts = [0]
    for c in (np.flatnonzero(np.diff(t) > gap_s) + 1).tolist():
        if c - cuts[-1] >= 2 and len(t) - c >= 2:
            cuts.append(c)
    return list(zip(cuts, cuts[1:] + [len(t)]))


def _forward(t_s, gyro, acc, mag, acc_world_offset, acc_ok, mag_ok, gyro_sat, s: FusionSettings, q0) -> FusionResult:
    """One forward pass of the kernel over a piece without long gaps."""
    t = np.asarray(t_s, float)
    gyro = np.ascontiguousarray(gyro, float)
    acc = np.ascontiguousarray(acc, float)
    n = len(t)
    if n < 2 or gyro.shape != (n, 3) or acc.shape != (n, 3):
        raise ArmtrackError("fusion needs at least 2 samples of gyro and accelerometer, (n, 3) each")
    if not (np.diff(t) > 0).all():
        raise ArmtrackError("sample times must increase strictly (sort and de-duplicate them first)")
    use_mag = mag is not None
    mag_arr = np.ascontiguousarray(mag, float) if use_mag else np.zeros((n, 3))
    init = t < t[0] + s.init_window_s
    if q0 is None:
        q0 = initial_attitude(acc[init], mag_arr[init] if use_mag else None)
    field_norm, dip = _field_reference(mag_arr, acc) if use_mag else (1.0, 0.0)
    P0 = np.diag([(s.init_attitude_sigma_deg * DEG) ** 2] * 3 + [s.init_bias_sigma**2] * 3)
    out = FusionResult(np.empty((n, 4)), np.empty((n, 3)), np.empty(n), np.empty((n, 3)), np.empty(n),
                       np.empty(n, np.uint8), np.empty((n, 3)))
    eskf_run(
        t, gyro, acc, mag_arr,
        np.zeros((n, 3)) if acc_world_offset is None else np.ascontiguousarray(acc_world_offset, float),
        np.ones(n, np.bool_) if acc_ok is None else np.asarray(acc_ok, np.bool_),
        (np.ones(n, np.bool_) if mag_ok is None else np.asarray(mag_ok, np.bool_)) & use_mag,
        np.zeros((n, 3), np.bool_) if gyro_sat is None else np.ascontiguousarray(gyro_sat, np.bool_), s.saturated_rate_sigma**2,
        np.asarray(q0, float), np.zeros(3), P0,
        s.gyro_noise_density**2, s.bias_random_walk**2, s.gyro_scale_sigma**2,
        0.0 if not np.isfinite(s.bias_tau_s) else 1.0 / s.bias_tau_s,
        s.tilt_sigma**2, s.tilt_sigma_per_eps**2, s.acc_lowpass_tau_s, s.gravity, s.heading_sigma**2,
        field_norm, dip, s.field_norm_tol, s.dip_tol_deg * DEG, s.reinit_gap_s,
        out.q, out.bias, out.epsilon, out.innovation, out.nis, out.flags, out.attitude_var,
    )
    return out


def smooth_orientation(t_s, gyro, acc, mag=None, *, settings: FusionSettings | None = None,
                       acc_world_offset=None, acc_ok=None, mag_ok=None, gyro_saturated=None) -> FusionResult:
    """Offline forward-backward smoothing (see :func:`_smoothed`), gaps handled as forwards."""
    return estimate_orientation(t_s, gyro, acc, mag, settings=settings, acc_world_offset=acc_world_offset,
                                acc_ok=acc_ok, mag_ok=mag_ok, gyro_saturated=gyro_saturated, smoother=True)


def _smoothed(t_s, gyro, acc, mag, acc_world_offset, acc_ok, mag_ok, gyro_sat, settings: FusionSettings,
              q0) -> FusionResult:
    """The filter run forwards and backwards in time over one piece, the two attitudes
    combined sample by sample, weighted by their error variances (a two-filter smoother).
    fuse runs offline, so it can use the future.
    """
    rev = slice(None, None, -1)
    t = np.asarray(t_s, float)
    # The two passes are independent (the backward one starts from the last samples' own
    # attitude), so the backward pass runs on the other core: the kernel releases the GIL.
    with ThreadPoolExecutor(max_workers=1) as pool:
        backward = pool.submit(
            _forward,
            -t[rev], -np.asarray(gyro, float)[rev], np.asarray(acc, float)[rev],
            None if mag is None else np.asarray(mag, float)[rev],
            None if acc_world_offset is None else np.asarray(acc_world_offset)[rev],
            None if acc_ok is None else np.asarray(acc_ok)[rev],
            None if mag_ok is None else np.asarray(mag_ok)[rev],
            None if gyro_sat is None else np.asarray(gyro_sat)[rev],
            settings, None,
        )
        fwd = _forward(t_s, gyro, acc, mag, acc_world_offset, acc_ok, mag_ok, gyro_sat, settings, q0)
        bwd = backward.result()
    qb = bwd.q[rev]
    var_b = bwd.attitude_var[rev]
    # the error of the backward estimate relative to the forward one, in the sensor frame
    delta = rotation_vector_from_quaternion(quaternion_multiply(quaternion_conjugate(fwd.q), qb))
    weight = fwd.attitude_var / (fwd.attitude_var + var_b)
    q = quaternion_multiply(fwd.q, quaternion_from_rotation_vector(weight * delta))
    bias = (fwd.bias * var_b + (-bwd.bias[rev]) * fwd.attitude_var) / (fwd.attitude_var + var_b)
    return FusionResult(q, bias, fwd.epsilon, fwd.innovation, fwd.nis, fwd.flags,
                        fwd.attitude_var * var_b / (fwd.attitude_var + var_b))
