"""One BROAD trial window by window: where armtrack's forward filter and VQF err, and what the field did.

    cd /tmp && python3 /path/to/armtrack/bench/broad_windows.py 15 [--window 10] [--data DIR]

Per window (s): the share of ``movement`` samples; the field's heading against the optical
reference (the raw magnetometer turned into the world by the true attitude, deg; its mean at the
first window's rest subtracted), its norm (uT) and dip (deg); each estimator's mean signed heading
error and RMS inclination error (deg, e = q_est (x) q_gt^-1, as bench_broad.py scores); the gyro
bias's z component (deg/s) of each; the share of samples where VQF held the field out
(``magDistDetected``) and where each detected rest. The estimators are bench_broad.py's calls
(``FusionSettings.free_imu()``, VQF's defaults).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_broad import DEFAULT_DATA, load_trial, score  # noqa: E402


def signed_errors(q: np.ndarray, q_gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Heading (signed) and inclination error, deg, of e = q (x) q_gt^-1, as the benchmark splits it."""
    from armtrack.quaternion import quaternion_conjugate, quaternion_multiply

    e = quaternion_multiply(q, quaternion_conjugate(q_gt))
    heading = 2 * np.degrees(np.arctan(e[:, 3] / e[:, 0]))
    inclination = 2 * np.degrees(np.arccos(np.clip(np.sqrt(e[:, 0] ** 2 + e[:, 3] ** 2), 0, 1)))
    return heading, inclination


def main(argv=None) -> int:
    from vqf import VQF

    from armtrack.fusion import FusionSettings, estimate_orientation
    from armtrack.fusion.kernel import FLAG_REST
    from armtrack.quaternion import quaternion_rotate

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("trial", help="the trial's number, e.g. 15")
    p.add_argument("--window", type=float, default=10.0, help="window length, s")
    p.add_argument("--data", type=Path, default=DEFAULT_DATA, help="the BROAD trials' directory")
    args = p.parse_args(argv)
    path = next(args.data.glob(f"{int(args.trial):02d}_*.csv.gz"))
    tr = load_trial(path)
    ours = estimate_orientation(tr["t_s"], tr["gyr"], tr["acc"], tr["mag"] * 1e-6, settings=FusionSettings.free_imu())
    v = VQF(tr["Ts"]).updateBatch(tr["gyr"], tr["acc"], tr["mag"])
    print(f"{path.name}: total / heading / inclination RMSE, deg: armtrack forward "
          + " / ".join(f"{x:.2f}" for x in score(ours.q, tr).values()) + "; VQF "
          + " / ".join(f"{x:.2f}" for x in score(v["quat9D"], tr).values()))
    ha, ia = signed_errors(ours.q, tr["q_gt"])
    hv, iv = signed_errors(v["quat9D"], tr["q_gt"])
    t = tr["t_s"]
    m_w = quaternion_rotate(tr["q_gt"], tr["mag"])
    psi = np.degrees(np.arctan2(m_w[:, 0], m_w[:, 1]))
    norm = np.linalg.norm(tr["mag"], axis=1)
    dip = np.degrees(np.arcsin(-m_w[:, 2] / norm))
    first = (t < args.window) & np.isfinite(psi)
    psi0 = np.nanmean(psi[first]) if first.any() else 0.0
    rest_ours = (ours.flags & FLAG_REST) > 0
    print("| window s | moving | field heading deg | norm uT | dip deg | heading err armtrack / VQF deg | "
          "inclination RMS armtrack / VQF deg | bias z armtrack / VQF deg/s | VQF field held out | rest armtrack / VQF |")
    print("| ---: |" + " ---: |" * 9)
    for a in np.arange(0.0, t[-1], args.window):
        sel = (t >= a) & (t < a + args.window) & np.isfinite(psi)
        if not sel.any():
            continue
        rms = lambda x: np.sqrt(np.nanmean(x[sel] ** 2))  # noqa: E731
        print(f"| {a:.0f} | {tr['movement'][sel].mean():.2f} | {np.nanmean(psi[sel]) - psi0:+.2f} | "
              f"{np.nanmean(norm[sel]):.1f} | {np.nanmean(dip[sel]):.1f} | "
              f"{np.nanmean(ha[sel]):+.2f} / {np.nanmean(hv[sel]):+.2f} | {rms(ia):.2f} / {rms(iv):.2f} | "
              f"{np.degrees(ours.bias[sel, 2].mean()):.3f} / {np.degrees(v['bias'][sel, 2].mean()):.3f} | "
              f"{v['magDistDetected'][sel].mean():.2f} | {rest_ours[sel].mean():.2f} / {v['restDetected'][sel].mean():.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
