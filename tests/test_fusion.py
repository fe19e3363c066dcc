"""The strapdown integration and the error-state Kalman filter, against known truth."""

from __future__ import annotations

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
                             settings=FusionSettings(init_attitude_sigma_deg=90.0))
    assert abs(err_deg(wrong[None], truth[:1])[0] - 90) < 1e-9
    e = err_deg(r.q, truth)
    assert e[t > 10].max() < 1.0, e[t > 10].max()


def test_recovers_a_known_gyro_bias():
    sim = ideal("static+slow", 60, seed=3)
    t, gyro, acc, mag = _inputs(sim, "upper_arm")
    bias = np.array([0.5, -0.3, 0.2]) * DEG
    r = estimate_orientation(t, gyro + bias, acc, mag)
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


def test_kernel_matches_a_numpy_reference():
    """The numba kernel against a plain, matrix-by-matrix numpy implementation of the same filter."""
    sim = simulate(SimulationSettings(motion="slow", duration_s=4, seed=4, rate_hz=100, mag_rate_hz=100))
    t, gyro, acc, mag = _inputs(sim, "upper_arm", compensated=False)
    s = FusionSettings()
    r = estimate_orientation(t, gyro, acc, mag, settings=s)
    q_ref = _reference_filter(t, gyro, acc, mag, r.q[0], s)
    np.testing.assert_allclose(r.q, q_ref, atol=1e-9)


def _skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def _reference_filter(t, gyro, acc, mag, q_first, s: FusionSettings):
    from armtrack.fusion.filter import _field_reference
    from armtrack.quaternion import matrix_from_quaternion

    n = len(t)
    phi = rotation_increments(t, gyro)
    field, dip = _field_reference(mag, acc)
    P = np.diag([(s.init_attitude_sigma_deg * DEG) ** 2] * 3 + [s.init_bias_sigma**2] * 3)
    # sample 0: the kernel starts from q0 and updates at sample 0 too; start from its q0
    from armtrack.fusion.filter import initial_attitude

    init = t < t[0] + s.init_window_s
    q = initial_attitude(acc[init], mag[init])
    b = np.zeros(3)
    out = np.empty((n, 4))
    for k in range(n):
        if k:
            dt = t[k] - t[k - 1]
            q = quaternion_multiply(q, quaternion_from_rotation_vector(phi[k - 1] - b * dt))
            w = gyro[k] - b
            A = np.zeros((6, 6))
            A[:3, :3] = -_skew(w)
            A[:3, 3:] = -np.eye(3)
            F = np.eye(6) + A * dt
            Q = np.diag([s.gyro_noise_density**2] * 3 + [s.bias_random_walk**2] * 3) * dt
            Q[:3, :3] += np.eye(3) * (s.gyro_scale_sigma * np.linalg.norm(w) * dt) ** 2
            P = F @ P @ F.T + Q
        R = matrix_from_quaternion(q)
        g = R.T @ np.array([0, 0, 1.0])
        dx = np.zeros(6)
        an = np.linalg.norm(acc[k])
        eps = an - s.gravity
        var = s.tilt_sigma**2 + s.tilt_sigma_per_eps**2 * eps**2
        H = np.zeros((3, 6))
        H[:, :3] = _skew(g)
        res = acc[k] / an - g
        for row in range(3):  # sequential scalar updates, as the kernel does
            h = H[row]
            S = h @ P @ h + var
            K = P @ h / S
            dx = dx + K * (res[row] - h @ dx)
            I_KH = np.eye(6) - np.outer(K, h)
            P = I_KH @ P @ I_KH.T + var * np.outer(K, K)
        mw = R @ mag[k]
        d = np.arctan2(-mw[2], np.hypot(mw[0], mw[1]))
        mn = np.linalg.norm(mag[k])
        if abs(mn - field) <= s.field_norm_tol * field and abs(d - dip) <= s.dip_tol_deg * DEG:
            h = np.concatenate([g, np.zeros(3)])
            psi = np.arctan2(mw[0], mw[1])
            S = h @ P @ h + s.heading_sigma**2
            K = P @ h / S
            dx = dx + K * (psi - h @ dx)
            I_KH = np.eye(6) - np.outer(K, h)
            P = I_KH @ P @ I_KH.T + s.heading_sigma**2 * np.outer(K, K)
        q = quaternion_multiply(q, quaternion_from_rotation_vector(dx[:3]))
        q = q / np.linalg.norm(q)
        b = b + dx[3:]
        out[k] = q
    return out


def test_broad_excerpt_regression():
    """The bundled BROAD excerpt (real data, optical reference): a regression threshold.

    Measured when written: total RMSE 2.36 deg over the movement samples (VQF 2.1.2 online:
    1.32 deg on the same excerpt).
    """
    from armtrack.formats.mcap.reader import read_mcap
    from armtrack.metrics import evaluate_orientation
    from conftest import SAMPLE

    rec = read_mcap(SAMPLE, None)
    imu, mag = rec.topic("/forearm/imu"), rec.topic("/forearm/mag")
    gt, mv = rec.topic("/truth/forearm/orientation"), rec.topic("/truth/forearm/movement")
    r = estimate_orientation(imu.t / 1e9, imu["angular_velocity"], imu["linear_acceleration"],
                             mag["magnetic_field"], settings=FusionSettings.free_imu())
    moving = np.interp(gt.t, mv.t, mv["data"].astype(float)) > 0.5
    e = evaluate_orientation(imu.t, r.q, gt.t, gt["quaternion"], mask=moving)
    assert e.total_rmse_deg < 2.6, e
    assert e.inclination_rmse_deg < 1.6, e


def test_smoother_beats_the_forward_filter_after_a_wrong_start():
    """Backwards, the filter has already converged where the forward run still had not."""
    sim = ideal("slow", 30, seed=5, rate=100.0)
    t, gyro, acc, mag = _inputs(sim, "upper_arm")
    gyro = gyro + np.array([0.5, -0.4, 0.3]) * DEG  # a bias the forward pass must learn first
    truth = sim.truth.sensors["upper_arm"].orientation
    fwd = estimate_orientation(t, gyro, acc, mag)
    smooth = estimate_orientation(t, gyro, acc, mag, smoother=True)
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
    r = estimate_orientation(t[keep], gyro[keep], acc[keep], mag[keep])
    e = err_deg(r.q, truth[keep])
    after = t[keep] >= 15
    assert (r.flags[after][0] & 16) != 0  # FLAG_RESET on the first sample after the gap
    assert e[after][:10].max() < 3.0, e[after][:10].max()  # within 0.1 s of the gap
    # a single long step across the gap would have been far off
    assert err_deg(truth[keep][after][:1], truth[keep][~after][-1:])[0] > 5
