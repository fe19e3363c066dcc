"""Orientation-error metrics, as the BROAD benchmark defines them (Laidig et al., Data 2021).

Conventions (see docs/DESIGN): quaternions are Hamilton, scalar first ``[w, x, y, z]``, and
q = q_W<-S maps sensor-frame vectors into the world frame W (ENU, z up). Angles are radians unless a
name says ``_deg``; times are int64 nanoseconds. Every function is vectorized over rows.

The error quaternion is taken in the world frame, e = q_est (x) q_true^-1, and split into a rotation
about the world vertical (heading) and one about a horizontal axis (inclination):

- total       = 2 acos(|e_w|)                 (the whole rotation angle of e)
- heading     = 2 atan(|e_z / e_w|)           (the angle of e's vertical-axis part)
- inclination = 2 acos(sqrt(e_w^2 + e_z^2))   (the angle of the remaining horizontal-axis part)

The benchmark figure of a trial is the RMSE in degrees of each over the samples marked ``movement``;
a group's figure is the mean of its trials' RMSEs. A 6-axis estimate (no magnetometer) has an
arbitrary heading, so only its inclination counts; inclination is invariant to a constant heading
offset of the estimate (left-multiplying e by a world z rotation keeps e_w^2 + e_z^2).

Joint metrics (Laidig and Seel's "relative orientation" and "joint angle" errors) start from the
distal sensor's orientation relative to the proximal one, q_rel = q_proximal^-1 (x) q_distal, in
which no world frame is left: its error is the rotation angle of q_rel_est^-1 (x) q_rel_true
(:func:`relative_orientation_errors`), and a joint angle's is the wrapped difference of the angles
(:func:`joint_angle_errors`). Each is also given with its constant part removed (the mean rotation
error; the circular mean of the angle error): a fixed misalignment of the estimate's frames, or a
zero that a pose-free alignment cannot know, and the figure such estimates are compared by.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from armtrack.quaternion import quaternion_conjugate, quaternion_multiply, rotation_angle

__all__ = [
    "JointAngleErrors",
    "OrientationErrors",
    "RelativeOrientationErrors",
    "align_to",
    "error_quaternion",
    "evaluate_orientation",
    "heading_aligned",
    "heading_offset",
    "joint_angle_errors",
    "orientation_error",
    "quaternion_mean",
    "relative_orientation",
    "relative_orientation_errors",
    "rmse_deg",
]


def error_quaternion(q_est: np.ndarray, q_true: np.ndarray) -> np.ndarray:
    """World-frame error quaternion e = q_est (x) q_true^-1, normalized, shape (..., 4).

    The inputs (..., 4) broadcast against each other and need not be exactly unit; rows with a
    non-finite or zero quaternion give NaN rows.
    """
    q_est = np.asarray(q_est, float)
    q_true = np.asarray(q_true, float)
    if q_est.shape[-1] != 4 or q_true.shape[-1] != 4:
        raise ValueError(f"quaternions must have 4 components in the last axis, got {q_est.shape} and {q_true.shape}")
    # conjugate / |q|^2 is the inverse of a non-unit quaternion; the normalization below absorbs
    # the scale, so the conjugate suffices
    e = quaternion_multiply(q_est, quaternion_conjugate(q_true))
    norm = np.linalg.norm(e, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(norm > 0, e / np.where(norm > 0, norm, 1.0), np.nan)


def orientation_error(q_est: np.ndarray, q_true: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Total, heading and inclination error (radians, each shape (...)) of q_est against q_true.

    ``q_est``, ``q_true``: (..., 4) quaternions q_W<-S, broadcast against each other. The error is
    e = q_est (x) q_true^-1 (world frame), and, exactly as the BROAD benchmark defines them:

    - total       = 2 acos(|e_w|)                 in [0, pi]
    - heading     = 2 atan(|e_z / e_w|)           in [0, pi]
    - inclination = 2 acos(sqrt(e_w^2 + e_z^2))   in [0, pi]

    They are evaluated in the equivalent, numerically safe arctan2 forms (identical for unit e):
    total = 2 atan2(|e_xyz|, |e_w|), heading = 2 atan2(|e_z|, |e_w|) (e_w = 0 gives pi, not a
    division by zero; e_w = e_z = 0, a pure 180 deg tilt, gives heading 0), and inclination =
    2 atan2(sqrt(e_x^2 + e_y^2), sqrt(e_w^2 + e_z^2)). These keep full precision for small angles
    (where acos of a number near 1 loses half the digits) and are independent of the scale of e.
    All three depend on |e_w|, |e_z| and squares only, so q and -q (either input) give the same
    errors. Rows with NaN in either input give NaN.
    """
    e = error_quaternion(q_est, q_true)
    w = np.abs(e[..., 0])
    z = np.abs(e[..., 3])
    xy = np.hypot(e[..., 1], e[..., 2])
    total = 2.0 * np.arctan2(np.hypot(xy, z), w)
    heading = 2.0 * np.arctan2(z, w)
    inclination = 2.0 * np.arctan2(xy, np.hypot(w, z))
    return total, heading, inclination


