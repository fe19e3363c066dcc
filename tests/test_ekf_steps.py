"""The filter's numerical steps against their definitions: the series arctan2, the prediction
of P in blocks, the block updates of the tilt and the rest, and the smoother's L D L^T solve (their callers' results are
checked against truth elsewhere; these check that the shortcuts are exact where they are taken
and fall back where they are not)."""

import numpy as np
import pytest

from armtrack.fusion.coefficients import NO_FIELD, coefficients
from armtrack.fusion.ekf_steps import arctan2_near_axis, attitude_pair_update, bias_update, propagate
from armtrack.fusion.settings import FusionSettings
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


def _covariance(rng):
    a = rng.normal(size=(6, 6)) * np.r_[np.full(3, 0.05), np.full(3, 0.01)]  # rad and rad/s
    return a @ a.T + 1e-6 * np.eye(6)


def _scalar_updates(P, dx, rows, z, r):
    """The textbook Kalman update, one row at a time: the reference for the block forms."""
    P, dx, nis = P.copy(), dx.copy(), 0.0
    for h, zi in zip(rows, z):
        s = h @ P @ h + r
        k = P @ h / s
        innov = zi - h @ dx
        dx = dx + k * innov
        P = (np.eye(6) - np.outer(k, h)) @ P @ (np.eye(6) - np.outer(k, h)).T + r * np.outer(k, k)
        nis += innov * innov / s
    return P, dx, nis


def test_the_block_updates_are_the_rows_in_turn():
    rng = np.random.default_rng(7)
    for _ in range(50):
        P0, dx0 = _covariance(rng), rng.normal(size=6) * 1e-3
        a, b = rng.normal(size=3), rng.normal(size=3)
        (za, zb), r = rng.normal(size=2) * 0.02, rng.uniform(1e-5, 1e-2)
        P, dx = P0.copy(), dx0.copy()
        nis = attitude_pair_update(P, dx, *a, *b, za, zb, r, *(np.empty(6) for _ in range(4)))
        want = _scalar_updates(P0, dx0, [np.r_[a, 0, 0, 0], np.r_[b, 0, 0, 0]], [za, zb], r)
        np.testing.assert_allclose(P, want[0], rtol=0, atol=1e-12 * np.abs(P0).max())
        np.testing.assert_allclose(dx, want[1], rtol=1e-9, atol=1e-15)
        assert nis == pytest.approx(want[2], rel=1e-9)
        assert np.array_equal(P, P.T)

        z = rng.normal(size=3) * 0.01
        P, dx = P0.copy(), dx0.copy()
        nis = bias_update(P, dx, *z, r, np.empty((6, 3)), np.empty((6, 3)))
        want = _scalar_updates(P0, dx0, list(np.eye(6)[3:]), z, r)
        np.testing.assert_allclose(P, want[0], rtol=0, atol=1e-12 * np.abs(P0).max())
        np.testing.assert_allclose(dx, want[1], rtol=1e-9, atol=1e-15)
        assert nis == pytest.approx(want[2], rel=1e-9)
        assert np.array_equal(P, P.T)


def test_the_prediction_in_blocks_is_f_p_f_transposed_plus_q():
    rng = np.random.default_rng(9)
    s = FusionSettings(gyro_scale_sigma=0.01, bias_tau_s=300.0)
    c = coefficients(s, NO_FIELD, True, 0.005)
    for trial in range(40):
        P0 = _covariance(rng)
        w, step = rng.normal(0, 3, 3), rng.uniform(1e-3, 0.05)
        sat = rng.random(3) < 0.3
        skew = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        d = 1.0 - c.inv_bias_tau * step
        F = np.block([[np.eye(3) - skew * step, -step * np.eye(3)], [np.zeros((3, 3)), d * np.eye(3)]])
        angle = c.gyro_var * step + c.scale_var * (w @ w) * step**2 + c.sat_rate_var * step**2 * sat
        Q = np.diag(np.r_[angle, np.full(3, c.bias_rw_var * step)])
        P = P0.copy()
        propagate(P, *w, step, *sat, c)
        np.testing.assert_allclose(P, F @ P0 @ F.T + Q, rtol=0, atol=1e-13 * np.abs(P0).max(), err_msg=str(trial))
        assert np.array_equal(P, P.T)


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
