"""Where the joint is, seen from each sensor: the joint centre's position in S1 and in S2.

The joint centre is one point of both segments, so its acceleration is one vector seen from
two frames (Seel et al. 2012). A point at o (fixed in a sensor's frame) has the specific force
f + Gamma o, with f the sensor's own and Gamma o = w' x o + w x (w x o) (eq. 9), so

    f1 + Gamma1 o1 = R (f2 + Gamma2 o2),   R = R_S1<-S2 (the joint filter's),

linear in (o1, o2): a least-squares problem over the moving samples (robust: a soft-l1 loss
keeps the impacts of a hand that hits something from pulling the fit). For a hinge every
point of the axis is a centre: of those, the one nearest both sensors (the minimum of
|o1|^2 + |o2|^2 along the axis).

The centres give what the axes cannot: which way each segment runs across its axis, and so
where the joint is straight (:func:`armtrack.kinematics.alignment.align_motion`), and the
sensors' lever arms for the compensation (paper section 4.2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armtrack.errors import InsufficientMotionError
from armtrack.quaternion import matrix_from_quaternion

#: at most this many samples enter the fit (evenly spread over the moving candidates)
MAX_FIT_SAMPLES = 6000
#: a sample enters when either sensor turns faster than this, rad/s (the centripetal terms
#: that carry the centre's position grow with the square of the rate)
MOVING_RATE = 0.5
#: the smoothing of a soft-tissue fit, s (:class:`_Smoothing`)
SOFT_TISSUE_WIDTH_S = 0.3
#: the farthest a joint centre may lie from a body-worn sensor, m
MAX_DISTANCE_M = 1.0


@dataclass(frozen=True)
class JointCenter:
    """upper: o1 (3,) m, the centre in S1 (from the proximal sensor); forearm: o2 (3,) m, in S2;
    residual: m/s^2, rms of the fit; samples: how many samples it used."""

    upper: np.ndarray
    forearm: np.ndarray
    residual: float
    samples: int


def _gamma(w: np.ndarray, w_dot: np.ndarray) -> np.ndarray:
    """Gamma (n, 3, 3) with Gamma o = w' x o + w x (w x o)."""
    n = len(w)
    k = np.zeros((n, 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 0], k[:, 1, 2], k[:, 2, 0], k[:, 2, 1] = -w[:, 2], w[:, 1], w[:, 2], -w[:, 0], -w[:, 1], w[:, 0]
    kd = np.zeros((n, 3, 3))
    kd[:, 0, 1], kd[:, 0, 2], kd[:, 1, 0] = -w_dot[:, 2], w_dot[:, 1], w_dot[:, 2]
    kd[:, 1, 2], kd[:, 2, 0], kd[:, 2, 1] = -w_dot[:, 0], -w_dot[:, 1], w_dot[:, 0]
    return kd + k @ k


def _half(width_s: float, dt: float) -> int:
    return max(1, int(round(width_s / max(dt, 1e-9) / 2)))


#: of every this many samples of a recording, at most one is a candidate for the centre's fit
#: (evenly spread; the moving ones of them enter it): MAX_FIT_SAMPLES * CANDIDATE_FACTOR candidates
CANDIDATE_FACTOR = 8


class _Smoothing:
    """Signals (a recording of ``n`` samples, in blocks) through two centred moving averages of
    ``2 half + 1`` samples (a triangle: about -6 dB at 0.9 / width Hz; the ends average over what
    there is), the same to the bit however the recording is cut: each pass's moving sums are
    differences of one running sum from the recording's first sample."""

    def __init__(self, n: int, half: int, columns: int):
        self.n, self.h = n, half
        self.seen = 0  # samples given
        self.sums = [np.zeros((1, columns)), np.zeros((1, columns))]  # each pass's running sums ...
        self.sums_from = [0, 0]  # ... from this sample on
        self.done = [0, 0]  # each pass's values known before this sample

    def push(self, x: np.ndarray) -> np.ndarray:
        """The samples x (m, columns); the second pass's values that are now known, in order."""
        self.seen += len(x)
        out = self._pass(0, x, self.seen)
        return self._pass(1, out, self.done[0])

    def _pass(self, k: int, x: np.ndarray, given: int) -> np.ndarray:
        """Pass k over its input x (its samples up to ``given``): its new values."""
        c = self.sums[k]
        c = np.concatenate([c, np.cumsum(np.r_[c[-1:], x], axis=0)[1:]])  # the sum summed on, in order
        lo0, h, n = self.sums_from[k], self.h, self.n
        end = n if given == n else max(self.done[k], given - h)
        i = np.arange(self.done[k], end)
        lo, hi = np.clip(i - h, 0, n), np.clip(i + h + 1, 0, n)
        out = (c[hi - lo0] - c[lo - lo0]) / (hi - lo)[:, None]
        self.done[k] = end
        keep = max(0, end - h - lo0)  # the sums the next values reach back to
        self.sums[k], self.sums_from[k] = c[keep:], lo0 + keep
        return out


class CenterSamples:
    """The samples the centre's fit takes, gathered as a recording comes in blocks: every
    ``stride``-th sample (at most MAX_FIT_SAMPLES * CANDIDATE_FACTOR of the recording's ``n``,
    evenly spread) where either sensor turns faster than MOVING_RATE, a derivative's window
    inside the recording; with its rates' derivatives and, on soft tissue, rates and forces
    smoothed over SOFT_TISSUE_WIDTH_S. The same samples, to the bit, however the recording is cut.

    n: the recording's samples; dt: its nominal interval, s; soft_tissue: as :func:`joint_center`.
    Memory: the candidates (22 values each) and a few windows of samples.
    """

    def __init__(self, n: int, dt: float, soft_tissue: bool):
        from armtrack.fusion.lever_arm import DERIVATIVE_POLYORDER, DERIVATIVE_WINDOW_S
        from armtrack.fusion.derivative import savgol_window

        self.n, self.dt = n, dt
        self.stride = max(1, n // (MAX_FIT_SAMPLES * CANDIDATE_FACTOR))
        window, _ = savgol_window(np.zeros(2), DERIVATIVE_WINDOW_S, DERIVATIVE_POLYORDER, dt)
        self.margin = int(np.ceil(DERIVATIVE_WINDOW_S / max(dt, 1e-9))) + 1  # a derivative's window inside
        self.reach = window // 2  # how far a candidate's derivative looks
        self.smoothing = _Smoothing(n, _half(SOFT_TISSUE_WIDTH_S, dt), 12) if soft_tissue else None
        self.raw: dict[str, np.ndarray] | None = None  # t and q of the samples not yet smoothed
        self.buf: dict[str, np.ndarray] | None = None  # the samples kept, from global index self.start
        self.start = 0
        self.done = 0  # candidates before this global index are decided
        self.kept: list[dict[str, np.ndarray]] = []

    def push(self, t: np.ndarray, q_rel: np.ndarray, w1, f1, w2, f2, final: bool = False) -> None:
        part = {"t": np.asarray(t, float), "q": q_rel, "w1": w1, "f1": f1, "w2": w2, "f2": f2}
        if self.smoothing is not None:
            values = self.smoothing.push(np.concatenate([w1, f1, w2, f2], axis=1))
            raw = {"t": part["t"], "q": q_rel}
            self.raw = raw if self.raw is None else {k: np.concatenate([self.raw[k], v]) for k, v in raw.items()}
            k = len(values)
            part = {"t": self.raw["t"][:k], "q": self.raw["q"][:k], "w1": values[:, 0:3], "f1": values[:, 3:6],
                    "w2": values[:, 6:9], "f2": values[:, 9:12]}
            self.raw = {key: v[k:] for key, v in self.raw.items()}
        self.buf = part if self.buf is None else {k: np.concatenate([self.buf[k], v]) for k, v in part.items()}
        self._decide(final or self.start + len(self.buf["t"]) >= self.n)

    def finish(self) -> None:
        if self.buf is not None:
            self._decide(True)

    def _decide(self, final: bool) -> None:
        from armtrack.fusion.lever_arm import angular_acceleration_at

        b = self.buf
        m = len(b["t"])
        end = self.start + m  # global index past the last sample kept
        # candidates whose derivative's window is inside what is kept (or the recording's ends)
        lo = self.done
        hi = end if final else end - self.reach
        if self.start > 0:
            lo = max(lo, self.start + self.reach)
        if hi > lo:
            first = -(-lo // self.stride) * self.stride
            idx = np.arange(first, hi, self.stride)
            idx = idx[(idx >= self.margin) & (idx < self.n - self.margin)]
            local = idx - self.start
            w1, w2 = b["w1"], b["w2"]
            fast = (np.linalg.norm(w1[local], axis=1) > MOVING_RATE) | (np.linalg.norm(w2[local], axis=1) > MOVING_RATE)
            local = local[fast]
            if len(local):
                self.kept.append({
                    "q": b["q"][local], "w1": w1[local], "f1": b["f1"][local], "w2": w2[local], "f2": b["f2"][local],
                    "w1_dot": angular_acceleration_at(b["t"], w1, local, dt=self.dt),
                    "w2_dot": angular_acceleration_at(b["t"], w2, local, dt=self.dt)})
            self.done = hi
        # keep what the next candidates reach back to
        keep_from = max(0, min(m, self.done - self.start - 2 * self.reach - 1))
        if keep_from:
            self.buf = {k: v[keep_from:] for k, v in b.items()}
            self.start += keep_from

    def samples(self) -> dict[str, np.ndarray]:
        """The candidates that entered, at most MAX_FIT_SAMPLES of them (evenly spread)."""
        if not self.kept:
            return {"q": np.zeros((0, 4))}
        x = {k: np.concatenate([p[k] for p in self.kept]) for k in self.kept[0]}
        if len(x["q"]) > MAX_FIT_SAMPLES:
            pick = np.linspace(0, len(x["q"]) - 1, MAX_FIT_SAMPLES).round().astype(int)
            x = {k: v[pick] for k, v in x.items()}
        return x


def joint_center(t_s: np.ndarray, q_rel: np.ndarray, w1: np.ndarray, f1: np.ndarray, w2: np.ndarray, f2: np.ndarray,
                 hinge_axes: tuple[np.ndarray, np.ndarray] | None = None, soft_tissue: bool = False) -> JointCenter:
    """The joint centre from q_S1<-S2 (n, 4), each sensor's rates (n, 3) rad/s and specific
    forces (n, 3) m/s^2, all at the times t_s (n,) s (:class:`CenterSamples` fed the whole
    recording, then :func:`center_from`).

    hinge_axes: (j1, j2) for a hinge, whose centre is then the axis's point nearest both sensors.
    soft_tissue: the sensors wobble on their straps (the joint filter measured it): a sensor's
    own rotation then holds the wobble, which its point (fixed on the segment) does not follow,
    and whose angular accelerations outweigh the segment's; rates and forces are fitted
    smoothed over SOFT_TISSUE_WIDTH_S (the strap's wobble is 0.3-3 Hz, an arm's motion mostly
    slower). On simulated straps wobbling 8 deg the centre's error across the axis went
    8.6 -> 2.7-4.9 cm; on rigid mounts smoothing would cost (0.1 -> 0.6 cm), so it is not done there.
    """
    from armtrack.fusion.derivative import nominal_interval

    t_s = np.asarray(t_s, float)
    samples = CenterSamples(len(t_s), nominal_interval(t_s), soft_tissue)
    samples.push(t_s, q_rel, w1, f1, w2, f2, final=True)
    return center_from(samples, hinge_axes)


def center_from(samples: CenterSamples, hinge_axes: tuple[np.ndarray, np.ndarray] | None = None) -> JointCenter:
    """The joint centre from the samples a recording gave (:class:`CenterSamples`): the
    least-squares fit of f1 + Gamma1 o1 = R (f2 + Gamma2 o2)."""
    from scipy.optimize import least_squares  # here, not at import: the CLI starts faster

    x = samples.samples()
    if len(x["q"]) < 100:
        raise InsufficientMotionError(
            f"the arm turned too slowly to tell where the joint is ({len(x['q'])} samples faster than "
            f"{np.degrees(MOVING_RATE):.0f} deg/s): swing the arm and the joint briskly for a few seconds")
    r = matrix_from_quaternion(x["q"])
    g1 = _gamma(x["w1"], x["w1_dot"])
    g2 = _gamma(x["w2"], x["w2_dot"])
    a = np.concatenate([g1, -r @ g2], axis=2).reshape(-1, 6)  # (3m, 6)
    b = (np.einsum("nij,nj->ni", r, x["f2"]) - x["f1"]).ravel()
    scale = float(np.median(np.abs(b))) + 1e-9
    x0 = np.linalg.lstsq(a, b, rcond=None)[0]
    fit = least_squares(lambda v: a @ v - b, x0, loss="soft_l1", f_scale=scale)
    o1, o2 = fit.x[:3], fit.x[3:]
    if hinge_axes is not None:
        j1, j2 = hinge_axes
        s = -(o1 @ j1 + o2 @ j2) / 2.0  # along the axis: the point nearest both sensors
        o1, o2 = o1 + s * j1, o2 + s * j2
    if max(np.linalg.norm(o1), np.linalg.norm(o2)) > MAX_DISTANCE_M:
        raise InsufficientMotionError(
            f"the joint's centre came out {max(np.linalg.norm(o1), np.linalg.norm(o2)):.1f} m from a sensor: the motion "
            "did not tell where it is; swing the arm and bend the joint briskly in several directions")
    residual = float(np.sqrt(np.mean((a @ fit.x - b) ** 2)))
    return JointCenter(o1, o2, residual, len(x["q"]))
