"""Device profiles and the sensor error model: statistics, clipping, quantization, calibration."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from armtrack.device.profiles import GAUSS, PROFILES, STANDARD_GRAVITY, MagSpec, SensorSpec, profile
from armtrack.errors import ArmtrackError
from armtrack.simulation.sensor_model import (
    SensorErrors,
    calibration_truth,
    draw_errors,
    dropouts,
    jitter,
    measure,
    no_errors,
    quantize,
)

DEG = math.pi / 180


def times(n, rate_hz=100.0, t0=0.0):
    return t0 + np.arange(n) / rate_hz


def quiet(spec, **changes):
    """The spec without drift (and with whatever else is changed)."""
    return replace(spec, bias_random_walk=0.0, **changes)


# --- white noise ------------------------------------------------------------------------------


def test_noise_std_matches_density_times_sqrt_rate():
    spec = quiet(PROFILES["paper"].gyro)
    n = 100_000
    true = np.tile([0.1, -0.2, 0.3], (n, 1))
    m = measure(true, times(n, spec.rate_hz), spec, no_errors(), np.random.default_rng(1))
    expected = spec.noise_density * math.sqrt(spec.rate_hz)
    assert spec.lsb < 0.05 * expected  # quantization adds < 0.03 % to the variance
    std = (m.values - true).std(axis=0)
    np.testing.assert_allclose(std, expected, rtol=0.02)
    np.testing.assert_allclose((m.values - true).mean(axis=0), 0.0, atol=5 * expected / math.sqrt(n))
    assert not m.saturated.any()
    assert np.all(m.bias_drift == 0)


def test_noise_follows_the_actual_sample_spacing():
    spec = quiet(PROFILES["modern"].accel, bits=40)
    # 50k samples 10 ms apart, then 50k samples 2.5 ms apart: sigma doubles.
    t = np.concatenate([np.arange(50_000) * 0.01, 500.0 + np.arange(1, 50_001) * 0.0025])
    true = np.zeros((len(t), 3))
    m = measure(true, t, spec, no_errors(), np.random.default_rng(2))
    slow = m.values[1:50_000].std(axis=0)
    fast = m.values[50_001:].std(axis=0)
    np.testing.assert_allclose(slow, spec.noise_density * math.sqrt(100.0), rtol=0.03)
    np.testing.assert_allclose(fast, spec.noise_density * math.sqrt(400.0), rtol=0.03)


def test_noise_false_is_deterministic_and_seed_reproduces():
    spec = PROFILES["paper"].accel
    n = 1000
    true = np.random.default_rng(0).normal(0, 5, (n, 3))
    errors = draw_errors(spec, np.random.default_rng(3))
    a = measure(true, times(n), spec, errors, np.random.default_rng(7))
    b = measure(true, times(n), spec, errors, np.random.default_rng(7))
    c = measure(true, times(n), spec, errors, np.random.default_rng(8))
    np.testing.assert_array_equal(a.values, b.values)
    assert not np.array_equal(a.values, c.values)
    # No noise and no drift: nothing random is drawn, so no generator is needed.
    d = measure(true, times(n), quiet(spec), errors, None, noise=False)
    e = measure(true, times(n), quiet(spec), errors, np.random.default_rng(9), noise=False)
    np.testing.assert_array_equal(d.values, e.values)


# --- bias and random walk ---------------------------------------------------------------------


def test_mean_output_is_matrix_times_true_plus_drawn_bias():
    spec = quiet(PROFILES["paper"].accel)
    errors = draw_errors(spec, np.random.default_rng(4))
    assert np.all(errors.bias != 0) and np.all(np.abs(errors.bias) < 5 * spec.bias_sigma)
    n = 100_000
    c = np.array([0.0, 0.0, STANDARD_GRAVITY])
    m = measure(np.tile(c, (n, 1)), times(n), spec, errors, np.random.default_rng(5))
    sigma = spec.noise_density * math.sqrt(spec.rate_hz)
    np.testing.assert_allclose(m.values.mean(axis=0), errors.matrix @ c + errors.bias,
                               rtol=0, atol=5 * sigma / math.sqrt(n) + spec.lsb)
    z = measure(np.zeros((n, 3)), times(n), spec, errors, np.random.default_rng(6))
    np.testing.assert_allclose(z.values.mean(axis=0), errors.bias, rtol=0,
                               atol=5 * sigma / math.sqrt(n) + spec.lsb)


def test_random_walk_variance_grows_linearly_with_time():
    spec = PROFILES["paper"].gyro  # bias_random_walk 0.01 deg/s/sqrt(s)
    rng = np.random.default_rng(10)
    n, trials = 1001, 1000  # 10 s at 100 Hz, 3 axes each: 3000 independent walks
    t = times(n)
    drifts = np.stack([measure(np.zeros((n, 3)), t, spec, no_errors(), rng).bias_drift
                       for _ in range(trials)])  # (trials, n, 3)
    assert np.all(drifts[:, 0] == 0)
    q2 = spec.bias_random_walk**2
    for i in (250, 500, 1000):
        var = drifts[:, i].var()
        assert abs(var / (q2 * t[i]) - 1) < 0.1, (i, var, q2 * t[i])
    assert abs(drifts[:, -1].mean()) < 5 * spec.bias_random_walk * math.sqrt(t[-1] / (3 * trials))


def test_drift_enters_the_output():
    spec = replace(PROFILES["paper"].gyro, bits=40, bias_random_walk=1.0)
    n = 500
    m_on = measure(np.zeros((n, 3)), times(n), spec, no_errors(), np.random.default_rng(11),
                   noise=False)
    assert np.abs(m_on.bias_drift[-1]).max() > 0.05
    np.testing.assert_allclose(m_on.values, m_on.bias_drift, rtol=0, atol=spec.lsb)


# --- saturation and quantization --------------------------------------------------------------


def test_saturation_clips_and_flags_exactly_the_clipped_samples():
    spec = quiet(PROFILES["paper"].gyro)
    r, lsb = spec.range, spec.lsb
    n = 2001
    true = np.zeros((n, 3))
    true[:, 0] = np.linspace(-1.5 * r, 1.5 * r, n)  # x sweeps through both rails
    true[100, 2] = 1.0001 * r  # one z sample just over the top, x deep below: one flag
    true[1000, 1] = -1.2 * r  # x = 0 there, only y clips
    m = measure(true, times(n), spec, no_errors(), None, noise=False)
    expected = np.any(np.abs(true) > r, axis=1)
    np.testing.assert_array_equal(m.saturated, expected)
    assert expected.sum() == np.count_nonzero(np.abs(true[:, 0]) > r) + 1
    assert m.values.max() == pytest.approx(r - lsb, abs=1e-12 * r)  # two's complement top code
    assert m.values.min() == pytest.approx(-r, abs=1e-12 * r)
    assert m.values[1000, 1] == pytest.approx(-r, abs=1e-12 * r)
    assert m.values[100, 2] == pytest.approx(r - lsb, abs=1e-12 * r)
    inside = ~expected
    assert np.all(np.abs(m.values[inside] - true[inside]) <= lsb / 2 + 1e-12 * r)


def test_quantization_step_is_two_range_over_two_to_bits():
    spec = SensorSpec(range=2.0, noise_density=0.0, bias_sigma=0.0, bias_random_walk=0.0,
                      scale_sigma=0.0, misalignment_sigma=0.0, bits=8)
    lsb = 2 * 2.0 / 2**8
    assert spec.lsb == lsb
    true = np.repeat(np.linspace(-1.9, 1.9, 5000)[:, None], 3, axis=1)
    m = measure(true, times(len(true)), spec, no_errors(), None)
    codes = m.values / lsb
    np.testing.assert_allclose(codes, np.round(codes), rtol=0, atol=1e-9)
    steps = np.unique(np.round(np.diff(m.values[:, 0]) / lsb))
    np.testing.assert_array_equal(steps, [0, 1])  # a fine ramp moves one LSB at a time
    assert len(np.unique(m.values[:, 0])) == 2 * round(1.9 / lsb) + 1  # no level skipped
    assert np.all(np.abs(m.values - true) <= lsb / 2 + 1e-12)
    # Profile specs: 16-bit paper gyro LSB, 12-bit HMC5843.
    paper = PROFILES["paper"]
    assert paper.gyro.lsb == pytest.approx(2 * 300 * DEG / 65536)
    assert paper.mag.lsb == pytest.approx(8e-4 / 4096)
    q = quantize(np.array([0.0, 0.49 * lsb, 0.51 * lsb, -2.0, 5.0]), spec)
    np.testing.assert_allclose(q, [0.0, 0.0, lsb, -2.0, 2.0 - lsb])


# --- calibration truth ------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["paper", "modern"])
@pytest.mark.parametrize("sensor", ["gyro", "accel"])
def test_calibration_truth_recovers_true_signal(name, sensor):
    spec = quiet(getattr(PROFILES[name], sensor), bits=48)
    errors = draw_errors(spec, np.random.default_rng(20))
    assert not errors.magnetometer
    n = 2000
    true = np.random.default_rng(21).uniform(-0.5, 0.5, (n, 3)) * spec.range
    m = measure(true, times(n), spec, errors, None, noise=False)
    assert not m.saturated.any()
    cal = calibration_truth(errors)
    assert set(cal) == {"bias", "matrix"}
    np.testing.assert_allclose(cal["bias"], errors.bias, rtol=0, atol=0)
    np.testing.assert_allclose(np.array(cal["matrix"]) @ errors.matrix, np.eye(3), atol=1e-14)
    recovered = (m.values - np.array(cal["bias"])) @ np.array(cal["matrix"]).T
    assert np.abs(recovered - true).max() <= 1e-9 * np.abs(true).max()


@pytest.mark.parametrize("name", ["paper", "modern"])
def test_magnetometer_composition_and_its_inverse(name):
    spec = quiet(PROFILES[name].mag, bits=48)
    assert isinstance(spec, MagSpec)
    errors = draw_errors(spec, np.random.default_rng(30))
    assert errors.magnetometer
    s, h, mat, b = errors.soft_iron, errors.hard_iron, errors.matrix, errors.bias
    np.testing.assert_array_equal(s, s.T)
    assert np.linalg.eigvalsh(s).min() > 0
    assert not np.allclose(s, np.eye(3)) and np.all(h != 0)
    n = 1000
    rng = np.random.default_rng(31)
    u = rng.normal(size=(n, 3))
    true = 50e-6 * u / np.linalg.norm(u, axis=1, keepdims=True)  # earth field, all directions
    m = measure(true, times(n, spec.rate_hz), spec, errors, None, noise=False)
    # raw = matrix @ (soft_iron @ true + hard_iron) + bias
    composed = (true @ s.T + h) @ mat.T + b
    np.testing.assert_allclose(m.values, composed, rtol=0, atol=2 * spec.lsb)
    cal = calibration_truth(errors)
    assert set(cal) == {"hard_iron", "soft_iron"}
    np.testing.assert_allclose(cal["hard_iron"], mat @ h + b, rtol=1e-15, atol=0)
    np.testing.assert_allclose(np.array(cal["soft_iron"]) @ mat @ s, np.eye(3), atol=1e-14)
    recovered = (m.values - np.array(cal["hard_iron"])) @ np.array(cal["soft_iron"]).T
    assert np.abs(recovered - true).max() <= 1e-9 * 50e-6


def test_calibration_with_quantization_stays_within_the_lsb_bound():
    spec = quiet(PROFILES["paper"].mag)  # 12 bits: LSB about 2 mG
    errors = draw_errors(spec, np.random.default_rng(40))
    n = 500
    u = np.random.default_rng(41).normal(size=(n, 3))
    true = 50e-6 * u / np.linalg.norm(u, axis=1, keepdims=True)
    m = measure(true, times(n, spec.rate_hz), spec, errors, None, noise=False)
    cal = calibration_truth(errors)
    a = np.array(cal["soft_iron"])
    recovered = (m.values - np.array(cal["hard_iron"])) @ a.T
    bound = np.abs(a).sum(axis=1) * spec.lsb / 2  # |A e|_i <= sum_j |A_ij| * LSB/2
    assert np.all(np.abs(recovered - true) <= bound + 1e-15)
    assert np.abs(recovered - true).max() > 0  # quantization is really there


def test_no_errors_is_ideal():
    e = no_errors()
    assert not e.magnetometer
    assert calibration_truth(e) == {"bias": [0.0] * 3, "matrix": np.eye(3).tolist()}
    em = no_errors(magnetometer=True)
    assert calibration_truth(em) == {"hard_iron": [0.0] * 3, "soft_iron": np.eye(3).tolist()}
    with pytest.raises(ValueError):
        e.bias[0] = 1.0  # read-only


def test_draw_errors_statistics():
    spec = PROFILES["paper"].mag
    rng = np.random.default_rng(50)
    draws = [draw_errors(spec, rng) for _ in range(2000)]
    bias = np.array([d.bias for d in draws])
    mats = np.array([d.matrix for d in draws])
    hard = np.array([d.hard_iron for d in draws])
    soft = np.array([d.soft_iron for d in draws])
    np.testing.assert_allclose(bias.std(axis=0), spec.bias_sigma, rtol=0.1)
    np.testing.assert_allclose(hard.std(axis=0), spec.hard_iron_sigma, rtol=0.1)
    diag = np.diagonal(mats, axis1=1, axis2=2)
    np.testing.assert_allclose(diag.mean(axis=0), 1.0, atol=5 * spec.scale_sigma / math.sqrt(2000))
    np.testing.assert_allclose(diag.std(axis=0), spec.scale_sigma, rtol=0.1)
    assert abs(mats[:, 0, 1].std() / spec.misalignment_sigma - 1) < 0.1
    assert abs(mats[:, 2, 0].std() / spec.misalignment_sigma - 1) < 0.1
    np.testing.assert_array_equal(soft, np.swapaxes(soft, 1, 2))
    assert abs(soft[:, 0, 1].std() / spec.soft_iron_sigma - 1) < 0.1
    assert abs(soft[:, 1, 1].std() / spec.soft_iron_sigma - 1) < 0.1
    # A gyro spec gives no hard/soft iron; asking for them needs a MagSpec.
    assert not draw_errors(PROFILES["paper"].gyro, rng).magnetometer
    assert not draw_errors(spec, rng, magnetometer=False).magnetometer
    with pytest.raises(ArmtrackError, match="MagSpec"):
        draw_errors(PROFILES["paper"].gyro, rng, magnetometer=True)


def test_bad_inputs_raise_armtrack_error():
    spec = PROFILES["paper"].gyro
    with pytest.raises(ArmtrackError, match=r"\(n, 3\)"):
        measure(np.zeros((5, 2)), times(5), spec, no_errors(), None)
    with pytest.raises(ArmtrackError, match="increasing"):
        measure(np.zeros((3, 3)), np.array([0.0, 0.01, 0.01]), spec, no_errors(),
                np.random.default_rng(0))
    with pytest.raises(ArmtrackError):
        replace(spec, noise_density=-1.0)
    with pytest.raises(ArmtrackError):
        replace(spec, bits=0)
    with pytest.raises(ArmtrackError):
        replace(spec, range=0.0)
    with pytest.raises(ArmtrackError, match="positive definite"):
        SensorErrors(np.zeros(3), np.eye(3), np.zeros(3), -np.eye(3))


# --- profiles ---------------------------------------------------------------------------------


def test_unknown_profile_names_the_known_ones():
    with pytest.raises(ArmtrackError) as info:
        profile("nope")
    message = str(info.value)
    assert "nope" in message and "paper" in message and "modern" in message
    assert profile("paper") is PROFILES["paper"]
    assert profile("modern").name == "modern"


@pytest.mark.parametrize("name", sorted(PROFILES))
def test_profile_figures_are_positive(name):
    p = PROFILES[name]
    assert p.name == name and p.description
    for spec in (p.gyro, p.accel, p.mag):
        for field in ("range", "noise_density", "bias_sigma", "bias_random_walk", "scale_sigma",
                      "misalignment_sigma", "rate_hz"):
            assert getattr(spec, field) > 0, (name, field)
        assert spec.bits >= 12
        # the ADC step is finer than the white noise at the default rate
        assert spec.lsb < spec.noise_sigma
    assert isinstance(p.mag, MagSpec)
    assert p.mag.hard_iron_sigma > 0 and p.mag.soft_iron_sigma > 0


def test_profile_ranges_as_stated():
    paper, modern = PROFILES["paper"], PROFILES["modern"]
    assert paper.gyro.range == pytest.approx(300 * DEG)
    assert paper.accel.range == pytest.approx(3 * 9.80665)
    assert paper.mag.range == pytest.approx(4e-4)
    assert paper.mag.range == pytest.approx(4 * GAUSS)
    assert paper.gyro.noise_density == pytest.approx(0.035 * DEG)
    assert paper.accel.noise_density == pytest.approx(300e-6 * 9.80665)
    assert paper.mag.noise_sigma == pytest.approx(7e-7)  # 7 mG per sample at its rate
    assert paper.gyro.bits == paper.accel.bits == 16
    assert modern.gyro.range == pytest.approx(2000 * DEG)
    assert modern.accel.range == pytest.approx(16 * 9.80665)
    assert modern.mag.range == pytest.approx(4900e-6)
    assert modern.mag.lsb == pytest.approx(0.15e-6, rel=0.01)  # 0.15 uT/LSB
    assert modern.gyro.noise_density < paper.gyro.noise_density
    assert modern.accel.noise_density < paper.accel.noise_density


# --- dropouts and jitter ----------------------------------------------------------------------


def test_dropouts_lose_the_expected_fraction():
    t = times(100_000)  # 1000 s
    rate, mean_len = 0.5, 0.2
    mask = dropouts(t, rate, mean_len, np.random.default_rng(60))
    assert mask.dtype == bool and mask.shape == t.shape
    expected = 1 - math.exp(-rate * mean_len)  # coverage of Poisson bursts
    assert abs(mask.mean() / expected - 1) < 0.2
    runs = np.count_nonzero(np.diff(mask.astype(np.int8)) == 1)
    assert 0.6 * rate * 1000 < runs <= 1.2 * rate * 1000  # overlapping bursts merge
    assert not dropouts(t, 0.0, 0.2, np.random.default_rng(0)).any()


def test_jitter_keeps_order_and_has_the_given_sigma():
    t = times(50_000)
    tj = jitter(t, 1e-4, np.random.default_rng(70))
    assert np.all(np.diff(tj) > 0)
    assert (tj - t).std() == pytest.approx(1e-4, rel=0.03)
    tj = jitter(t, 1.0, np.random.default_rng(71))  # huge sigma: clipped, order kept
    assert np.all(np.diff(tj) > 0)
