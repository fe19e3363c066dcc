"""Orientation of one IMU: strapdown plus the paper's error-state Kalman filter, forward or smoothed.

Settings (:class:`~armtrack.fusion.settings.FusionSettings`) are kept apart from the
coefficients derived from them here (:class:`~armtrack.fusion.ekf_steps.Coefficients`) and from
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
  both sides.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armtrack.errors import ArmtrackError
from armtrack.fusion import magnetic
from armtrack.fusion.coefficients import NO_FIELD, coefficients
from armtrack.fusion.ekf_steps import Coefficients
from armtrack.fusion.kernel import FLAG_MAG_USED, FLAG_RESET, eskf_forward, initial_state
from armtrack.fusion.observation import initial_attitude
from armtrack.fusion.result import FusionResult, concatenate_results
from armtrack.fusion.rts import rts_backward
from armtrack.fusion.settings import DEG, SAMPLING, FusionSettings
from armtrack.fusion.stream import REFERENCE_WINDOW_S, ForwardFilter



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
    args = (t_s, gyro, acc, mag, acc_world_offset, acc_ok, mag_ok, gyro_saturated)
    if not smoother:  # the forward filter is the stream's, fed everything at once
        x = _Inputs.of(*args)
        f = ForwardFilter(s, has_mag=x.mag is not None, acc_world_offset=len(x.acc_world_offset) > 0, q0=q0)
        head = f.push(x.t, x.gyro, x.acc, x.mag, acc_world_offset=x.acc_world_offset if len(x.acc_world_offset)
                      else None, acc_ok=x.acc_ok, mag_ok=x.mag_ok, gyro_saturated=x.gyro_sat)
        return concatenate_results([head, f.finish()])
    run = _smoothed
    pieces = [(0, len(t_s))] if q0 is not None else _pieces(np.asarray(t_s, float), s.reinit_gap_s)
    if len(pieces) == 1:
        return run(_Inputs.of(*args), s, q0)
    # after a long gap the attitude is unknown: each piece starts again from its first samples
    parts = [run(_Inputs.of(*(None if x is None else np.asarray(x)[a:b] for x in args)), s, None) for a, b in pieces]
    joined = FusionResult(*(np.concatenate([getattr(p, f) for p in parts]) for f in FusionResult.__dataclass_fields__))
    joined.flags[[a for a, _ in pieces[1:]]] |= FLAG_RESET
    return joined


def smooth_orientation(t_s, gyro, acc, mag=None, *, settings: FusionSettings | None = None,
                       acc_world_offset=None, acc_ok=None, mag_ok=None, gyro_saturated=None) -> FusionResult:
    """Offline: the Rauch-Tung-Striebel smoother over the recording (gaps handled as forwards)."""
    return estimate_orientation(t_s, gyro, acc, mag, settings=settings, acc_world_offset=acc_world_offset,
                                acc_ok=acc_ok, mag_ok=mag_ok, gyro_saturated=gyro_saturated, smoother=True)


@dataclass
class _Inputs:
    """One piece of a recording, checked and in the kernel's dtypes."""

    t: np.ndarray
    gyro: np.ndarray
    acc: np.ndarray
    mag: np.ndarray | None
    acc_world_offset: np.ndarray
    acc_ok: np.ndarray
    mag_ok: np.ndarray
    gyro_sat: np.ndarray

    @classmethod
    def of(cls, t_s, gyro, acc, mag, acc_world_offset, acc_ok, mag_ok, gyro_sat) -> "_Inputs":
        t = np.ascontiguousarray(t_s, float)
        gyro = np.ascontiguousarray(gyro, float)
        acc = np.ascontiguousarray(acc, float)
        n = len(t)
        if n < 2 or gyro.shape != (n, 3) or acc.shape != (n, 3):
            raise ArmtrackError("fusion needs at least 2 samples of gyro and accelerometer, (n, 3) each")
        if not (np.diff(t) > 0).all():
            raise ArmtrackError("sample times must increase strictly (sort and de-duplicate them first)")
        mag = None if mag is None else np.ascontiguousarray(mag, float)
        return cls(
            t, gyro, acc, mag,
            np.zeros((0, 3)) if acc_world_offset is None else np.ascontiguousarray(acc_world_offset, float),
            np.ones(n, np.bool_) if acc_ok is None else np.ascontiguousarray(acc_ok, np.bool_),
            (np.ones(n, np.bool_) if mag_ok is None else np.ascontiguousarray(mag_ok, np.bool_)) & (mag is not None),
            np.zeros((n, 3), np.bool_) if gyro_sat is None else np.ascontiguousarray(gyro_sat, np.bool_),
        )


def _pieces(t: np.ndarray, gap_s: float) -> list[tuple[int, int]]:
    """Index ranges between sampling gaps longer than gap_s, each at least 2 samples long."""
    cuts = [0]
    for c in (np.flatnonzero(np.diff(t) > gap_s) + 1).tolist():
        if c - cuts[-1] >= 2 and len(t) - c >= 2:
            cuts.append(c)
    return list(zip(cuts, cuts[1:] + [len(t)]))


