"""BROAD's gyroscope against its optical reference: how fast its bias drifts, and what it errs by in motion.

    cd /tmp && python3 /path/to/armtrack/bench/broad_gyro_errors.py [--data DIR] [--window 5]

Two measurements per trial, which the filter's gyro model (``FusionSettings.bias_random_walk``,
``gyro_scale_sigma``) can be held against:

- The drift between rests. A rest is a static interval of calibrate's detector
  (:func:`armtrack.calibration.static_intervals.static_intervals`) of at least 3 s whose mean
  rate stays below 1 deg/s; its bias is the mean rate over it (0.5 s trimmed at each end), and the spread of
  that mean from the white noise is taken from the scatter of its 0.1 s means. For a random walk
  of density q, consecutive rests T apart differ per axis with variance q^2 T plus both means'
  noise; q is pooled over all pairs as sqrt(sum(db^2 - noise) / sum(T)).
- The rate error in motion. Over each window with the optical reference at both ends and at
  least half of its samples in ``movement``, the gyro less its bias (interpolated between the
  rests before and after) is compared with the reference's own rotation, both in the world
  frame: e = sum_k R_k (w_k dt - rotvec(q_k^-1 q_k+1)) / T. A gyro error M w (M: 3x3, scale on
  its diagonal, misalignment off it) gives e = mean_k R_k M w_k: M is fitted by least squares on
  one half of the trials and its prediction scored on the other half.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_broad import DEFAULT_DATA, load_trial, trial_paths  # noqa: E402

from armtrack.calibration.static_intervals import StaticDetectorSettings, static_intervals  # noqa: E402
from armtrack.units import DEG  # noqa: E402

#: a rest: calibrate's static detector (imu_tk's, with the rate check), still for at least 3 s with
#: a mean rate below 1 deg/s, 0.5 s trimmed at each end
REST = StaticDetectorSettings(gyro_rate_max=1.0 * DEG, min_duration_s=3.0, trim_s=0.5)


def rests(t: np.ndarray, gyro: np.ndarray, acc: np.ndarray, dt: float) -> list[tuple[float, float, np.ndarray, np.ndarray]]:
    """Each rest's (middle time s, length s, mean rate rad/s (3,), white noise density rad/s/sqrt(Hz) (3,))."""
    found = static_intervals(t, gyro, acc, settings=REST)
    k = max(1, int(round(0.1 / dt)))  # samples of one 0.1 s mean
    out = []
    for a, b in zip(found.start.tolist(), found.stop.tolist()):
        x = gyro[a:b]
        m = len(x) // k
        density = x[:m * k].reshape(m, k, 3).mean(axis=1).std(axis=0) * np.sqrt(k * dt)
        out.append((0.5 * (t[a] + t[b - 1]), t[b - 1] - t[a], x.mean(axis=0), density))
    return out


def drift_pairs(rest_list) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """Consecutive rests' (time apart s, bias change rad/s (3,), that change's noise variance (3,))."""
    return [(t2 - t1, b2 - b1, d1 ** 2 / T1 + d2 ** 2 / T2)
            for (t1, T1, b1, d1), (t2, T2, b2, d2) in zip(rest_list, rest_list[1:])]


def motion_windows(tr: dict, rest_list, window_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The in-motion windows' regressors X (m, 3, 9) and world-frame rate errors e (m, 3), rad/s."""
    from armtrack.quaternion import (matrix_from_quaternion, quaternion_conjugate, quaternion_multiply,
                                     rotation_vector_from_quaternion)

    t, gyro, q, dt = tr["t_s"], tr["gyr"], tr["q_gt"], tr["Ts"]
    if rest_list:
        times = np.array([r[0] for r in rest_list])
        biases = np.array([r[2] for r in rest_list])
        bias = np.stack([np.interp(t, times, biases[:, i]) for i in range(3)], axis=1)
    else:
        bias = np.zeros_like(gyro)
    w = gyro - bias
    ok = np.all(np.isfinite(q), axis=1)
    qs = np.where(ok[:, None], q, [1.0, 0.0, 0.0, 0.0])
    step = rotation_vector_from_quaternion(quaternion_multiply(quaternion_conjugate(qs[:-1]), qs[1:]))
    r = matrix_from_quaternion(qs[:-1])
    err = np.einsum("nij,nj->ni", r, w[:-1] * dt - step)
    terms = np.einsum("nki,nj->nkij", r, w[:-1]).reshape(-1, 3, 9)
    xs, es = [], []
    for t0 in np.arange(t[0], t[-1] - window_s, window_s):
        a, b = np.searchsorted(t, [t0, t0 + window_s])
        if not ok[a:b + 1].all() or tr["movement"][a:b].mean() < 0.5:
            continue
        es.append(err[a:b].sum(axis=0) / (t[b] - t[a]))
        xs.append(terms[a:b].mean(axis=0))
    return np.array(xs).reshape(-1, 3, 9), np.array(es).reshape(-1, 3)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", type=Path, default=DEFAULT_DATA, help="the BROAD trials' directory")
    p.add_argument("--window", type=float, default=5.0, help="motion window, s")
    args = p.parse_args(argv)
    paths = trial_paths(args.data)
    if not paths:
        return 1
    print(f"command: {' '.join([os.path.basename(sys.executable)] + sys.argv)}")
    pairs, windows = [], {}
    print("\n| trial | rests | bias change between rests, deg/s (x, y, z), over s |\n| --- | ---: | --- |")
    for path in paths:
        tr = load_trial(path)
        rl = rests(tr["t_s"], tr["gyr"], tr["acc"], tr["Ts"])
        pr = drift_pairs(rl)
        pairs += pr
        windows[path.name[:2]] = motion_windows(tr, rl, args.window)
        shown = "; ".join("(" + ", ".join(f"{v / DEG:+.4f}" for v in db) + f") over {T:.0f}" for T, db, _ in pr)
        print(f"| {path.name[:2]} | {len(rl)} | {shown} |")
    num = sum(db ** 2 - noise for _, db, noise in pairs)
    span = sum(T for T, _, _ in pairs)
    q = np.sqrt(np.maximum(num / span, 0.0))
    print(f"\nbias random walk, pooled over {len(pairs)} pairs of rests, deg/s/sqrt(s): "
          + ", ".join(f"{v / DEG:.5f}" for v in q) + " (x, y, z)")
    names = sorted(windows)
    halves = (names[0::2], names[1::2])
    print("\nrate error in motion, world frame, RMS over each trial's windows, deg/s: raw -> less the fit "
          "on the other half")
    for label, cols in (("scale (diagonal)", [0, 4, 8]), ("scale and misalignment (3x3)", list(range(9)))):
        print(f"\n{label}:\n\n| fitted on | M, % | trial: raw -> less the fit |\n| --- | --- | --- |")
        for fit_on in halves:
            x = np.concatenate([windows[n][0] for n in fit_on]).reshape(-1, 9)[:, cols]
            e = np.concatenate([windows[n][1] for n in fit_on]).reshape(-1)
            m = np.linalg.lstsq(x, e, rcond=None)[0]
            cells = []
            for n in names:
                if n in fit_on:
                    continue
                xn, en = windows[n][0].reshape(-1, 9)[:, cols], windows[n][1].reshape(-1)
                raw, left = np.sqrt(np.mean(en ** 2)) / DEG, np.sqrt(np.mean((en - xn @ m) ** 2)) / DEG
                cells.append(f"{n} {raw:.3f} -> {left:.3f}")
            print(f"| {' '.join(fit_on)} | {' '.join(f'{100 * v:+.2f}' for v in m)} | {'; '.join(cells)} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
