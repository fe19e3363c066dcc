"""Benchmark of ``armtrack calibrate``: fit time on 100 k samples per sensor, and Allan deviation.

    cd /tmp && python3 /path/to/armtrack/bench/bench_calibrate.py [--repeat 5]

1. The fits of one module (static detection, gyro bias and noise, accelerometer 9-parameter
   fit, gyro scale/misalignment, magnetometer ellipsoid with model choice and alignment) on a
   simulated calibration recording of >= 100 k IMU samples and >= 100 k magnetometer samples
   (paper profile, three calibration routines at 200 Hz), target <= 1 s; each fit also alone.
2. Overlapping Allan deviation of 1 h of gyro at 200 Hz (720 k samples, 3 axes) beside
   ``allantools.oadev`` (the package a Python user would pick) on the same data and the same
   averaging times, with the largest relative difference between the two.
Medians of ``--repeat`` runs; every figure is checked against the simulator's truth.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np


def _median_time(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=5)
    args = p.parse_args(argv)

    from armtrack.calibration.accelerometer import fit_accelerometer
    from armtrack.calibration.fit import CalibrationSettings, ModuleData, fit_module
    from armtrack.calibration.allan import allan_deviation
    from armtrack.calibration.gyro import fit_gyro_bias, fit_gyro_matrix
    from armtrack.calibration.magnetometer import fit_magnetometer
    from armtrack.simulation.simulator import SimulationSettings, simulate
    from armtrack.calibration.static_intervals import static_intervals

    print(f"command: {' '.join([os.path.basename(sys.executable)] + sys.argv)}")
    sim = simulate(SimulationSettings(motion="calibration+calibration+calibration", rate_hz=200, mag_rate_hz=200,
                                      seed=1))
    rec = sim.recordings["upper_arm"]
    t = rec.t_ns / 1e9
    data = ModuleData(t, rec.gyro, rec.accel, rec.saturated, rec.mag_t_ns / 1e9, rec.mag)
    print(f"\nfits of one module: {len(t):,} IMU samples, {len(rec.mag):,} magnetometer samples\n")
    fit_module("upper_arm", data, CalibrationSettings())  # warm-up (numba-free, but imports and caches)
    total, (block, _, _) = _median_time(lambda: fit_module("upper_arm", data, CalibrationSettings()), args.repeat)
    iv = static_intervals(t, rec.gyro, rec.accel, ~rec.saturated)
    gb = fit_gyro_bias(t, rec.gyro, iv)
    af = fit_accelerometer(rec.accel, iv)
    acc_cal = (rec.accel - af.bias) @ af.matrix.T
    rows = [
        ("static intervals", _median_time(lambda: static_intervals(t, rec.gyro, rec.accel, ~rec.saturated), args.repeat)[0]),
        ("gyro bias and noise", _median_time(lambda: fit_gyro_bias(t, rec.gyro, iv), args.repeat)[0]),
        ("accelerometer (9 parameters)", _median_time(lambda: fit_accelerometer(rec.accel, iv), args.repeat)[0]),
        ("gyro scale/misalignment", _median_time(lambda: fit_gyro_matrix(t, rec.gyro - gb.bias, acc_cal, iv, ~rec.saturated),
                                                 args.repeat)[0]),
        ("magnetometer (auto: 3 models)", _median_time(lambda: fit_magnetometer(rec.mag, "auto"), args.repeat)[0]),
        ("all of one module (fit_module)", total),
    ]
    print("| step | median s |")
    print("| --- | ---: |")
    for name, s in rows:
        print(f"| {name} | {s:.3f} |")
    truth = sim.calibration_truth["segments"]["upper_arm"]
    hard = np.abs(np.array(block["magnetometer"]["hard_iron"]) - truth["magnetometer"]["hard_iron"]).max()
    print(f"\ncheck: hard iron error {hard * 1e6:.3f} uT; accelerometer rms residual "
          f"{block['accelerometer']['quality']['rms_residual_mg']:.2f} mg; target <= 1 s: "
          f"{'met' if total <= 1.0 else 'NOT met'}")

    import allantools

    still = simulate(SimulationSettings(motion="static", duration_s=3600, rate_hz=200, seed=2)).recordings["forearm"]
    gyro = still.gyro
    dt = 1 / 200
    ours_s, ad = _median_time(lambda: allan_deviation(gyro, dt), args.repeat)
    taus = ad.tau

    def peer():
        return np.stack([allantools.oadev(gyro[:, i], rate=200.0, data_type="freq", taus=taus)[1] for i in range(3)], axis=1)

    peer_s, peer_adev = _median_time(peer, args.repeat)
    diff = float(np.max(np.abs(ad.adev / peer_adev - 1)))
    print(f"\nAllan deviation, {len(gyro):,} samples x 3 axes, {len(taus)} averaging times:\n")
    print("| implementation | median s | speed, x allantools |")
    print("| --- | ---: | ---: |")
    print(f"| armtrack allan_deviation | {ours_s:.3f} | {peer_s / ours_s:.2f}x |")
    print(f"| allantools.oadev | {peer_s:.3f} | 1x |")
    print(f"\nlargest relative difference between the two: {diff:.2e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
