"""The whole-recording smoother as it was before the block smoother (issue 24), frozen here as
the reference the block smoother is checked against: numpy over the whole recording at once,
with its own copies of the field's judgement (the mode, the disturbed intervals, the delay).

Only the kernels (forward, RTS) and the first attitude are shared with armtrack: the kernels'
pass over a whole recording is checked against a plain numpy filter in tests/test_fusion.py, the
first attitude against scipy's rotations in tests/test_first_attitude.py.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from armtrack.fusion.coefficients import NO_FIELD, coefficients
from armtrack.fusion.kernel import FLAG_MAG_USED, FLAG_RESET, eskf_forward, initial_state
from armtrack.fusion.lever_arm import angular_acceleration, compensate, elbow_acceleration_world
from armtrack.fusion.magnetic import DELAY_AFTER, DELAY_BEFORE, DELAY_MIN_POINTS, DELAY_MIN_RATE, DELAY_POINTS, LAGS
from armtrack.fusion.magnetic import FieldReference, field_of, undelay
from armtrack.fusion.first_attitude import first_attitude
from armtrack.fusion.result import FusionResult
from armtrack.fusion.rts import rts_backward
from armtrack.fusion.settings import DEG
from armtrack.quaternion import matrix_from_quaternion, quaternion_conjugate, quaternion_interpolate, quaternion_rotate

REFERENCE_WINDOW_S = 2.0


def _residuals(w, m, rows, dt):
    """|dm/dt + w(t - lag) x m| (lags, points): centred 5-sample means of w and m, m's slope."""
    def mean5(x, at):
        return sum(x[at + j] for j in (-2, -1, 0, 1, 2)) / 5
    ms = mean5(m, rows)  # (points, 3)
    dm = (m[rows + 2] + m[rows + 1] - m[rows - 1] - m[rows - 2]) / (6.0 * dt)
    wl = mean5(w, rows[None, :] - LAGS[:, None])  # (lags, points, 3)
    return np.linalg.norm(dm[None] + np.cross(wl, ms[None]), axis=2)


def _refine(cost, lags):
    i = np.argmin(cost, axis=0)
    cols = np.arange(cost.shape[1])
    inner = (i > 0) & (i < len(lags) - 1)
    ic = np.clip(i, 1, len(lags) - 2)
    a, b, c = cost[ic - 1, cols], cost[ic, cols], cost[ic + 1, cols]
    den = a - 2 * b + c
    off = np.where(inner & (den > 0), 0.5 * (a - c) / np.where(den > 0, den, 1.0), 0.0)
    return np.maximum(0.0, lags[i] + off)


def estimate_delay(t, gyro, mag):
    t = np.asarray(t, float)
    n = len(t)
    lo, hi = DELAY_BEFORE, n - DELAY_AFTER
    if hi - lo < DELAY_MIN_POINTS:
        return 0.0
    dt = float(np.median(np.diff(t)))
    w = np.asarray(gyro, float)
    m = np.asarray(mag, float)
    rows = lo + np.flatnonzero(np.linalg.norm(w[lo:hi], axis=1) > DELAY_MIN_RATE)
    if len(rows) < DELAY_MIN_POINTS:
        return 0.0
    rows = rows[np.linspace(0, len(rows) - 1, min(len(rows), DELAY_POINTS)).astype(np.int64)]
    residual = _residuals(w, m, rows, dt)
    r = residual / np.median(residual)
    cost = np.minimum(r * r, 9.0)
    return float(_refine(cost.sum(axis=1)[:, None], LAGS)[0]) * dt


def field_reference(norm, dip):
    ok = np.isfinite(norm) & (norm > 0) & np.isfinite(dip)
    norm_ok = norm[ok]
    if not len(norm_ok):
        return FieldReference(1.0, 0.0)
    median = float(np.median(norm_ok))
    edges = median * np.exp(np.arange(-0.6, 0.6, 0.005))
    counts, _ = np.histogram(norm_ok, edges)
    counts = np.convolve(counts, np.ones(5), "same")
    peak = 0.5 * (edges[np.argmax(counts)] + edges[np.argmax(counts) + 1])
    near = np.abs(norm_ok - peak) <= 0.03 * peak
    return FieldReference(float(np.median(norm_ok[near])), float(np.median(dip[ok][near])))


def disturbed(t_s, norm_dev, dip_dev, norm_tol, dip_tol, band, margin_s, island_s):
    t = np.asarray(t_s, float)
    n = len(t)
    ratio = np.maximum(norm_dev / norm_tol, dip_dev / dip_tol)
    ratio = np.where(np.isfinite(ratio), ratio, np.inf)
    outside = ratio > 1.0
    if not outside.any():
        return outside
    loose = ratio > band
    edges = np.diff(np.r_[0, loose.astype(np.int8), 0])
    run_start, run_end = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    seeded = np.add.reduceat(outside, run_start) > 0 if len(run_start) else np.zeros(0, bool)
    out = np.zeros(n, bool)
    starts, ends = run_start[seeded], run_end[seeded]
    starts = np.searchsorted(t, t[starts] - margin_s, side="left")
    ends = np.searchsorted(t, t[np.maximum(ends - 1, 0)] + margin_s, side="right")
    keep_s, keep_e = [int(starts[0])], [int(ends[0])]
    for s, e in zip(starts[1:].tolist(), ends[1:].tolist()):
        if t[min(s, n - 1)] - t[keep_e[-1] - 1] <= island_s:
            keep_e[-1] = max(keep_e[-1], e)
        else:
            keep_s.append(s)
            keep_e.append(e)
    for s, e in zip(keep_s, keep_e):
        out[s:e] = True
    return out


