"""The filter's numerical steps against their definitions: the series arctan2 and the smoother's
L D L^T solve (their callers' results are checked against truth elsewhere; these check that the
shortcuts are exact where they are taken and fall back where they are not)."""

import numpy as np
import pytest

from armtrack.fusion.ekf_steps import arctan2_near_axis
from armtrack.fusion.rts import _ldl_solve


def test_arctan2_near_axis_is_arctan2_in_every_quadrant_and_across_the_series_edge():
    rng = np.random.default_rng(1)
    angles = np.concatenate([np.linspace(-np.pi, np.pi, 2001), np.radians([0.0, 5.7, -5.7, 5.71, -5.71]),
                             rng.uniform(-0.1, 0.1, 500)])
    for a in angles:
        for r in (1e-30, 1e-6, 1.0, 5e4):
            y, x = r * np.sin(a), r * np.cos(a)
            assert arctan2_near_axis(y, x) == pytest.approx(np.arctan2(y, x), abs=1e-12)
    edge = 0.1 * (1 - 1e-15)  # the largest ratio the series takes: its error is largest there
    assert abs(arctan2_near_axis(edge, 1.0) - np.arctan2(edge, 1.0)) < 1e-12
    assert arctan2_near_axis(0.0, 1.0) == 0.0
    assert arctan2_near_axis(0.0, -1.0) == pytest.approx(np.pi)


@pytest.mark.parametrize("condition", [1.0, 1e4, 1e10])
def test_ldl_solve_solves_a_covariance_like_system(condition):
    rng = np.random.default_rng(int(np.log10(condition)) + 2)
    for _ in range(50):
        u, _ = np.linalg.qr(rng.normal(size=(6, 6)))
        scale = np.diag(rng.uniform(1e-8, 1e-2, 6) ** 0.5)  # rad^2 and (rad/s)^2, as the filter's
        a = scale @ u @ np.diag(np.geomspace(1.0, 1.0 / condition, 6)) @ u.T @ scale
        a = 0.5 * (a + a.T)
        y = rng.normal(size=6)
        x = y.copy()
        _ldl_solve(a, x, np.empty((6, 6)), np.empty(6))
        # the residual of the solve, against the system's own size
        assert np.linalg.norm(a @ x - y) <= 1e-12 * condition * np.linalg.norm(y)
        np.testing.assert_allclose(x, np.linalg.solve(a, y), rtol=1e-12 * condition, atol=0)


def test_ldl_solve_of_a_singular_system_stays_finite():
    a = np.zeros((6, 6))
    a[0, 0] = 1.0  # the rest: no variance at all (a state the forward pass pinned exactly)
    x = np.ones(6)
    _ldl_solve(a, x, np.empty((6, 6)), np.empty(6))
    assert np.isfinite(x).all() and x[0] == pytest.approx(1.0)
