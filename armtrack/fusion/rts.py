"""The Rauch-Tung-Striebel smoother on the error state: the numba pass backwards.

From the smoothed state at k+1 and the prediction the forward pass made from k,
dx_s(k) = G dx_s(k+1) with G = P(k|k) F^T P(k+1|k)^-1: the same model as forwards, and the same
samples trusted (the forward pass's covariances carry its decisions), so where the model holds
the smoother is never worse than the filter. It needs the forward pass's P(k|k) (21 numbers a
sample, :func:`armtrack.fusion.kernel.eskf_forward` with ``p_store``); the prediction is made
again, as the forward pass made it. The pass runs over a whole recording at once or a block at a
time, backwards (:class:`armtrack.fusion.smoother_stream.BlockSmoother`): a block ends with the
first sample of the block after it, whose smoothed state seeds the pass, and starts with the two
samples before it, which the rotation increment of its first step needs.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from armtrack.fusion.ekf_steps import KERNEL_FASTMATH, Coefficients, exp_right, increment, log_between, propagate
from armtrack.kernel_cache import refresh

#: where P[i, j] is in a row of the forward pass's store, its upper triangle row by row
#: (:func:`armtrack.fusion.kernel.eskf_forward`'s ``p_store``): the entries are read there, not
#: unpacked into a matrix first (four stores an entry, a tenth of the pass)
UPPER = np.array([[min(i, j) * 6 - min(i, j) * (min(i, j) - 1) // 2 + abs(j - i) for j in range(6)] for i in range(6)],
                 np.int64)


@njit(cache=True, inline="always", error_model="numpy")
def _ldl_solve(A, y, L, inv_d):
    """y <- A^-1 y for a symmetric positive definite 6x6 A, as L D L^T (L unit lower triangular;
    L, inv_d: work arrays, inv_d the reciprocals of D): no square roots (Cholesky's six were on
    the pass's critical path), six divisions."""
    for i in range(6):
        for j in range(i):  # row i as (L D)[i, :] first ...
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s
        d = A[i, i]
        for k in range(i):  # ... then as L[i, :], with d_i
            lk = L[i, k] * inv_d[k]
            d -= L[i, k] * lk
            L[i, k] = lk
        inv_d[i] = 1.0 / d if d > 0 else 1e60
    for i in range(6):  # L z = y
        s = y[i]
        for k in range(i):
            s -= L[i, k] * y[k]
        y[i] = s
    for i in range(6):
        y[i] *= inv_d[i]
    for i in range(5, -1, -1):  # L^T x = D^-1 z
        s = y[i]
        for k in range(i + 1, 6):
            s -= L[k, i] * y[k]
        y[i] = s


@njit(cache=True, nogil=True, error_model="numpy", fastmath=set(KERNEL_FASTMATH))
def rts_backward(t, gyro, gyro_sat, q_f, b_f, p_store, c: Coefficients, q_s, b_s, k0=0, seeded=False):
    """The pass backwards over a forward run of n samples; writes q_s (n, 4) and b_s (n, 3).

    ``seeded``: the caller has set q_s[n-1], b_s[n-1] (the smoothed state of the sample after a
    block); else they are the forward pass's last. Rows below ``k0`` are not written: they are
    the samples before a block, whose times and rates the rotation increment of its first step
    reads (two of them, so that its test of the index holds as over the whole recording).
    q_f, b_f and p_store hold the forward pass's rows from sample k0 on (sample k in row k - k0),
    as many as it has: the block's, without the seeded sample after it.

    For k = n-2 .. k0: predict again from the filtered state at k (q_p, b_p, P_p), take the
    smoothed state's error against that prediction, dx = [Log(q_p^-1 (x) q_s(k+1)),
    b_s(k+1) - b_p], and carry it back: dx_s(k) = P(k|k) F^T P_p^-1 dx; then
    q_s(k) = q_f(k) (x) exp(dx_s(k)[:3]), b_s(k) = b_f(k) + dx_s(k)[3:].
    """
    n = gyro.shape[0]
    Pp = np.empty((6, 6))
    L = np.empty((6, 6))
    inv_d = np.empty(6)
    y = np.empty(6)
    v = np.empty(6)
    if not seeded:
        for i in range(4):
            q_s[n - 1, i] = q_f[n - 1 - k0, i]
        for i in range(3):
            b_s[n - 1, i] = b_f[n - 1 - k0, i]
    for k in range(n - 2, k0 - 1, -1):
        f = k - k0  # the forward pass's row of sample k
        m_ = 0
        for i in range(6):  # P(k|k): its upper triangle is all that the prediction reads
            for j in range(i, 6):
                Pp[i, j] = p_store[f, m_]
                m_ += 1
        step = t[k + 1] - t[k]
        bx, by, bz = b_f[f, 0], b_f[f, 1], b_f[f, 2]
        # predict from k to k + 1, as the forward pass did
        ix, iy, iz = increment(t, gyro, k + 1, c.average_samples)
        pw, px, py, pz = exp_right(q_f[f, 0], q_f[f, 1], q_f[f, 2], q_f[f, 3], ix - bx * step, iy - by * step,
                                   iz - bz * step)
        propagate(Pp, gyro[k + 1, 0] - bx, gyro[k + 1, 1] - by, gyro[k + 1, 2] - bz, step,
                  gyro_sat[k, 0] or gyro_sat[k + 1, 0], gyro_sat[k, 1] or gyro_sat[k + 1, 1],
                  gyro_sat[k, 2] or gyro_sat[k + 1, 2], c)
        decay = 1.0 - c.inv_bias_tau * step
        pbx, pby, pbz = bx * decay, by * decay, bz * decay
        y[0], y[1], y[2] = log_between(pw, px, py, pz, q_s[k + 1, 0], q_s[k + 1, 1], q_s[k + 1, 2], q_s[k + 1, 3])
        y[3], y[4], y[5] = b_s[k + 1, 0] - pbx, b_s[k + 1, 1] - pby, b_s[k + 1, 2] - pbz
        _ldl_solve(Pp, y, L, inv_d)
        # dx_s(k) = P F^T y, F = [[E, -dt I], [0, d I]], E = I - [w x] dt, as the forward pass had it
        w0, w1, w2 = gyro[k + 1, 0] - bx, gyro[k + 1, 1] - by, gyro[k + 1, 2] - bz
        d = decay
        # z = F^T y: top = E^T y_top, bottom = -dt y_top + d y_bottom
        z0 = y[0] - w2 * step * y[1] + w1 * step * y[2]
        z1 = w2 * step * y[0] + y[1] - w0 * step * y[2]
        z2 = -w1 * step * y[0] + w0 * step * y[1] + y[2]
        z3 = -step * y[0] + d * y[3]
        z4 = -step * y[1] + d * y[4]
        z5 = -step * y[2] + d * y[5]
        for i in range(6):  # v = P(k|k) z, read from the store
            v[i] = (p_store[f, UPPER[i, 0]] * z0 + p_store[f, UPPER[i, 1]] * z1 + p_store[f, UPPER[i, 2]] * z2
                    + p_store[f, UPPER[i, 3]] * z3 + p_store[f, UPPER[i, 4]] * z4 + p_store[f, UPPER[i, 5]] * z5)
        q_s[k, 0], q_s[k, 1], q_s[k, 2], q_s[k, 3] = exp_right(q_f[f, 0], q_f[f, 1], q_f[f, 2], q_f[f, 3],
                                                               v[0], v[1], v[2])
        b_s[k, 0], b_s[k, 1], b_s[k, 2] = bx + v[3], by + v[4], bz + v[5]


refresh(globals())  # numba keys its cache on this file alone (armtrack.kernel_cache)