def _pieces(t, gap_s):
    cuts = [0]
    for c in (np.flatnonzero(np.diff(t) > gap_s) + 1).tolist():
        if c - cuts[-1] >= 2 and len(t) - c >= 2:
            cuts.append(c)
    return list(zip(cuts, cuts[1:] + [len(t)]))


def _run_kernel(x, mag, mag_ok, delay, c, s, q0):
    n = len(x["t"])
    P0 = np.diag([(s.init_attitude_sigma_deg * DEG) ** 2] * 3 + [s.init_bias_sigma**2] * 3)
    if q0 is None:
        init = x["t"] < x["t"][0] + s.init_window_s
        # the first attitude's own rule is tested apart (tests/test_first_attitude.py)
        q0 = first_attitude(x["t"], x["gyro"], x["acc"], mag, s.init_window_s, c.rest_rate_spread,
                            c.rest_acc_spread, c.average_samples)
        # taken in motion, the first attitude is tilted by about |epsilon| / g of its window's samples
        tilt = s.start_tilt_sigma_per_eps * (np.linalg.norm(x["acc"][init], axis=1) - s.gravity)
        P0[:3, :3] += np.eye(3) * np.mean(tilt**2)
    if mag is None:
        mag, mag_ok = np.zeros((n, 3)), np.zeros(n, np.bool_)
    out = FusionResult.empty(n)
    field = np.empty((n, 2))
    p_store = np.empty((n, 21), np.float32)
    state = initial_state(np.asarray(q0, float), np.zeros(3), P0, x["gyro"][0], x["acc"][0], c)
    eskf_forward(x["t"], x["gyro"], x["acc"], mag, np.atleast_1d(np.asarray(delay, float)), x["offset"], x["acc_ok"],
                 mag_ok, x["sat"], state, 0, c, out.q, out.bias, out.epsilon, out.innovation, out.nis, out.flags,
                 out.attitude_var, field, p_store)
    return out, field, p_store


def _smoothed(x, s, q0):
    dt = float(np.median(np.diff(x["t"])))
    if s.smoother_measured_gyro_noise:  # 1 s windows from the first sample, the quietest tenth
        w = max(8, int(round(1.0 / dt)))
        n = len(x["gyro"]) // w
        if n:
            d = np.diff(x["gyro"][:n * w].reshape(n, w, 3), axis=1)
            density = np.sqrt(np.quantile((d * d).mean(axis=(1, 2)) / 2.0, 0.1) * dt)
            s = replace(s, gyro_noise_density=min(s.gyro_noise_density, float(density)))
    if x["mag"] is None:
        c = coefficients(s, NO_FIELD, False, dt, smoother=True)
        fwd, _, p_store = _run_kernel(x, None, None, 0.0, c, s, q0)
        return _rts(x, fwd, p_store, c)
    delay = s.mag_delay_s if s.mag_delay_s is not None else estimate_delay(x["t"], x["gyro"], x["mag"])
    first = x["t"] < x["t"][0] + REFERENCE_WINDOW_S
    ref = field_reference(*field_of(undelay(x["gyro"][first], x["mag"][first], delay), x["acc"][first]))
    c = coefficients(s, ref, True, dt, True)
    fwd, field, p_store = _run_kernel(x, x["mag"], x["mag_ok"], delay, c, s, q0)
    seen = np.isfinite(field[:, 0])
    norm, dip = field[seen, 0], np.arcsin(np.clip(field[seen, 1], -1.0, 1.0))
    ref = field_reference(norm, dip)
    bad = np.zeros(len(x["t"]), bool)
    bad[seen] = disturbed(x["t"][seen], np.abs(norm - ref.norm) / ref.norm, np.abs(dip - ref.dip), s.field_norm_tol,
                          s.dip_tol_deg * DEG, s.disturbance_band, s.disturbance_margin_s, s.disturbance_island_s)
    if (bad & ((fwd.flags & FLAG_MAG_USED) > 0)).any():
        c = coefficients(s, ref, False, dt, smoother=True)
        fwd, _, p_store = _run_kernel(x, x["mag"], x["mag_ok"] & ~bad, delay, c, s, q0)
    return _rts(x, fwd, p_store, c)


def _rts(x, fwd, p_store, c):
    q_s, b_s = np.empty_like(fwd.q), np.empty_like(fwd.bias)
    rts_backward(x["t"], x["gyro"], x["sat"], fwd.q, fwd.bias, p_store, c, q_s, b_s)
    return FusionResult(q_s, b_s, fwd.epsilon, fwd.innovation, fwd.nis, fwd.flags, fwd.attitude_var)


