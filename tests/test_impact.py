"""Impacts (FusionSettings.impact_jerk): a tap steps the specific force within a sample and clips
the accelerometer; it must not tilt the estimate, forwards or smoothed, while a body's fast but
smooth motion (10 g, as BROAD's fast trials reach) is still observed."""

import numpy as np
import pytest

from armtrack.fusion import FusionSettings, estimate_orientation
from armtrack.units import DEG, STANDARD_GRAVITY

RATE = 285.0
RAIL = 16 * STANDARD_GRAVITY


def _tilt_deg(q) -> np.ndarray:
    """The angle between the estimate's up (in the sensor frame) and the truth's (level, q = 1)."""
    w, x, y, z = q.T
    gz = 1 - 2 * (x * x + y * y)  # R[2, 2]: the sensor's z against the world's up
    return np.degrees(np.arccos(np.clip(gz, -1, 1)))


def _tapped(seed: int, taps: bool = True):
    """A level sensor at rest for 60 s (exact truth q = 1), tapped twice a second along x: each tap
    a one-sided spike that clips at the rail and rings for 30 ms; white sensor noise."""
    rng = np.random.default_rng(seed)
    n = int(60 * RATE)
    t = np.arange(n) / RATE
    acc = np.tile([0.0, 0.0, STANDARD_GRAVITY], (n, 1)) + rng.normal(0, 0.02, (n, 3))
    gyro = rng.normal(0, 0.003 * np.sqrt(RATE) * DEG, (n, 3))
    if taps:
        ring = np.exp(-np.arange(9) / 3.0) * np.cos(np.arange(9) * 1.3)
        for k in np.arange(int(2 * RATE), n - 20, int(RATE / 2)):
            acc[k:k + 9, 0] += np.minimum(40 * STANDARD_GRAVITY * ring, RAIL)  # clipped: the positive half is cut
            acc[k:k + 9, 0] = np.clip(acc[k:k + 9, 0], -RAIL, RAIL)
    mag = np.tile([0.0, 20e-6, -40e-6], (n, 1)) + rng.normal(0, 0.2e-6, (n, 3))
    return t, gyro, acc, mag


@pytest.mark.parametrize("smoother", [False, True])
def test_taps_do_not_tilt_the_estimate(smoother):
    t, gyro, acc, mag = _tapped(3)
    on = FusionSettings.free_imu()
    off = FusionSettings(**{**on.__dict__, "impact_jerk": float("inf")})
    # after 20 s: the taps keep the sensor from resting, so the bias is learned from the tilt alone
    # and the forward filter's start takes some 15 s to settle
    tilt_on = _tilt_deg(estimate_orientation(t, gyro, acc, mag, settings=on, smoother=smoother).q)[int(20 * RATE):]
    tilt_off = _tilt_deg(estimate_orientation(t, gyro, acc, mag, settings=off, smoother=smoother).q)[int(20 * RATE):]
    # without the impacts' exclusion the clipped impulses pull the low-pass sideways (1.7-1.9 deg)
    assert np.sqrt(np.mean(tilt_off**2)) > 1.0
    assert np.sqrt(np.mean(tilt_on**2)) < 0.1


def test_smooth_fast_motion_is_no_impact():
    """A 10 g swing of the specific force over 40 ms (BROAD's fastest translation) keeps its tilt
    observations: the filter's output is the same to the bit with and without impact_jerk."""
    t, gyro, acc, mag = _tapped(4, taps=False)
    bump = 10 * STANDARD_GRAVITY * np.sin(np.linspace(0, np.pi, int(0.04 * RATE))) ** 2
    for k in np.arange(int(2 * RATE), len(t) - 20, int(RATE)):
        acc[k:k + len(bump), 1] += bump
        acc[k + len(bump):k + 2 * len(bump), 1] -= bump  # and back: the velocity returns
    on = FusionSettings.free_imu()
    off = FusionSettings(**{**on.__dict__, "impact_jerk": float("inf")})
    a = estimate_orientation(t, gyro, acc, mag, settings=on)
    b = estimate_orientation(t, gyro, acc, mag, settings=off)
    assert np.array_equal(a.q, b.q)
    assert np.all(a.flags & 1)  # every sample's tilt observed


def test_an_impact_cut_by_blocks_gives_the_one_pass_result():
    """The impact's ringing carries across a block's edge (the kernel's state): blocks cut inside
    taps give the one-pass result to the bit."""
    from armtrack.fusion.stream import ForwardFilter, concatenate_results

    t, gyro, acc, mag = _tapped(5)
    s = FusionSettings.free_imu()
    whole = estimate_orientation(t, gyro, acc, mag, settings=s)
    first_tap = int(2 * RATE)
    cuts = [0] + [first_tap + k * int(RATE / 2) + j for k, j in ((0, 1), (3, 3), (8, 5))] + [len(t)]
    f = ForwardFilter(s, has_mag=True)
    parts = [f.push(t[a:b], gyro[a:b], acc[a:b], mag[a:b]) for a, b in zip(cuts[:-1], cuts[1:])]
    streamed = concatenate_results(parts + [f.finish()])
    assert not np.all(whole.flags & 1)  # the taps were found
    assert np.array_equal(whole.q, streamed.q) and np.array_equal(whole.flags, streamed.flags)
