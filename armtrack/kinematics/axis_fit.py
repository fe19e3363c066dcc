"""What the joint's axis fits share: unit axes as two angles, the windows of a recording in
each of which two 6-axis filters' relative heading is one unknown, angles about an axis, and
the uncertainty of a fit's axes (:mod:`.hinge_fit`, :mod:`.elbow_fit`)."""

from __future__ import annotations

import numpy as np

#: seconds per window in which the two filters' relative heading is taken as constant
WINDOW_S = 2.0
#: a fit takes at most this many windows, and this many samples of each (the moving ones, evenly)
MAX_FIT_WINDOWS = 60
FIT_SAMPLES_PER_WINDOW = 50
#: full windows kept while a recording comes (every one, then every second, ...), of which the fit
#: takes MAX_FIT_WINDOWS
KEPT_WINDOWS = 2 * MAX_FIT_WINDOWS
#: a window enters a fit with at least this many moving samples
MIN_WINDOW_SAMPLES = 10
#: a sample is moving when either sensor turns faster than this, rad/s
MOVING_RATE = 0.1
#: s over which the fused orientations' errors are taken as correlated (for the axes' uncertainty)
CORRELATION_S = 0.5


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def spherical(p: np.ndarray) -> np.ndarray:
    return np.array([np.sin(p[0]) * np.cos(p[1]), np.sin(p[0]) * np.sin(p[1]), np.cos(p[0])])


def spherical_derivatives(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """d/d(polar) and d/d(azimuth) of :func:`_spherical` at p (2,)."""
    st, ct, sp, cp = np.sin(p[0]), np.cos(p[0]), np.sin(p[1]), np.cos(p[1])
    return np.array([ct * cp, ct * sp, -st]), np.array([-st * sp, st * cp, 0.0])


def angles(v: np.ndarray) -> np.ndarray:
    return np.array([np.arccos(np.clip(v[2], -1.0, 1.0)), np.arctan2(v[1], v[0])])


class FitWindows:
    """The samples a fit uses, gathered from a recording that comes in blocks: whole windows of
    WINDOW_S from its first sample (in each of which the two filters' relative heading is one
    unknown) with at least MIN_WINDOW_SAMPLES moving samples, each thinned evenly to at most
    FIT_SAMPLES_PER_WINDOW of its moving samples as it closes; at the end, at most
    MAX_FIT_WINDOWS of them, spread evenly over the recording. A fit's cost so does not grow
    with the recording, and no window is too thin to carry its own heading.

    :meth:`push` takes each block's stamps t (n,) s, rates w1, w2 (n, 3) rad/s and whatever
    else the fit reads of each sample (arrays of n rows, by name). Memory: the thinned samples
    (at most 99 a window) of at most KEPT_WINDOWS full windows: every full window while there
    are no more, then every second, every fourth..., so that those kept stay spread evenly over
    the recording whatever its length (a recording with at most KEPT_WINDOWS full windows gives
    them all).
    """

    def __init__(self):
        self.t0: float | None = None
        self.open: dict[str, np.ndarray] | None = None  # the moving samples of the window still open
        self.open_window = -1
        self.full: list[dict[str, np.ndarray]] = []  # the full windows kept: every ``every``-th seen
        self.seen = 0
        self.every = 1

    def push(self, t: np.ndarray, w1: np.ndarray, w2: np.ndarray, **columns) -> None:
        if not len(t):
            return
        if self.t0 is None:
            self.t0 = float(t[0])
        moving = (np.linalg.norm(w1, axis=1) > MOVING_RATE) | (np.linalg.norm(w2, axis=1) > MOVING_RATE)
        window = ((t - self.t0) // WINDOW_S).astype(np.int64)
        rows = {"t": t, "w1": w1, "w2": w2, **columns, "window": window}
        rows = {k: v[moving] for k, v in rows.items()}
        ids = rows["window"]
        for w, a, b in _runs(ids):
            part = {k: v[a:b] for k, v in rows.items()}
            if w != self.open_window:
                self._close()
                self.open, self.open_window = part, w
            else:
                self.open = {k: np.concatenate([self.open[k], v]) for k, v in part.items()}

    def _close(self) -> None:
        if self.open is not None and len(self.open["t"]) >= MIN_WINDOW_SAMPLES:
            if self.seen % self.every == 0:  # the full windows on a grid that widens as they come
                stride = max(len(self.open["t"]) // FIT_SAMPLES_PER_WINDOW, 1)
                self.full.append({k: np.ascontiguousarray(v[::stride]) for k, v in self.open.items()})
                if len(self.full) > KEPT_WINDOWS:
                    self.full, self.every = self.full[::2], 2 * self.every
            self.seen += 1
        self.open = None

    def choose(self, **names: str) -> "FitWindows":
        """The same windows with columns taken from others (``q1="q1_gyro"``), once all are in."""
        self._close()
        out = FitWindows()
        out.full = [{**w, **{new: w[old] for new, old in names.items()}} for w in self.full]
        return out

    def samples(self) -> dict[str, np.ndarray]:
        """The samples of the windows chosen, by column (``window``: each one's window), in order."""
        self._close()
        full = self.full
        if len(full) > MAX_FIT_WINDOWS:
            full = [full[i] for i in np.linspace(0, len(full) - 1, MAX_FIT_WINDOWS).round().astype(int)]
        if not full:
            return {}
        return {k: np.concatenate([w[k] for w in full]) for k in full[0]}


def _runs(ids: np.ndarray):
    """(value, start, stop) of each run of equal values in ids."""
    if not len(ids):
        return []
    starts = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])
    stops = np.r_[starts[1:], len(ids)]
    return list(zip(ids[starts].tolist(), starts.tolist(), stops.tolist()))


def window_sums(win: np.ndarray, x: np.ndarray, k: int) -> np.ndarray:
    """Sums of x (n, ...) over each window's samples (win (n,), window indices below k): (k, ...)."""
    starts = np.flatnonzero(np.r_[True, win[1:] != win[:-1]])
    out = np.zeros((k,) + x.shape[1:])
    np.add.at(out, win[starts], np.add.reduceat(x, starts, axis=0))
    return out


def windows(t_s: np.ndarray) -> np.ndarray:
    """Window index (0, 1, ...) of every sample, consecutive, only windows that hold samples."""
    raw = ((t_s - t_s[0]) // WINDOW_S).astype(np.int64)
    return np.unique(raw, return_inverse=True)[1]


def turned(v: np.ndarray, delta: np.ndarray) -> np.ndarray:
    c, s = np.cos(delta), np.sin(delta)
    return np.stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1], v[:, 2]], axis=1)