def _signed_heading_error(q_est: np.ndarray, q_true: np.ndarray) -> np.ndarray:
    """Signed heading error (rad, in [-pi, pi]): the angle of e's rotation about world z."""
    e = error_quaternion(q_est, q_true)
    s = np.where(e[..., 0] < 0, -1.0, 1.0)  # choose the hemisphere with e_w >= 0
    return 2.0 * np.arctan2(s * e[..., 3], s * e[..., 0])


def _as_time(t, name: str) -> np.ndarray:
    t = np.asarray(t)
    if t.ndim != 1:
        raise ValueError(f"{name} must be one-dimensional, got shape {t.shape}")
    if t.dtype.kind not in "iuf":
        raise ValueError(f"{name} must be numeric (int64 ns), got dtype {t.dtype}")
    return t


def align_to(
    t_est_ns: np.ndarray,
    q_est: np.ndarray,
    t_ref_ns: np.ndarray,
    q_ref: np.ndarray,
    *,
    method: str = "slerp",
    max_gap_ns: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The estimate at the reference's sample times, paired with the reference.

    ``t_est_ns`` (n,), strictly increasing, with ``q_est`` (n, 4); ``t_ref_ns`` (m,) with
    ``q_ref`` (m, 4), any order, possibly with gaps or NaN rows (BROAD's optical reference).
    Times are int64 nanoseconds (any common numeric unit works).

    ``method``: ``"slerp"`` interpolates between the two estimate samples around each reference
    time (shortest path, constant angular rate); ``"nearest"`` takes the closest estimate sample.
    A reference time that falls on an estimate sample returns that sample (normalized) in both modes.
    Reference times outside [t_est[0], t_est[-1]], and (with ``max_gap_ns``) ones whose bracketing
    estimate samples are more than ``max_gap_ns`` apart, get NaN.

    Returns ``(q_est_at_ref, q_ref)``, both (m, 4): the aligned estimate (unit, NaN where it is
    undefined) and the reference, normalized, with NaN in every row that had a non-finite value.
    ``orientation_error(*align_to(...))`` then gives per-reference-sample errors with NaN where either
    side is missing, which ``rmse_deg`` skips.
    """
    t_est = _as_time(t_est_ns, "t_est_ns")
    t_ref = _as_time(t_ref_ns, "t_ref_ns")
    q_est = np.asarray(q_est, float)
    q_ref = np.asarray(q_ref, float)
    if q_est.shape != (len(t_est), 4):
        raise ValueError(f"q_est must have shape ({len(t_est)}, 4), got {q_est.shape}")
    if q_ref.shape != (len(t_ref), 4):
        raise ValueError(f"q_ref must have shape ({len(t_ref)}, 4), got {q_ref.shape}")
    if method not in ("slerp", "nearest"):
        raise ValueError(f"method must be 'slerp' or 'nearest', got {method!r}")
    if len(t_est) > 1 and not np.all(np.diff(t_est) > 0):
        raise ValueError("t_est_ns must be strictly increasing")

    ref, est = unit_quaternions(q_ref), unit_quaternions(q_est)

    m = len(t_ref)
    out = np.full((m, 4), np.nan)
    if len(t_est) == 0 or m == 0:
        return out, ref
    inside = (t_ref >= t_est[0]) & (t_ref <= t_est[-1])
    if len(t_est) == 1:
        out[inside] = est[0]
        return out, ref

    # i0: the last estimate sample at or before t_ref (clipped so that i0 + 1 exists)
    i0 = np.clip(np.searchsorted(t_est, t_ref, side="right") - 1, 0, len(t_est) - 2)
    i1 = i0 + 1
    t0, t1 = t_est[i0], t_est[i1]
    # differences first: exact for int64 ns
    u = np.asarray(t_ref - t0, float) / np.asarray(t1 - t0, float)
    q0, q1 = est[i0], est[i1]

    if method == "nearest":
        res = np.where((u <= 0.5)[:, None], q0, q1)
    else:
        dot = np.sum(q0 * q1, axis=1)
        q1 = np.where((dot < 0)[:, None], -q1, q1)  # shortest path
        dot = np.abs(dot)
        theta = np.arccos(np.clip(dot, -1.0, 1.0))
        sin_t = np.sin(theta)
        small = sin_t < 1e-9
        with np.errstate(invalid="ignore", divide="ignore"):
            k0 = np.where(small, 1.0 - u, np.sin((1.0 - u) * theta) / np.where(small, 1.0, sin_t))
            k1 = np.where(small, u, np.sin(u * theta) / np.where(small, 1.0, sin_t))
        res = k0[:, None] * q0 + k1[:, None] * q1
        res /= np.linalg.norm(res, axis=1, keepdims=True)
        res = np.where((u == 0)[:, None], q0, res)
        res = np.where((u == 1)[:, None], est[i1], res)

    ok = inside
    if max_gap_ns is not None:
        # an exact hit on an estimate sample never depends on the gap to its neighbour
        exact = (u == 0) | (u == 1)
        ok = ok & ((np.asarray(t1 - t0) <= max_gap_ns) | exact)
    out[ok] = res[ok]
    return out, ref


def unit_quaternions(q: np.ndarray) -> np.ndarray:
    """Quaternion rows (n, 4) normalized, NaN in every row with a non-finite value (what
    :func:`align_to` gives at an estimate's own samples, and its reference)."""
    q = np.asarray(q, float)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        out = q / np.sqrt(np.einsum("ij,ij->i", q, q))[:, None]
    out[~np.isfinite(out).all(axis=1)] = np.nan
    return out


def _counted(values: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
    """The samples that count: finite, and where ``mask`` (same shape) holds."""
    sel = np.isfinite(values)
    if mask is not None:
        mask = np.asarray(mask, bool)
        if mask.shape != sel.shape:
            raise ValueError(f"mask shape {mask.shape} does not match the errors' {sel.shape}")
        sel &= mask
    return sel


def rmse_deg(err_rad: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Root-mean-square of ``err_rad`` (radians, any shape) in degrees.

    Only finite samples count, and, if ``mask`` (bool, same shape) is given, only those where it is
    true. Returns NaN if no sample counts.
    """
    err = np.asarray(err_rad, float)
    sel = _counted(err, mask)
    if not sel.any():
        return float("nan")
    return float(np.degrees(np.sqrt(np.mean(err[sel] ** 2))))


def _peak_deg(err: np.ndarray, sel: np.ndarray) -> float:
    return float(np.degrees(np.max(err[sel]))) if sel.any() else float("nan")


@dataclass(frozen=True)
class OrientationErrors:
    """Benchmark figures of one run, degrees.

    ``*_rmse_deg``: RMSE over the evaluated samples; ``*_peak_deg``: their maximum. ``n_samples``:
    how many samples were evaluated (finite on both sides, and in the mask). For a 6-axis estimate
    (``six_axis`` true) the heading is arbitrary: ``total_*`` and ``heading_*`` are None and only
    the inclination figures are reported.
    """

    total_rmse_deg: float | None
    heading_rmse_deg: float | None
    inclination_rmse_deg: float
    total_peak_deg: float | None
    heading_peak_deg: float | None
    inclination_peak_deg: float
    n_samples: int
    six_axis: bool = False

    def as_dict(self) -> dict:
        return asdict(self)


def evaluate_orientation(
    t_est: np.ndarray,
    q_est: np.ndarray,
    t_ref: np.ndarray,
    q_ref: np.ndarray,
    mask: np.ndarray | None = None,
    six_axis: bool = False,
    *,
    method: str = "slerp",
) -> OrientationErrors:
    """BROAD figures of an estimate against a reference.

    ``t_est`` (n,) int64 ns, strictly increasing, ``q_est`` (n, 4); ``t_ref`` (m,) int64 ns,
    ``q_ref`` (m, 4) with NaN rows where the reference is missing; ``mask`` (m,) bool over the
    reference samples (BROAD: ``movement``). The estimate is aligned to the reference times with
    :func:`align_to` (``method``), and the errors of :func:`orientation_error` are summarized over
    the samples where both are finite and the mask holds. ``six_axis``: see :class:`OrientationErrors`.
    """
    q_at, ref = align_to(t_est, q_est, t_ref, q_ref, method=method)
    total, heading, incl = orientation_error(q_at, ref)
    sel = _counted(total, mask)
    incl_rmse = rmse_deg(incl, sel)
    incl_peak = _peak_deg(incl, sel)
    if six_axis:
        return OrientationErrors(None, None, incl_rmse, None, None, incl_peak, int(sel.sum()), True)
    return OrientationErrors(
        rmse_deg(total, sel),
        rmse_deg(heading, sel),
        incl_rmse,
        _peak_deg(total, sel),
        _peak_deg(heading, sel),
        incl_peak,
        int(sel.sum()),
        False,
    )


def heading_offset(q_est: np.ndarray, q_ref: np.ndarray, mask: np.ndarray | None = None) -> float:
    """The constant world-z rotation c (rad, in (-pi, pi]) that minimizes the RMS heading error of
    R_z(c) (x) q_est against q_ref, over the finite samples (and ``mask``).

    ``q_est``, ``q_ref``: (n, 4). Left-multiplying by R_z(c) adds c to each sample's signed
    heading error h_i, so c minimizes sum wrap(h_i + c)^2: it starts from minus the circular mean of
    h and is refined by the fixed-point iteration c <- c - mean(wrap(h + c)), which converges to the
    least-squares offset in a few steps. Returns 0.0 if no sample counts.
    """
    h = _signed_heading_error(q_est, q_ref)
    sel = np.isfinite(h)
    if mask is not None:
        sel &= np.asarray(mask, bool)
    h = h[sel]
    if h.size == 0:
        return 0.0
    c = -np.angle(np.mean(np.exp(1j * h)))
    for _ in range(50):
        r = np.angle(np.exp(1j * (h + c)))  # wrapped residuals in (-pi, pi]
        step = np.mean(r)
        c -= step
        if abs(step) < 1e-13:
            break
    return float(np.angle(np.exp(1j * c)))


def heading_aligned(
    q_est: np.ndarray, q_ref: np.ndarray, mask: np.ndarray | None = None
) -> np.ndarray:
    """``q_est`` (n, 4) with its constant heading offset against ``q_ref`` (n, 4) removed.

    Returns R_z(c) (x) q_est with c from :func:`heading_offset` (a rotation about the world vertical,
    which leaves the inclination error of every sample unchanged). Meant for 6-axis estimates, whose
    heading is arbitrary: afterwards the heading and total errors show drift only, and plots of the
    estimate and the reference overlay.
    """
    c = heading_offset(q_est, q_ref, mask)
    rz = np.array([np.cos(c / 2), 0.0, 0.0, np.sin(c / 2)])
    return quaternion_multiply(rz, np.asarray(q_est, float))


def quaternion_mean(q: np.ndarray) -> np.ndarray:
    """The mean rotation (4,), w >= 0, of unit quaternions (k, 4): the principal eigenvector of
    sum q q^T, which q and -q feed alike (Markley et al., 2007). For rotations about one axis it is
    the rotation by the circular mean of their angles."""
    return quaternion_mean_of_scatter(q.T @ q)


def quaternion_mean_of_scatter(scatter: np.ndarray) -> np.ndarray:
    """:func:`quaternion_mean` from sum q q^T (4, 4) alone, which blocks of samples sum up."""
    _, vecs = np.linalg.eigh(scatter)
    m = vecs[:, -1]
    return m if m[0] >= 0 else -m


def relative_orientation(q_proximal: np.ndarray, q_distal: np.ndarray) -> np.ndarray:
    """q_rel = q_proximal^-1 (x) q_distal (..., 4): the distal sensor's orientation in the proximal
    sensor's frame (q_P<-D from q_W<-P and q_W<-D), which no rotation of the common world changes."""
    return quaternion_multiply(quaternion_conjugate(np.asarray(q_proximal, float)), np.asarray(q_distal, float))


@dataclass(frozen=True)
class RelativeOrientationErrors:
    """Figures of a relative orientation estimate against its truth, degrees.

    rmse_deg / peak_deg: RMSE and maximum of the rotation angle of e = q_rel_est^-1 (x) q_rel_true.
    offset_free_rmse_deg: the RMSE of the angle of offset^-1 (x) e, with ``offset`` (4,) [w, x, y, z]
      the mean of e (:func:`quaternion_mean`): the error beyond a fixed misalignment between the
      estimate's and the truth's frames; offset_deg: that offset's rotation angle.
    samples: the samples counted (finite on both sides, and in the mask).
    """

    rmse_deg: float
    offset_free_rmse_deg: float
    peak_deg: float
    offset_deg: float
    offset: tuple[float, float, float, float]
    samples: int


def relative_orientation_errors(
    q_rel_est: np.ndarray, q_rel_true: np.ndarray, mask: np.ndarray | None = None
) -> RelativeOrientationErrors:
    """:class:`RelativeOrientationErrors` of ``q_rel_est`` against ``q_rel_true``, both (n, 4) at
    the same samples (:func:`relative_orientation`); rows with a non-finite value on either side
    are left out, and, with ``mask`` (n,) bool, the rows where it is false. No sample left: NaN
    figures and 0 samples."""
    # est^-1 (x) true, as error_quaternion(a, b) = a (x) b^-1 of the inverses: normalized, NaN-safe
    e = error_quaternion(quaternion_conjugate(np.asarray(q_rel_est, float)),
                         quaternion_conjugate(np.asarray(q_rel_true, float)))
    angle = rotation_angle(e)
    sel = _counted(angle, mask)
    if not sel.any():
        nan = float("nan")
        return RelativeOrientationErrors(nan, nan, nan, nan, (nan,) * 4, 0)
    offset = quaternion_mean(e[sel])
    residual = rotation_angle(quaternion_multiply(quaternion_conjugate(offset), e[sel]))
    return RelativeOrientationErrors(
        rmse_deg(angle, sel), rmse_deg(residual), _peak_deg(angle, sel), float(np.degrees(rotation_angle(offset))),
        tuple(float(v) for v in offset), int(sel.sum()))


@dataclass(frozen=True)
class JointAngleErrors:
    """Figures of a joint angle estimate against its truth, degrees.

    rmse_deg / peak_deg: RMSE and maximum of |e|, e = wrap(angle_est - angle_true) in [-180, 180).
    samples: the samples counted.
    offset_deg: the circular mean of e, the constant offset (est - true): where the joint's zero
      lies differs between the two, which a pose-free alignment cannot know.
    offset_free_rmse_deg: the RMSE of wrap(e - offset).
    """

    rmse_deg: float
    peak_deg: float
    samples: int
    offset_free_rmse_deg: float
    offset_deg: float


def joint_angle_errors(angle_est: np.ndarray, angle_true: np.ndarray, mask: np.ndarray | None = None) -> JointAngleErrors:
    """:class:`JointAngleErrors` of one joint angle, ``angle_est`` and ``angle_true`` (n,) rad at the
    same samples; non-finite rows are left out, and, with ``mask`` (n,) bool, those where it is
    false. No sample left: NaN figures and 0 samples."""
    e = np.angle(np.exp(1j * (np.asarray(angle_est, float) - np.asarray(angle_true, float))))
    sel = _counted(e, mask)
    if not sel.any():
        nan = float("nan")
        return JointAngleErrors(nan, nan, 0, nan, nan)
    e = e[sel]
    offset = float(np.angle(np.mean(np.exp(1j * e))))
    residual = np.angle(np.exp(1j * (e - offset)))
    return JointAngleErrors(rmse_deg(e), float(np.degrees(np.max(np.abs(e)))), int(e.size), rmse_deg(residual),
                            float(np.degrees(offset)))


def observation_tilt_error(acc: np.ndarray, q_true: np.ndarray) -> np.ndarray:
    """The inclination error of the attitude an accelerometer implies, rad, per sample.

    The paper's comparison (Figs. 6b-c, 7b-c): pitch and roll computed from the specific force
    (raw or lever-arm compensated) against the true attitude. Here, convention-free, the angle
    between the measured direction a/|a| and the true up direction in the sensor frame,
    R_true^T e_z. acc: (n, 3) m/s^2; q_true: (n, 4) q_W<-S.
    """
    from armtrack.quaternion import quaternion_conjugate, quaternion_rotate

    up = quaternion_rotate(quaternion_conjugate(np.asarray(q_true, float)), np.array([0.0, 0.0, 1.0]))
    a = np.asarray(acc, float)
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    return np.arccos(np.clip((a * up).sum(axis=1), -1.0, 1.0))
