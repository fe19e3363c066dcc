"""The strapdown integration and the error-state Kalman filter, against known truth."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from armtrack.fusion.filter import estimate_orientation
from armtrack.fusion.settings import FusionSettings
from armtrack.fusion.lever_arm import angular_acceleration, compensate
from armtrack.quaternion import (
    quaternion_conjugate,
    quaternion_from_rotation_vector,
    quaternion_multiply,
    quaternion_rotate,
    rotation_angle,
)
from armtrack.simulation.simulator import SimulationSettings, simulate
from armtrack.fusion.strapdown import rotation_increments

DEG = np.pi / 180
#: the simulator's gyro samples are exact, instantaneous rates
SIM = FusionSettings(gyro_sampling="instant")


def err_deg(q, q_true):
    return np.degrees(rotation_angle(quaternion_multiply(q, quaternion_conjugate(q_true))))


def ideal(motion, seconds, seed=0, rate=200.0):
    return simulate(SimulationSettings(motion=motion, duration_s=seconds, seed=seed, rate_hz=rate,
                                       mag_rate_hz=rate, sensor_errors=False))


def integrate(q0, phi):
    q = np.empty((len(phi) + 1, 4))
    q[0] = q0
    dq = quaternion_from_rotation_vector(phi)
    for k in range(len(phi)):
        q[k + 1] = quaternion_multiply(q[k], dq[k])
    return q


def test_three_sample_beats_single_sample():
    """On fast arm motion (non-commuting rotations), at 100 Hz, over 60 s."""
    sim = ideal("fast", 60, seed=1, rate=100.0)
    s = sim.truth.sensors["forearm"]
    t = sim.truth.t_ns / 1e9
    errors = {}
    for method in ("single_sample", "three_sample"):
        q = integrate(s.orientation[0], rotation_increments(t, s.angular_velocity, method))
        errors[method] = err_deg(q, s.orientation).max()
    assert errors["three_sample"] < 0.05
    assert errors["three_sample"] < errors["single_sample"] / 20, errors


def _inputs(sim, segment, compensated=True):
    rec = sim.recordings[segment]
    t = rec.t_ns / 1e9
    acc = rec.accel
    if compensated and segment == "upper_arm":
        acc = compensate(acc, rec.gyro, angular_acceleration(t, rec.gyro), sim.settings.geometry.upper_sensor)
    return t, rec.gyro, acc, rec.mag


def test_converges_from_a_90_degree_wrong_start():
    sim = ideal("static+slow", 30, seed=2)
    t, gyro, acc, mag = _inputs(sim, "upper_arm")
    truth = sim.truth.sensors["upper_arm"].orientation
    wrong = quaternion_multiply(truth[0], quaternion_from_rotation_vector(np.array([90 * DEG, 0, 0])))
    r = estimate_orientation(t, gyro, acc, mag, q0=wrong,
                             settings=FusionSettings(init_attitude_sigma_deg=90.0, gyro_sampling="instant"))
    assert abs(err_deg(wrong[None], truth[:1])[0] - 90) < 1e-9
    e = err_deg(r.q, truth)
    assert e[t > 10].max() < 1.0, e[t > 10].max()


def test_recovers_a_known_gyro_bias():
    sim = ideal("static+slow", 60, seed=3)
    t, gyro, acc, mag = _inputs(sim, "upper_arm")
    bias = np.array([0.5, -0.3, 0.2]) * DEG
    r = estimate_orientation(t, gyro + bias, acc, mag, settings=SIM)
    np.testing.assert_allclose(r.bias[-1], bias, atol=0.03 * DEG)
    assert err_deg(r.q, sim.truth.sensors["upper_arm"].orientation)[t > 10].max() < 1.0


def test_compensation_with_ideal_sensors_removes_the_motion_acceleration():
    sim = ideal("fast", 60, seed=1)
    rec = sim.recordings["upper_arm"]
    t = rec.t_ns / 1e9
    truth = sim.truth.sensors["upper_arm"]
    ok = ~rec.saturated
    raw_eps = np.abs(np.linalg.norm(rec.accel, axis=1) - 9.80665)
    # noise-free rates allow a short derivative window (see armtrack.fusion.lever_arm)
    w_dot = angular_acceleration(t, rec.gyro, window_s=0.03, polyorder=3)
    acc = compensate(rec.accel, rec.gyro, w_dot, sim.settings.geometry.upper_sensor)
    eps = np.abs(np.linalg.norm(acc, axis=1) - 9.80665)
    inner = ok & (t > 0.1) & (t < t[-1] - 0.1)  # the derivative's window needs neighbours
    assert raw_eps[inner].max() / 9.80665 > 0.5
    assert eps[inner].max() / 9.80665 <= 1e-3, eps[inner].max() / 9.80665
    # and the compensated specific force is gravity in the sensor frame
    g_s = quaternion_rotate(quaternion_conjugate(truth.orientation), np.array([0, 0, 9.80665]))
    assert np.abs(acc - g_s)[inner].max() < 2e-3 * 9.80665  # m/s^2, per axis


@pytest.mark.parametrize("heading_steers_bias, tilt_coupling", [(True, False), (False, False), (True, True),
                                                                (False, True)])
def test_kernel_matches_a_numpy_reference(heading_steers_bias, tilt_coupling):
    """The numba kernels against a plain, matrix-by-matrix numpy implementation of the same filter:
    forwards with rest, the magnetometer's delay and the online disturbance detector (the heading's
    update optimal, or turning the heading alone; its residual's Jacobian the vertical, or taken
    by finite differences of the heading itself), and the Rauch-Tung-Striebel pass backwards
    (textbook form, with the inverse)."""
    import smoother_reference as F

    sim = simulate(SimulationSettings(motion="static+slow", duration_s=6, seed=4, rate_hz=100, mag_rate_hz=100,
                                      disturbance_rate_per_s=0.3, disturbance_s=1.0))
    t, gyro, acc, mag = _inputs(sim, "upper_arm", compensated=False)
    s = FusionSettings(gyro_sampling="instant", mag_delay_s=0.01, field_norm_tol=0.05, mag_settle_max_s=0.5,
                       heading_steers_bias=heading_steers_bias, heading_tilt_coupling=tilt_coupling)
    x = F.inputs(t, gyro, acc, mag)
    fwd, field, p_store, c = F.forward_online(x, s.mag_delay_s, s)
    ref = _reference_forward(t, gyro, acc, mag, s, c)
    np.testing.assert_allclose(fwd.q, ref["q"], atol=1e-9)
    np.testing.assert_allclose(fwd.bias, ref["b"], atol=1e-12)
    np.testing.assert_array_equal(fwd.flags, ref["flags"])
    assert (fwd.flags & 32).any() and (fwd.flags & 2).any() and (fwd.flags & 4).any()  # rest, used, gated
    q_s, b_s = np.empty_like(fwd.q), np.empty_like(fwd.bias)
    from armtrack.fusion.rts import rts_backward

    rts_backward(x["t"], x["gyro"], x["sat"], fwd.q, fwd.bias, p_store, c, q_s, b_s)
    q_ref, b_ref = _reference_rts(t, gyro, ref, s)
    np.testing.assert_allclose(q_s, q_ref, atol=1e-6)  # P kept as float32 for the pass backwards
    np.testing.assert_allclose(b_s, b_ref, atol=1e-9)


def test_kernel_matches_a_numpy_reference_for_an_arm_segment_without_lever_arms():
    """FusionSettings.free_arm in the kernel against the numpy reference: the low-pass turned with
    the corrections, the tilt noise as a density that grows with the rate, the gyro's scale error
    correlated over a movement, the bias read from the mean rate since the sensor became still."""
    import smoother_reference as F
    from armtrack.fusion.coefficients import NO_FIELD, coefficients

    sim = simulate(SimulationSettings(motion="static+fast", duration_s=4, seed=2, rate_hz=100))
    t, gyro, acc, _ = _inputs(sim, "forearm", compensated=False)
    s = replace(FusionSettings.free_arm(), gyro_sampling="instant")
    c = coefficients(s, NO_FIELD, False, float(np.median(np.diff(t))))
    assert c.tilt_var_per_rate > 0 and c.rest_mean and c.acc_lp_strapdown
    fwd = F.run_kernel(F.inputs(t, gyro, acc), c, s)
    ref = _reference_forward(t, gyro, acc, None, s, c)
    np.testing.assert_allclose(fwd.q, ref["q"], atol=1e-9)
    np.testing.assert_allclose(fwd.bias, ref["b"], atol=1e-12)
    np.testing.assert_array_equal(fwd.flags, ref["flags"])
    assert (fwd.flags & 32).any()  # the rest was found


def test_correlated_noise_is_its_white_equivalent_per_sample():
    """A noise correlated over tau (tilt, the gyro's scale error, a clipped rate) weighs each
    sample as sigma^2 2 tau / dt: the same information per second at every rate."""
    from armtrack.fusion.coefficients import NO_FIELD, coefficients

    s = FusionSettings.free_arm()
    for dt in (1 / 40, 1 / 100, 1 / 200):
        c = coefficients(s, NO_FIELD, True, dt)
        assert np.isclose(c.tilt_var, s.tilt_sigma**2 * 2 * s.tilt_tau_s / dt)
        assert np.isclose(c.scale_var, s.gyro_scale_sigma**2 * 2 * s.gyro_scale_tau_s / dt)
        assert np.isclose(c.sat_rate_var, s.saturated_rate_sigma**2 * 2 * s.saturated_rate_tau_s / dt)
        # the low-pass errs by |w| r / (tau g): for 1 rad/s, 0.5 m and 2 s, 1.46 deg
        assert np.isclose(np.sqrt(c.tilt_var_per_rate * dt / (2 * s.tilt_tau_s)),
                          s.motion_lever_m / (s.acc_lowpass_tau_s * s.gravity))
    # the hand-held and compensated settings keep each sample's noise as they were
    for s in (FusionSettings(), FusionSettings.free_imu()):
        c = coefficients(s, NO_FIELD, True, 0.01)
        assert (c.tilt_var, c.scale_var, c.tilt_var_per_rate, c.rest_mean) == (s.tilt_sigma**2,
                                                                                s.gyro_scale_sigma**2, 0.0, False)


def _skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def _transition(w, dt, s: FusionSettings, c):
    A = np.zeros((6, 6))
    A[:3, :3] = -_skew(w)
    A[:3, 3:] = -np.eye(3)
    Q = np.diag([s.gyro_noise_density**2] * 3 + [s.bias_random_walk**2] * 3) * dt
    Q[:3, :3] += np.eye(3) * c.scale_var * (np.linalg.norm(w) * dt) ** 2
    return np.eye(6) + A * dt, Q


def _scalar(P, dx, h, z, r, heading_only=False, vertical=None):
    S = h @ P @ h + r
    K = P @ h / S
    if heading_only:  # the Schmidt update: the gain projected on the vertical, none for the bias
        v = h[:3] if vertical is None else vertical
        K = np.concatenate([v * (v @ K[:3]), np.zeros(3)])
    dx = dx + K * (z - h @ dx)
    I_KH = np.eye(6) - np.outer(K, h)
    return I_KH @ P @ I_KH.T + r * np.outer(K, K), dx


def _heading_jacobian(R, m, eps=1e-6):
    """d residual / d dtheta by central differences: the residual is the heading of R m, and the
    estimate's error dtheta turns the field the other way (R exp(-dtheta) reads what R m would)."""
    from armtrack.quaternion import matrix_from_quaternion

    def psi(v):
        mw = R @ matrix_from_quaternion(quaternion_from_rotation_vector(v)) @ m
        return np.arctan2(mw[0], mw[1])

    return np.array([-(psi(eps * e) - psi(-eps * e)) / (2 * eps) for e in np.eye(3)])


def _reference_forward(t, gyro, acc, mag, s: FusionSettings, c):
    """The forward filter as written in the docs, one matrix at a time (a low-pass of the specific
    force only in the frame the gyro integrates; mag None: 6-axis)."""
    from armtrack.fusion.filter import initial_attitude
    from armtrack.quaternion import matrix_from_quaternion

    assert s.acc_lowpass_tau_s == 0 or (s.acc_lowpass_frame == "strapdown" and mag is None)
    n = len(t)
    phi = rotation_increments(t, gyro, "three_sample")
    P = np.diag([(s.init_attitude_sigma_deg * DEG) ** 2] * 3 + [s.init_bias_sigma**2] * 3)
    init = t < t[0] + s.init_window_s
    q, b = initial_attitude(acc[init], None if mag is None else mag[init]), np.zeros(3)
    ref_norm, ref_dip = c.field_norm, c.sin_dip  # the dip as its sine, its gate dip_tol cos(dip)
    inside_s, disturbed_s = s.mag_settle_s, 0.0
    w_lp, a_lp, still = gyro[0].copy(), acc[0].copy(), 0.0
    w_still, low = np.zeros(3), None  # the mean rate while still; the low-pass of the specific force
    out = {"q": np.empty((n, 4)), "b": np.empty((n, 3)), "flags": np.zeros(n, np.uint8), "P": [], "Pp": [],
           "F": [], "qp": [], "bp": []}
    for k in range(n):
        dt = t[k] - t[k - 1] if k else 0.0
        if k:
            F, Q = _transition(gyro[k] - b, dt, s, c)
            q = quaternion_multiply(q, quaternion_from_rotation_vector(phi[k - 1] - b * dt))
            P = F @ P @ F.T + Q
            out["F"].append(F)
            out["Pp"].append(P.copy())
            out["qp"].append(q.copy())
            out["bp"].append(b.copy())
        dx = np.zeros(6)
        alpha = dt / (s.rest_window_s / 3 + dt)
        w_lp += alpha * (gyro[k] - w_lp)
        a_lp += alpha * (acc[k] - a_lp)
        calm = (np.linalg.norm(w_lp) < s.rest_rate and np.linalg.norm(gyro[k] - w_lp) < c.rest_rate_spread
                and np.linalg.norm(acc[k] - a_lp) < s.rest_acc_spread)
        still = still + dt if calm else 0.0
        if calm and still > 0:
            w_still += (gyro[k] - w_still) * dt / still
        if still >= s.rest_window_s:
            z = w_still if s.rest_mean else gyro[k]
            for i in range(3):
                P, dx = _scalar(P, dx, np.eye(6)[3 + i], z[i] - b[i], c.rest_var)
            out["flags"][k] |= 32
        R = matrix_from_quaternion(q)
        g = R.T @ np.array([0, 0, 1.0])
        a = acc[k]
        if s.acc_lowpass_tau_s > 0:
            low = R @ a if low is None else low + dt / (s.acc_lowpass_tau_s + dt) * (R @ a - low)
            a = R.T @ low
        r = a / np.linalg.norm(a) - g
        t1 = np.cross(g, [1.0, 0, 0] if abs(g[0]) < 0.8 else [0, 1.0, 0])
        t1 /= np.linalg.norm(t1)
        var = (c.tilt_var + c.tilt_var_per_eps * (np.linalg.norm(a) - s.gravity) ** 2
               + c.tilt_var_per_rate * np.sum((gyro[k] - b) ** 2))
        for tv in (t1, np.cross(g, t1)):  # the residual's two components normal to g
            P, dx = _scalar(P, dx, np.concatenate([tv @ _skew(g), np.zeros(3)]), tv @ r, var)
        out["flags"][k] |= 1
        if mag is None:
            if low is not None:  # the correction turns the low-pass with the attitude (to first order)
                low = low + np.cross(R @ dx[:3], low)
            q = quaternion_multiply(q, np.concatenate([[1.0], dx[:3] / 2]))
            q /= np.linalg.norm(q)
            b = b + dx[3:]
            out["q"][k], out["b"][k] = q, b
            out["P"].append(P.copy())
            continue
        w = gyro[k] - b
        m = mag[k] - s.mag_delay_s * np.cross(w, mag[k]) + 0.5 * s.mag_delay_s**2 * np.cross(w, np.cross(w, mag[k]))
        mw = R @ m
        mn = np.linalg.norm(m)
        d = -mw[2] / mn
        inside = abs(mn - ref_norm) <= s.field_norm_tol * ref_norm and abs(d - ref_dip) <= c.dip_tol * np.sqrt(1 - ref_dip**2)
        settle = min(max(disturbed_s, s.mag_settle_s), s.mag_settle_max_s)
        if inside:
            inside_s += dt
            if inside_s >= settle:
                disturbed_s = 0.0
                alpha = dt / (s.field_ref_tau_s + dt)
                ref_norm += alpha * (mn - ref_norm)
                ref_dip += alpha * (d - ref_dip)
        else:
            inside_s, disturbed_s = 0.0, disturbed_s + dt
        if inside and inside_s >= settle:
            h = _heading_jacobian(R, m) if s.heading_tilt_coupling else g
            P, dx = _scalar(P, dx, np.concatenate([h, np.zeros(3)]), np.arctan2(mw[0], mw[1]), s.heading_sigma**2,
                           heading_only=not s.heading_steers_bias, vertical=g)
            out["flags"][k] |= 2
        else:
            out["flags"][k] |= 4
        q = quaternion_multiply(q, np.concatenate([[1.0], dx[:3] / 2]))
        q /= np.linalg.norm(q)
        b = b + dx[3:]
        out["q"][k], out["b"][k] = q, b
        out["P"].append(P.copy())
    return out


def _reference_rts(t, gyro, fwd, s: FusionSettings):
    """x_s(k) = x(k|k) (+) P(k|k) F^T P(k+1|k)^-1 (x_s(k+1) (-) x(k+1|k)), with matrices."""
    from armtrack.quaternion import rotation_vector_from_quaternion

    n = len(t)
    q_s, b_s = fwd["q"].copy(), fwd["b"].copy()
    for k in range(n - 2, -1, -1):
        G = fwd["P"][k] @ fwd["F"][k].T @ np.linalg.inv(fwd["Pp"][k])
        e = np.concatenate([rotation_vector_from_quaternion(quaternion_multiply(
            quaternion_conjugate(fwd["qp"][k]), q_s[k + 1])), b_s[k + 1] - fwd["bp"][k]])
        d = G @ e
        q_s[k] = quaternion_multiply(fwd["q"][k], quaternion_from_rotation_vector(d[:3]))
        b_s[k] = fwd["b"][k] + d[3:]
    return q_s, b_s


def test_broad_excerpt_regression():
    """The bundled BROAD excerpt (real data, optical reference): regression thresholds.

    Measured when written (issue 13): total RMSE 1.39 deg forward, 1.14 deg smoothed, over the
    movement samples (VQF 2.1.2 on the same excerpt: 1.32 online, 1.40 offline).
    """
    from armtrack.formats.mcap.reader import read_mcap
    from armtrack.metrics import evaluate_orientation
    from conftest import SAMPLE

    rec = read_mcap(SAMPLE, None)
    imu, mag = rec.topic("/forearm/imu"), rec.topic("/forearm/mag")
    gt, mv = rec.topic("/truth/forearm/orientation"), rec.topic("/truth/forearm/movement")
    moving = np.interp(gt.t, mv.t, mv["data"].astype(float)) > 0.5
    errors = {}
    for smoother in (False, True):
        r = estimate_orientation(imu.t / 1e9, imu["angular_velocity"], imu["linear_acceleration"],
                                 mag["magnetic_field"], settings=FusionSettings.free_imu(), smoother=smoother)
        errors[smoother] = evaluate_orientation(imu.t, r.q, gt.t, gt["quaternion"], mask=moving)
    assert errors[False].total_rmse_deg < 1.5, errors
    assert errors[False].inclination_rmse_deg < 1.0, errors
    assert errors[True].total_rmse_deg < 1.25, errors
    assert errors[True].total_rmse_deg <= errors[False].total_rmse_deg


def test_smoother_beats_the_forward_filter_after_a_wrong_start():
    """Backwards, the filter has already converged where the forward run still had not."""
    sim = ideal("slow", 30, seed=5, rate=100.0)
    t, gyro, acc, mag = _inputs(sim, "upper_arm")
    gyro = gyro + np.array([0.5, -0.4, 0.3]) * DEG  # a bias the forward pass must learn first
    truth = sim.truth.sensors["upper_arm"].orientation
    fwd = estimate_orientation(t, gyro, acc, mag, settings=SIM)
    smooth = estimate_orientation(t, gyro, acc, mag, settings=SIM, smoother=True)
    e_f, e_s = err_deg(fwd.q, truth), err_deg(smooth.q, truth)
    assert np.sqrt(np.mean(e_s**2)) < np.sqrt(np.mean(e_f**2))
    assert e_s[t < 2].max() < e_f[t < 2].max()


def test_observation_tilt_error_with_and_without_compensation():
    """The paper's point: the raw accelerometer implies a badly wrong tilt during fast motion,
    the compensated one does not (ideal sensors; measured: raw peak > 20 deg)."""
    from armtrack.metrics import observation_tilt_error

    sim = ideal("fast", 60, seed=1)
    rec = sim.recordings["upper_arm"]
    t = rec.t_ns / 1e9
    q = sim.truth.sensors["upper_arm"].orientation
    ok = ~rec.saturated & (t > 0.1) & (t < t[-1] - 0.1)
    raw = np.degrees(observation_tilt_error(rec.accel, q))[ok]
    acc = compensate(rec.accel, rec.gyro, angular_acceleration(t, rec.gyro, 0.03, 3),
                     sim.settings.geometry.upper_sensor)
    comp = np.degrees(observation_tilt_error(acc, q))[ok]
    assert raw.max() > 20
    assert comp.max() < 0.5


def test_reinitialises_after_a_long_gap():
    """5 s without samples while the arm moves: the piece after the gap starts afresh."""
    sim = ideal("slow+static", 30, seed=6, rate=100.0)
    t, gyro, acc, mag = _inputs(sim, "upper_arm", compensated=False)
    truth = sim.truth.sensors["upper_arm"].orientation
    keep = (t < 10) | (t >= 15)  # the slow motion runs on through the gap
    r = estimate_orientation(t[keep], gyro[keep], acc[keep], mag[keep], settings=SIM)
    e = err_deg(r.q, truth[keep])
    after = t[keep] >= 15
    assert (r.flags[after][0] & 16) != 0  # FLAG_RESET on the first sample after the gap
    assert e[after][:10].max() < 3.0, e[after][:10].max()  # within 0.1 s of the gap
    # a single long step across the gap would have been far off
    assert err_deg(truth[keep][after][:1], truth[keep][~after][-1:])[0] > 5


def _calibrated_segment(sim, seg):
    """A simulated segment's inputs as fuse gives them with the truth calibration (the field at
    the IMU's times, a heading update at the IMU sample nearest each field sample)."""
    from armtrack.calibration.cal_json import apply_sensor
    from armtrack.fusion.arm import SegmentInput, interpolate_rows

    r, c = sim.recordings[seg], sim.calibration_truth["segments"][seg]
    mag = apply_sensor(r.mag, c["magnetometer"], "magnetometer")
    marks = np.zeros(len(r.t_ns), bool)
    marks[np.clip(np.searchsorted(r.t_ns, r.mag_t_ns), 0, len(r.t_ns) - 1)] = True
    return SegmentInput(r.t_ns / 1e9, apply_sensor(r.gyro, c["gyroscope"], "gyroscope"),
                        apply_sensor(r.accel, c["accelerometer"], "accelerometer"),
                        interpolate_rows(r.t_ns, r.mag_t_ns, mag), ~r.saturated, marks)


#: (motion, profile, rate Hz, seed): arm motions with large lever-arm accelerations, both profiles
BASELINE_CASES = [("swing", "paper", 100.0, 1), ("fast", "modern", 200.0, 2), ("swing+fast", "modern", 200.0, 4),
                  ("static+swing", "paper", 400.0, 3), ("fast", "paper", 100.0, 5)]


@pytest.mark.parametrize("motion, profile, rate, seed", BASELINE_CASES)
def test_the_uncompensated_baseline_stays_bounded(motion, profile, rate, seed):
    """Without lever-arm compensation (FusionSettings.uncompensated) the arm's segments err by a
    few degrees at most, as a plain IMU filter does, and compensation still does better.

    Measured when written (issue 23; docs/fusion.md, 240 cases: the simulator's ten motions at 100,
    200 and 400 Hz, both profiles, seeds 1-4, 60 s): uncompensated total RMSE at most 1.82 deg
    (upper arm) and 2.10 deg (forearm), VQF 9D on the same signals 1.44 / 1.37 deg; before, with
    the compensated arm's per-sample tilt, up to 112 / 125 deg (swing+fast, modern, seed 4:
    105 deg on the upper arm).
    """
    from armtrack.fusion.arm import fuse_arm
    from armtrack.metrics import evaluate_orientation

    sim = simulate(SimulationSettings(motion=motion, duration_s=30, rate_hz=rate, profile=profile, seed=seed))
    upper, fore = (_calibrated_segment(sim, seg) for seg in ("upper_arm", "forearm"))
    geometry = sim.settings.geometry
    on = dict(zip(("upper_arm", "forearm"), fuse_arm(upper, fore, geometry, SIM, compensated=True)))
    off = dict(zip(("upper_arm", "forearm"), fuse_arm(upper, fore, geometry, SIM, compensated=False)))
    for seg in ("upper_arm", "forearm"):
        truth = sim.truth.sensors[seg]
        e_on, e_off = (evaluate_orientation(truth.t_ns, out[seg].result.q, truth.t_ns, truth.orientation)
                       for out in (on, off))
        assert e_off.total_rmse_deg < 2.5, (seg, e_off)
        assert e_on.total_rmse_deg < e_off.total_rmse_deg, (seg, e_on, e_off)
        assert e_on.inclination_rmse_deg < e_off.inclination_rmse_deg / 2, (seg, e_on, e_off)


def test_rows_sampled_alike_are_the_rows_interpolation_gives():
    """A query on a run of the samples' own stamps takes those rows, to the bit of np.interp's;
    any other query is interpolated (ends held)."""
    from armtrack.fusion.arm import interpolate_rows

    rng = np.random.default_rng(3)
    t = np.cumsum(rng.integers(4_000_000, 6_000_000, 200)).astype(np.int64)
    values = rng.normal(size=(200, 4))
    reference = lambda q: np.stack([np.interp(q, t, values[:, i]) for i in range(4)], axis=1)  # noqa: E731
    for q in (t[17:150], t, t[:1], t[199:]):
        assert np.array_equal(interpolate_rows(q, t, values), reference(q))
    between = np.r_[t[0] - 5, t[10:20] + 1_000_000, t[-1] + 7]
    np.testing.assert_array_equal(interpolate_rows(between, t, values), reference(between))


def test_a_first_attitude_taken_in_motion_is_known_less_well():
    """The initial attitude is the mean specific force of its window: in motion it is tilted by
    about |epsilon| / g rad, which its variance gains (start_tilt_sigma_per_eps); at rest, or in
    the arm's settings (no start term), or from a q0 the caller gives, nothing changes."""
    from armtrack.fusion import FusionSettings
    from armtrack.fusion.coefficients import initial_covariance

    s = FusionSettings.free_imu()
    still = np.tile([0.0, 0.0, s.gravity], (60, 1))
    assert np.array_equal(initial_covariance(s, still), initial_covariance(s))
    moving = still + np.array([0.0, 0.0, 3.0])  # 3 m/s^2 of |epsilon| in every sample
    added = np.diag(initial_covariance(s, moving) - initial_covariance(s))
    np.testing.assert_allclose(added[:3], (3.0 / s.gravity) ** 2, rtol=1e-12)  # 17.5 deg, 1-sigma
    assert np.array_equal(added[3:], np.zeros(3))
    assert np.array_equal(initial_covariance(FusionSettings(), moving), initial_covariance(FusionSettings()))


@pytest.mark.parametrize("bias_deg, total_floor, bias_floor", [((6.0, 5.0, -6.0), 2.0, 1.0), ((-10.0, 8.0, 9.0), 2.8, 1.6)])
def test_a_raw_gyro_bias_of_several_deg_per_s_is_learned(bias_deg, total_floor, bias_floor):
    """An uncalibrated consumer gyro's zero-rate offset (several deg/s: beyond VQF's 2 deg/s clip)
    on the shipped BROAD excerpt: from 14 s on the orientation is as good as the gyro's own
    (measured: forward 1.61 / 2.31 deg total RMSE against 1.52 with no offset; the bias within
    0.6 / 1.3 deg/s at the end). A clip of the estimate at 3 deg/s, tried for starts in motion,
    broke exactly this (docs/fusion.md)."""
    from ros_bags import excerpt

    from armtrack.fusion import FusionSettings, estimate_orientation
    from armtrack.metrics import evaluate_orientation

    x = excerpt()
    late = (x["t"] - x["t"][0]) / 1e9 >= 14.0
    for smoother in (False, True):
        r = estimate_orientation(x["t"] / 1e9, x["gyro"] + np.radians(bias_deg), x["acc"], x["mag"],
                                 settings=FusionSettings.free_imu(), smoother=smoother)
        e = evaluate_orientation(x["t"][late], r.q[late], x["t"][late], x["truth"][late])
        assert e.total_rmse_deg <= total_floor, (smoother, e.total_rmse_deg)
        assert np.degrees(np.abs(r.bias[-1] - np.radians(bias_deg)).max()) <= bias_floor, smoother