def turn_about(v: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """The angle (n,) rad of vectors v (n, 3) about a unit axis (from a fixed direction normal to it)."""
    a = unit(np.cross(axis, [1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.cross(axis, [0.0, 1.0, 0.0]))
    return np.arctan2(v @ np.cross(axis, a), v @ a)


def angular_range(angle: np.ndarray) -> float:
    """The span (rad) of the middle 90 % of angles (n,) that may wrap: measured from the middle
    of the largest gap between them, so that a wrap never counts as a turn."""
    a = np.sort(np.mod(angle, 2 * np.pi))
    gaps = np.diff(np.r_[a, a[0] + 2 * np.pi])
    cut = a[np.argmax(gaps)] + 0.5 * gaps.max()
    lo, hi = np.percentile(np.mod(angle - cut, 2 * np.pi), [5, 95])
    return float(hi - lo)


def axis_uncertainty(jac, cost: float, t_s: np.ndarray, n_shared: int = 4) -> tuple[float, float]:
    """(sigma, evidence) of two fitted unit axes, from a least-squares fit's Jacobian: the first
    ``n_shared`` parameters are the whole recording's (the axes' two angles each, first; an
    elbow's cos(alpha) after them), the others each window's heading, independent of one another,
    marginalized out by their Schur complement; then everything but the axes is.

    sigma, rad: the larger 1-sigma uncertainty of the two axes, the residuals taken as
    correlated over CORRELATION_S (the fused orientations' errors last about a movement), not
    as independent samples; it grows with the misfit (a wobbling strap). evidence: the square
    root of the axes' information matrix's smallest eigenvalue per sample (residual per rad of
    axis), whatever the misfit: how far the motion determines the axes at all."""
    j = jac.toarray() if hasattr(jac, "toarray") else np.asarray(jac)
    n, m = j.shape
    a = j[:, :n_shared]
    normal = a.T @ a
    if m > n_shared:
        b = j[:, n_shared:]
        d = np.maximum(np.einsum("ij,ij->j", b, b), 1e-300)
        cross = a.T @ b
        normal = normal - (cross / d) @ cross.T
    try:
        cov = np.linalg.inv(normal)[:4, :4]
        information = np.linalg.inv(cov)
    except np.linalg.LinAlgError:
        return float("inf"), 0.0
    evidence = float(np.sqrt(max(np.linalg.eigvalsh(information)[0], 0.0) / n))
    variance = 2.0 * cost / max(n - m, 1) * n / max((t_s[-1] - t_s[0]) / CORRELATION_S, 1.0)
    diag = np.maximum(np.diag(variance * cov), 0.0)
    return float(np.sqrt(max(diag[0] + diag[1], diag[2] + diag[3]))), evidence