def _run_kernel(x: _Inputs, mag: np.ndarray | None, mag_ok: np.ndarray | None, delay, c: Coefficients,
                s: FusionSettings, q0, store) -> tuple[FusionResult, np.ndarray, np.ndarray]:
    """One forward pass: its result, each field sample's norm and dip sine (n, 2), and P (n, 21).

    ``store``: False, or True for a new (n, 21) float32 array to keep P in (the RTS pass needs
    it: 84 bytes a sample), or such an array to reuse.
    """
    n = len(x.t)
    if q0 is None:
        init = x.t < x.t[0] + s.init_window_s
        q0 = initial_attitude(x.acc[init], mag[init] if mag is not None else None)
    if mag is None:
        mag, mag_ok = np.zeros((n, 3)), np.zeros(n, np.bool_)
    P0 = np.diag([(s.init_attitude_sigma_deg * DEG) ** 2] * 3 + [s.init_bias_sigma**2] * 3)
    out = FusionResult(np.empty((n, 4)), np.empty((n, 3)), np.empty(n), np.empty((n, 3)), np.empty(n),
                       np.empty(n, np.uint8), np.empty((n, 3)))
    field = np.empty((n if store is not False else 0, 2))
    if isinstance(store, np.ndarray):
        p_store = store
    else:
        p_store = np.empty((n if store else 0, 21), np.float32)
    state = initial_state(np.asarray(q0, float), np.zeros(3), P0, x.gyro[0], x.acc[0], c)
    eskf_forward(x.t, x.gyro, x.acc, mag, np.atleast_1d(np.asarray(delay, float)), x.acc_world_offset, x.acc_ok,
                 mag_ok, x.gyro_sat, state, 0, c,
                 out.q, out.bias, out.epsilon, out.innovation, out.nis, out.flags, out.attitude_var, field, p_store)
    return out, field, p_store


def _dt(t: np.ndarray) -> float:
    return float(np.median(np.diff(t)))


def _forward_online(x: _Inputs, delay, s: FusionSettings, q0, store: bool, smoother: bool = False):
    """A forward pass that takes its reference field from the first samples and learns it
    (``smoother``: with the smoother's heading noise)."""
    first = x.t < x.t[0] + REFERENCE_WINDOW_S
    ref = magnetic.field_reference(*magnetic.field_of(magnetic.undelay(x.gyro[first], x.mag[first], delay if
                                                                       np.ndim(delay) == 0 else delay[first]),
                                                      x.acc[first]))
    c = coefficients(s, ref, True, _dt(x.t), smoother)
    return _run_kernel(x, x.mag, x.mag_ok, delay, c, s, q0, store=store) + (c,)


def _smoothed(x: _Inputs, s: FusionSettings, q0) -> FusionResult:
    """Offline: forward with the disturbances judged over the whole recording, then RTS backward.

    The field of every sample, seen from the forward pass's inclination, is judged against the
    recording's mode; where the forward pass used a sample judged disturbed, it runs again
    without the disturbed samples. The RTS pass then smooths the forward pass whose decisions
    it was given.
    """
    dt = _dt(x.t)
    if x.mag is None:
        c = coefficients(s, NO_FIELD, False, dt, smoother=True)
        fwd, _, p_store = _run_kernel(x, None, None, 0.0, c, s, q0, store=True)
        return _rts(x, fwd, p_store, c)
    delay = s.mag_delay_s if s.mag_delay_s is not None else magnetic.estimate_delay(x.t, x.gyro, x.mag)
    fwd, field, p_store, c = _forward_online(x, delay, s, q0, store=True, smoother=True)
    seen = np.isfinite(field[:, 0])  # the samples with a field reading (the field may be slower)
    norm, dip = field[seen, 0], np.arcsin(np.clip(field[seen, 1], -1.0, 1.0))
    ref = magnetic.field_reference(norm, dip)
    bad = np.zeros(len(x.t), bool)
    bad[seen] = magnetic.disturbed(x.t[seen], np.abs(norm - ref.norm) / ref.norm, np.abs(dip - ref.dip),
                                   s.field_norm_tol, s.dip_tol_deg * DEG, s.disturbance_band, s.disturbance_margin_s,
                                   s.disturbance_island_s)
    if (bad & ((fwd.flags & FLAG_MAG_USED) > 0)).any():
        c = coefficients(s, ref, False, dt, smoother=True)
        fwd, _, p_store = _run_kernel(x, x.mag, x.mag_ok & ~bad, delay, c, s, q0, store=p_store)
    return _rts(x, fwd, p_store, c)


def _rts(x: _Inputs, fwd: FusionResult, p_store: np.ndarray, c: Coefficients) -> FusionResult:
    """The Rauch-Tung-Striebel pass over a forward pass that kept its covariances."""
    q_s, b_s = np.empty_like(fwd.q), np.empty_like(fwd.bias)
    rts_backward(x.t, x.gyro, x.gyro_sat, fwd.q, fwd.bias, p_store, c, q_s, b_s)
    return FusionResult(q_s, b_s, fwd.epsilon, fwd.innovation, fwd.nis, fwd.flags, fwd.attitude_var)
