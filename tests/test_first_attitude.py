"""The attitude a recording starts from (armtrack.fusion.first_attitude): at rest the first
window's mean, in motion the gyro-aligned mean of 2 s, checked against scipy's rotations and
against the simulator's truth."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from armtrack.fusion.first_attitude import ALIGNED_WINDOW_S, first_attitude, in_first_frame, is_still
from armtrack.fusion.observation import initial_attitude
from armtrack.fusion.strapdown import rotation_increments
from armtrack.quaternion import quaternion_conjugate, quaternion_multiply
from armtrack.units import DEG

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from bench_sim_classes import simulated_case, started_in_motion  # noqa: E402

MICROTESLA = 1e-6


def tilt_error_deg(q, q_true):
    e = quaternion_multiply(q, quaternion_conjugate(q_true))
    return float(np.degrees(2 * np.arccos(np.clip(np.sqrt(e[0] ** 2 + e[3] ** 2), 0, 1))))


def test_in_first_frame_composes_the_increments_as_scipy_does():
    rng = np.random.default_rng(7)
    n = 400
    t = np.cumsum(rng.uniform(0.004, 0.006, n))
    gyro = rng.normal(0, 3.0, (n, 3))  # rad/s: several turns over the window
    v = rng.normal(0, 1.0, (n, 3))
    for average, method in ((True, "average"), (False, "three_sample")):
        out = np.empty((n, 3))
        in_first_frame(t, gyro, v, average, out)
        r = [Rotation.identity()]
        for p in rotation_increments(t, gyro, method):
            r.append(r[-1] * Rotation.from_rotvec(p))
        np.testing.assert_allclose(out, Rotation.concatenate(r).apply(v), atol=1e-9)


def test_still_is_the_rest_detectors_spread():
    rng = np.random.default_rng(8)
    acc = np.array([0, 0, 9.81]) + rng.normal(0, 0.02, (60, 3))
    gyro = rng.normal(0, 0.002, (60, 3)) + 0.3  # a raw gyro's offset is no motion
    assert is_still(gyro, acc, 2 * DEG, 0.5)
    assert not is_still(gyro + np.linspace(0, 1, 60)[:, None], acc, 2 * DEG, 0.5)  # turning
    assert not is_still(gyro, acc + np.linspace(0, 3, 60)[:, None], 2 * DEG, 0.5)  # accelerating


def test_at_rest_the_first_windows_mean():
    tr = simulated_case("undisturbed", 1, 60.0)  # at rest for its first 1.5 s
    init = tr["t_s"] < tr["t_s"][0] + 0.2
    q0 = first_attitude(tr["t_s"], tr["gyr"], tr["acc"], tr["mag"] * MICROTESLA, 0.2, 2 * DEG, 0.5, True)
    np.testing.assert_array_equal(q0, initial_attitude(tr["acc"][init], tr["mag"][init] * MICROTESLA))


def test_in_motion_the_aligned_mean_is_far_closer_to_the_truth():
    """Started 0.1 s into the motion (seeds 1-8): the first window's mean is 14-29 deg off in
    tilt (median 19); the gyro-aligned mean of 2 s within 4 deg (median 0.8)."""
    plain, aligned = [], []
    for seed in range(1, 9):
        tr = started_in_motion(simulated_case("undisturbed", seed, 60.0), 1.6)
        t = tr["t_s"]
        head = t < t[0] + ALIGNED_WINDOW_S + 0.5
        q0 = first_attitude(t[head], tr["gyr"][head], tr["acc"][head], tr["mag"][head] * MICROTESLA, 0.2,
                                 2 * DEG, 0.5, True)
        init = t < t[0] + 0.2
        aligned.append(tilt_error_deg(q0, tr["q_gt"][0]))
        plain.append(tilt_error_deg(initial_attitude(tr["acc"][init], tr["mag"][init]), tr["q_gt"][0]))
    assert np.median(plain) > 10.0, plain
    assert np.median(aligned) < 2.0 and max(aligned) < 5.0, aligned


def test_a_window_with_an_unreadable_sample_keeps_the_first_windows_mean():
    tr = started_in_motion(simulated_case("undisturbed", 1, 60.0), 1.6)
    t, gyro = tr["t_s"], tr["gyr"].copy()
    gyro[100] = np.nan  # 0.35 s in: inside the 2 s window, after the first 0.2 s
    init = t < t[0] + 0.2
    q0 = first_attitude(t, gyro, tr["acc"], tr["mag"] * MICROTESLA, 0.2, 2 * DEG, 0.5, True)
    np.testing.assert_array_equal(q0, initial_attitude(tr["acc"][init], tr["mag"][init] * MICROTESLA))
