"""The magnetometer delay's compiled steps against their array forms (tests/smoother_reference.py
keeps those: the delay as it was computed before it was compiled)."""

from __future__ import annotations

import numpy as np
import pytest

import smoother_reference as reference
from armtrack.fusion import magnetic
from armtrack.fusion.delay_kernel import best_lags, lag_residuals, running_best_lags, turning_rows


def _motion(n=3000, seed=5):
    rng = np.random.default_rng(seed)
    k = np.arange(n)[:, None]
    w = 0.5 * np.sin(0.004 * k * np.array([1.0, 1.7, 2.3])) + rng.normal(0, 0.02, (n, 3))  # rad/s: turning and not
    m = rng.normal(0, 1, (n, 3)) * 0.1 + np.array([20.0, 5.0, -40.0])
    return w, m


@pytest.mark.parametrize("stride", [1, 3, 7])
def test_the_residuals_are_the_array_forms_at_every_lag(stride):
    w, m = _motion()
    rows = np.arange(magnetic.DELAY_BEFORE, len(w) - magnetic.DELAY_AFTER, stride)
    rows = rows[np.random.default_rng(stride).random(len(rows)) < 0.7]  # uneven gaps, as turning rows leave
    out = np.empty((len(magnetic.LAGS), len(rows)))
    lag_residuals(w, m, rows, int(magnetic.LAGS[0]), 0.004, out)
    np.testing.assert_allclose(out, reference._residuals(w, m, rows, 0.004), rtol=1e-12, atol=0)


def test_the_turning_rows_are_every_strideth_after_the_skipped():
    w, _ = _motion()
    turning = np.flatnonzero(np.einsum("ij,ij->i", w, w) > magnetic.DELAY_MIN_RATE**2)
    assert 200 < len(turning) < len(w) - 200  # the case has both
    for r0, r1, skip, stride, limit in [(0, 3000, 0, 1, 10**9), (17, 2900, 2, 3, 10**9), (5, 3000, 1, 3, 40), (5, 3000, 4, 3, 10**9),
                                        (100, 100, 0, 3, 5)]:
        inside = turning[(turning >= r0) & (turning < r1)]
        rows, seen = turning_rows(w, r0, r1, magnetic.DELAY_MIN_RATE, skip, stride, limit)
        want = inside[skip::stride][:limit]
        assert np.array_equal(rows, want), (r0, r1, skip, stride, limit)
        if len(want) < limit:
            assert seen == len(inside)  # every turning row counted: the next block's stride continues from it


def test_the_running_estimate_is_the_refined_minimum_of_the_sums_so_far():
    rng = np.random.default_rng(8)
    lags = magnetic.LAGS
    # residuals whose least sum moves from lag 3 towards lag 5, with clipped outliers
    centre = np.linspace(3.0, 5.0, 400)
    residual = 0.4 + 0.05 * (lags[:, None] - centre[None, :]) ** 2 + rng.normal(0, 0.02, (len(lags), 400)) ** 2
    residual[:, ::37] *= 50
    running = rng.random(len(lags))
    before = running.copy()
    got = running_best_lags(residual.copy(), 0.5, running, int(lags[0]))
    cost = np.minimum((residual / 0.5) ** 2, 9.0)
    cost[:, 0] += before
    total = np.cumsum(cost, axis=1)
    np.testing.assert_allclose(got, reference._refine(total, lags), rtol=0, atol=1e-12)
    np.testing.assert_allclose(running, total[:, -1], rtol=1e-12)
    assert 3.0 < got[50] < got[-1] < 5.0 and got[-1] != round(got[-1])  # refined between the lags
    # a minimum at either end of the lags is not refined, and never below 0
    # a point with a NaN at any lag adds nothing: the estimate after it is the one before
    holed = residual[:, :60].copy()
    holed[4, 30] = np.nan
    got = running_best_lags(holed.copy(), 0.5, np.zeros(len(lags)), int(lags[0]))
    kept = np.delete(holed, 30, axis=1)
    want = running_best_lags(kept.copy(), 0.5, np.zeros(len(lags)), int(lags[0]))
    assert np.array_equal(np.delete(got, 30), want) and got[30] == got[29]
    j = np.arange(len(lags), dtype=float)
    edge = np.stack([(len(lags) - j + 0.5) ** 2, (j + 1.5) ** 2], axis=1)  # curved: a parabola would move them
    assert np.array_equal(best_lags(edge, int(lags[0])), [lags[-1], 0.0])