def smooth(t_s, gyro, acc, mag=None, *, settings, acc_world_offset=None, acc_ok=None, mag_ok=None,
           gyro_saturated=None, q0=None) -> FusionResult:
    """estimate_orientation(..., smoother=True) as it was."""
    n = len(t_s)
    cols = {"t": np.ascontiguousarray(t_s, float), "gyro": np.ascontiguousarray(gyro, float),
            "acc": np.ascontiguousarray(acc, float), "mag": None if mag is None else np.ascontiguousarray(mag, float),
            "offset": np.zeros((0, 3)) if acc_world_offset is None else np.ascontiguousarray(acc_world_offset, float),
            "acc_ok": np.ones(n, bool) if acc_ok is None else np.ascontiguousarray(acc_ok, bool),
            "mag_ok": (np.ones(n, bool) if mag_ok is None else np.ascontiguousarray(mag_ok, bool)) & (mag is not None),
            "sat": np.zeros((n, 3), bool) if gyro_saturated is None else np.ascontiguousarray(gyro_saturated, bool)}
    pieces = [(0, n)] if q0 is not None else _pieces(cols["t"], settings.reinit_gap_s)
    parts = []
    for a, b in pieces:
        x = {k: (v if v is None or (k == "offset" and not len(v)) else v[a:b]) for k, v in cols.items()}
        parts.append(_smoothed(x, settings, q0))
    joined = FusionResult(*(np.concatenate([getattr(p, f) for p in parts]) for f in FusionResult.__dataclass_fields__))
    joined.flags[[a for a, _ in pieces[1:]]] |= FLAG_RESET
    return joined


def smooth_segment(x, settings, r=None, elbow_world=None):
    """fuse_segment(..., smoother=True) as it was: (result, epsilon_raw, compensated)."""
    acc = x.acc
    if r is not None:
        acc = compensate(acc, x.gyro, angular_acceleration(x.t_s, x.gyro), r)
    res = smooth(x.t_s, x.gyro, acc, x.mag, settings=settings, acc_world_offset=elbow_world, acc_ok=x.acc_ok,
                 mag_ok=x.mag_ok, gyro_saturated=x.gyro_saturated)
    if elbow_world is not None:
        acc = acc - quaternion_rotate(quaternion_conjugate(res.q), elbow_world)
    return res, np.linalg.norm(x.acc, axis=1) - settings.gravity, acc


def smooth_arm(upper, forearm, geometry, settings):
    """fuse_arm(..., compensated=True, smoother=True) as it was (both segments with a field)."""
    from armtrack.fusion.arm import interpolate_rows

    m_u = matrix_from_quaternion(np.asarray(geometry.upper_mount, float))
    m_f = matrix_from_quaternion(np.asarray(geometry.forearm_mount, float))
    up = smooth_segment(upper, settings, r=m_u.T @ np.asarray(geometry.upper_sensor, float))
    w1 = interpolate_rows(forearm.t_s, upper.t_s, upper.gyro - up[0].bias)
    w1_dot = angular_acceleration(forearm.t_s, w1)
    q1 = quaternion_interpolate(forearm.t_s, upper.t_s, up[0].q)
    r_elbow = m_u.T @ np.array([0.0, geometry.upper_arm_length, 0.0])
    elbow = elbow_acceleration_world(q1, w1, w1_dot, r_elbow)
    fore = smooth_segment(forearm, settings, r=m_f.T @ np.asarray(geometry.forearm_sensor, float), elbow_world=elbow)
    return up, fore


def inputs(t, gyro, acc, mag=None) -> dict:
    """A recording's columns as the passes above take them (no offset, every sample usable)."""
    n = len(t)
    return {"t": np.ascontiguousarray(t, float), "gyro": np.ascontiguousarray(gyro, float),
            "acc": np.ascontiguousarray(acc, float), "mag": None if mag is None else np.ascontiguousarray(mag, float),
            "offset": np.zeros((0, 3)), "acc_ok": np.ones(n, bool), "mag_ok": np.full(n, mag is not None),
            "sat": np.zeros((n, 3), bool)}


def forward_online(x: dict, delay, s):
    """One forward pass over the whole recording with the reference field of its first 2 s:
    (result, each sample's field norm and dip sine, P (n, 21) float32, the coefficients)."""
    dt = float(np.median(np.diff(x["t"])))
    first = x["t"] < x["t"][0] + REFERENCE_WINDOW_S
    ref = field_reference(*field_of(undelay(x["gyro"][first], x["mag"][first], delay), x["acc"][first]))
    c = coefficients(s, ref, True, dt)
    return _run_kernel(x, x["mag"], x["mag_ok"], delay, c, s, None) + (c,)


def run_kernel(x: dict, c, s):
    """One forward pass over the whole recording, without a field, with the coefficients c."""
    return _run_kernel(x, None, None, 0.0, c, s, None)[0]
