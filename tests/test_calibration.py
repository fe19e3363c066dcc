"""Calibration fits against the simulator's known sensor errors (paper profile, `calibration` motion).

The truth is ``truth_calibration.json``'s form. A fit that sees only |a| = g or |B| = const
cannot know the rotation part of a calibration matrix, so matrices are compared with the
symmetric polar factor of the true one (sqrt(A^T A)); the fitted gyro matrix maps into the
accelerometer's (symmetric) frame, so it is compared with R_a^T A_g, R_a the accelerometer's
rotation part. The simulated biases drift (bias random walk), so a bias is compared with the
turn-on bias plus the mean drift over the static samples the fit used.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import sqrtm

from armtrack.calibration.accelerometer import MG, distinct_directions, fit_accelerometer
from armtrack.calibration.cal_json import apply_sensor, validate_calibration
from armtrack.calibration.fit import CalibrationSettings, ModuleData, fit_module
from armtrack.device.profiles import profile
from armtrack.errors import ArmtrackError
from armtrack.calibration.allan import allan_deviation
from armtrack.calibration.magnetometer import coverage, fit_magnetometer, sphere_cells
from armtrack.simulation.simulator import SimulationSettings, simulate
from armtrack.calibration.static_intervals import StaticIntervals, static_intervals

SEEDS = (1, 2, 3, 4)
FIELD = 49.5e-6


def _polar(a):
    return np.real(sqrtm(np.asarray(a).T @ np.asarray(a)))


@pytest.fixture(scope="module")
def fits():
    """(sim, segment, recording, cal block, plots) for each seed and segment."""
    out = []
    for seed in SEEDS:
        sim = simulate(SimulationSettings(motion="calibration", seed=seed))
        for seg, rec in sim.recordings.items():
            data = ModuleData(rec.t_ns / 1e9, rec.gyro, rec.accel, rec.saturated, rec.mag_t_ns / 1e9, rec.mag)
            block, warnings, plots = fit_module(seg, data, CalibrationSettings(field_strength=FIELD))
            out.append((sim, seg, rec, block, plots))
    return out


def test_gyro_bias_within_1_5_times_the_cramer_rao_bound(fits):
    sigma = profile("paper").gyro.noise_density * np.sqrt(100.0)  # per sample at 100 Hz
    z = []
    for sim, seg, rec, block, plots in fits:
        used = plots["intervals"].mask(len(rec.t_ns))
        truth = np.array(sim.calibration_truth["segments"][seg]["gyroscope"]["bias"]) + rec.gyro_drift[used].mean(axis=0)
        crb = sigma / np.sqrt(used.sum())
        z += list((np.array(block["gyroscope"]["bias"]) - truth) / crb)
        # the standard error the fit reports is the bound, up to the noise estimate
        np.testing.assert_allclose(block["gyroscope"]["bias_std_error"], crb, rtol=0.1)
        np.testing.assert_allclose(block["gyroscope"]["noise_density"], profile("paper").gyro.noise_density, rtol=0.1)
    assert np.sqrt(np.mean(np.square(z))) <= 1.5


def test_accelerometer_scale_bias_and_misalignment(fits):
    scale, bias, mis = [], [], []
    for sim, seg, rec, block, plots in fits:
        truth = sim.calibration_truth["segments"][seg]["accelerometer"]
        used = plots["intervals"].mask(len(rec.t_ns))
        p_true = _polar(truth["matrix"])
        fitted = np.array(block["accelerometer"]["matrix"])
        scale.append(np.abs(np.diag(fitted) - np.diag(p_true)).max())
        mis.append(np.degrees(np.abs((fitted - p_true)[~np.eye(3, dtype=bool)]).max()))
        b_true = np.array(truth["bias"]) + rec.accel_drift[used].mean(axis=0)
        bias.append(np.abs(np.array(block["accelerometer"]["bias"]) - b_true).max() / MG)
        assert block["accelerometer"]["quality"]["rms_residual_mg"] < 1.0
    assert max(scale) <= 1e-3
    assert max(bias) <= 2.0
    assert max(mis) <= 0.1


def test_gyro_scale_and_misalignment_in_the_accelerometer_frame(fits):
    for sim, seg, rec, block, plots in fits:
        truth = sim.calibration_truth["segments"][seg]
        a_true = np.array(truth["accelerometer"]["matrix"])
        rotation = a_true @ np.linalg.inv(_polar(a_true))
        expected = rotation.T @ np.array(truth["gyroscope"]["matrix"])
        assert np.abs(np.array(block["gyroscope"]["matrix"]) - expected).max() < 5e-3
        fit = block["gyroscope"]["quality"]["matrix_fit"]
        assert fit["rms_error_deg"] < 0.3 < fit["rms_error_before_deg"]


def test_magnetometer_hard_and_soft_iron_and_norm_spread(fits):
    for sim, seg, rec, block, plots in fits:
        truth = sim.calibration_truth["segments"][seg]["magnetometer"]
        m = block["magnetometer"]
        assert np.abs(np.array(m["hard_iron"]) - truth["hard_iron"]).max() <= 0.5e-6
        p_true = _polar(truth["soft_iron"])
        assert np.linalg.norm(np.array(m["soft_iron_symmetric"]) - p_true) / np.linalg.norm(p_true) <= 0.01
        # aligned with the accelerometer by the dip: the true matrix seen from the accelerometer's frame
        a_acc = np.array(sim.calibration_truth["segments"][seg]["accelerometer"]["matrix"])
        in_acc_frame = (a_acc @ np.linalg.inv(_polar(a_acc))).T @ np.array(truth["soft_iron"])
        assert np.linalg.norm(np.array(m["soft_iron"]) - in_acc_frame) / np.linalg.norm(in_acc_frame) <= 0.01
        assert m["alignment"]["angle_deg"] > 0.2
        assert m["model"] == "full"
        assert 0 < max(m["hard_iron_std_error"]) < 0.1e-6
        q = m["quality"]
        assert q["norm_spread_beyond_noise_percent"] <= 0.5
        assert q["norm_spread_before_percent"] > 5 * q["norm_spread_percent"]
        assert abs(q["dip_mean_deg"] - 67.0) < 0.3 and q["dip_std_deg"] < q["dip_std_before_alignment_deg"]
        # the calibration applied to the noise-free field: its norm varies by <= 0.5 %
        s = sim.truth.sensors[seg]
        a_true = np.array(truth["soft_iron"])
        clean = apply_sensor(s.magnetic_field @ np.linalg.inv(a_true).T + truth["hard_iron"], m, "magnetometer")
        norm = np.linalg.norm(clean, axis=1)
        assert norm.std() / norm.mean() <= 0.005
        assert abs(norm.mean() - FIELD) / FIELD < 0.005


def test_magnetometer_models_and_auto_choice():
    rng = np.random.default_rng(5)
    d = rng.normal(size=(5000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    centre = np.array([3e-6, -8e-6, 12e-6])
    sphere = d * 45e-6 + centre + rng.normal(0, 0.2e-6, d.shape)
    fit = fit_magnetometer(sphere, "auto")
    assert fit.model == "sphere"
    np.testing.assert_allclose(fit.hard_iron, centre, atol=0.05e-6)
    assert abs(fit.radius - 45e-6) < 0.1e-6
    stretched = d * 45e-6 * [1.1, 1.0, 0.9] + centre + rng.normal(0, 0.2e-6, d.shape)
    assert fit_magnetometer(stretched, "auto").model == "diag"
    assert fit_magnetometer(stretched, "sphere").quality.norm_spread_percent > 3
    assert fit_magnetometer(stretched, "diag").quality.norm_spread_percent < 1


def test_magnetometer_gates_warn():
    rng = np.random.default_rng(6)
    d = rng.normal(size=(3000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    milli = fit_magnetometer(d * 0.45, "sphere")  # tesla mistaken for gauss * 1e4
    assert any("outside the Earth's" in w for w in milli.warnings)
    squashed = fit_magnetometer(d * 40e-6 * [1.0, 1.0, 0.5], "full")
    assert any("stretches one axis" in w for w in squashed.warnings)


def test_coverage_of_the_sphere():
    assert coverage(sphere_cells(100)) == 1.0
    rng = np.random.default_rng(7)
    d = rng.normal(size=(2000, 3))
    d[:, 2] = np.abs(d[:, 2])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    assert 0.5 <= coverage(d) <= 0.62  # a hemisphere, plus the cells its edge cuts


def test_static_intervals_find_the_holds_and_not_the_motion():
    t = np.arange(0, 20, 0.01)
    moving = (t > 5) & (t < 10)
    rng = np.random.default_rng(8)
    gyro = rng.normal(0, 0.005, (len(t), 3)) + moving[:, None] * np.sin(t)[:, None] * [1.0, 0.5, 0.2]
    acc = rng.normal(0, 0.03, (len(t), 3)) + [0, 0, 9.81] + moving[:, None] * np.cos(3 * t)[:, None]
    iv = static_intervals(t, gyro, acc)
    assert len(iv) == 2
    assert t[iv.start[0]] < 0.5 and 4.4 < t[iv.stop[0] - 1] < 5.0
    assert 10.0 < t[iv.start[1]] < 10.6 and t[iv.stop[1] - 1] > 19.5


def test_too_few_poses_says_how_many_more():
    rng = np.random.default_rng(9)
    dirs = np.array([[0, 0, 1], [0, 0, -1], [1, 0, 0], [-1, 0, 0], [0, 1, 0]], float)
    acc = np.repeat(dirs * 9.80665, 200, axis=0) + rng.normal(0, 0.02, (1000, 3))
    iv = StaticIntervals(np.arange(5) * 200, np.arange(1, 6) * 200)
    with pytest.raises(ArmtrackError, match="at least 9 distinct static poses, and the recording has 5 .* in 4 or more"):
        fit_accelerometer(acc, iv)
    assert distinct_directions(dirs) == 5


def test_allan_deviation_of_white_noise():
    rng = np.random.default_rng(10)
    dt = 0.01
    arw = 0.003  # rad/sqrt(s)
    x = rng.normal(0, arw / np.sqrt(dt), (200_000, 3))
    ad = allan_deviation(x, dt)
    np.testing.assert_allclose(ad.angle_random_walk, arw, rtol=0.05)
    one = np.argmin(np.abs(ad.tau - 1.0))
    np.testing.assert_allclose(ad.adev[one], arw / np.sqrt(ad.tau[one]), rtol=0.1)


def test_validate_calibration_names_the_bad_key():
    with pytest.raises(ArmtrackError, match=r"segments.upper_arm.gyroscope.bias must be \(3,\)"):
        validate_calibration({"segments": {"upper_arm": {"gyroscope": {"bias": [1, 2], "matrix": np.eye(3).tolist()}}}})
    with pytest.raises(ArmtrackError, match="version 9; this armtrack reads up to 1"):
        validate_calibration({"version": 9, "segments": {}})
