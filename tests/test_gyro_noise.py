"""The gyro's white noise density where a recording is quietest, against a seeded known density."""

from __future__ import annotations

import numpy as np

from armtrack.fusion.gyro_noise import quiet_noise_density
from armtrack.units import DEG

DT = 1 / 285.714
DENSITY = 0.006 * DEG  # rad/s/sqrt(Hz)


def _record(seconds_still: float, seconds_moving: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    n_still, n_move = int(seconds_still / DT), int(seconds_moving / DT)
    t = np.arange(n_move) * DT
    motion = np.stack([2.0 * np.sin(2 * np.pi * 1.3 * t), 1.5 * np.cos(2 * np.pi * 0.7 * t), np.sin(5 * t)], axis=1)
    rates = np.concatenate([np.zeros((n_still, 3)), motion, np.zeros((n_still, 3))]) + [0.004, -0.002, 0.003]
    return rates + rng.normal(0.0, DENSITY / np.sqrt(DT), rates.shape)


def test_density_of_a_recording_that_rests_a_third_of_the_time():
    gyro = _record(30.0, 120.0, seed=3)
    blocks = [gyro[a:a + 5000] for a in range(0, len(gyro), 5000)]
    d = quiet_noise_density(lambda: iter(blocks), DT)
    assert abs(d / DENSITY - 1) < 0.05, d / DEG


def test_a_sensor_that_never_rests_gives_more_than_its_noise():
    d = quiet_noise_density(lambda: iter([_record(0.0, 60.0, seed=4)]), DT)
    assert d > 3 * DENSITY, d / DEG


def test_no_whole_window_gives_no_figure():
    assert quiet_noise_density(lambda: iter([np.zeros((100, 3))]), DT) == float("inf")
    assert quiet_noise_density(lambda: iter([]), DT) == float("inf")
