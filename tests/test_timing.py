import numpy as np

from armtrack.device.timing import sample_timing


def test_regular_series():
    t = np.arange(1000, dtype=np.int64) * 5_000_000
    tm = sample_timing(t)
    assert tm.count == 1000
    assert tm.rate_hz == 200.0
    assert tm.duration_s == 999 * 0.005
    assert tm.jitter_s == 0.0
    assert (tm.gaps, tm.missing_samples, tm.backwards, tm.duplicates) == (0, 0, 0, 0)


def test_gaps_backwards_and_duplicates():
    t = np.arange(100, dtype=np.int64) * 10_000_000
    t = np.delete(t, np.arange(40, 45))  # 5 samples lost in one gap
    t = np.insert(t, 10, t[10])  # a duplicate stamp
    tm = sample_timing(t)
    assert tm.gaps == 1
    assert tm.missing_samples == 5
    assert abs(tm.largest_gap_s - 0.06) < 1e-12
    assert tm.duplicates == 1
    assert tm.backwards == 0
    assert abs(tm.rate_hz - 100.0) < 1e-9
    t[60], t[61] = t[61], t[60]  # one step back (its neighbours become double steps)
    tm = sample_timing(t)
    assert tm.backwards == 1
    assert tm.gaps == 3


def test_jitter_is_rms_of_step_deviation():
    rng = np.random.default_rng(1)
    steps = 5_000_000 + rng.integers(-1000, 1001, 10_000)
    t = np.concatenate([[0], np.cumsum(steps)])
    tm = sample_timing(t)
    expected = np.sqrt(np.mean((steps - np.median(steps)) ** 2)) * 1e-9
    assert abs(tm.jitter_s - expected) < 1e-12


def test_single_sample():
    tm = sample_timing(np.array([5], np.int64))
    assert tm.count == 1 and tm.duration_s == 0.0 and tm.rate_hz != tm.rate_hz
