"""Calibration accuracy against the simulator's known sensor errors, over many seeds.

    cd /tmp && python3 /path/to/armtrack/bench/calibration_accuracy.py [--seeds 8]

Paper profile, `calibration` motion, both segments, seeds 1..N. The comparison is the one of
tests/test_calibration.py: matrices against the symmetric polar factor of the true one (the gyro
matrix and the aligned soft iron against the truth seen from the accelerometer's frame), biases
against the turn-on bias plus the mean drift over the still samples used. Prints the worst figure
of all fits beside the issue's targets.
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy.linalg import sqrtm


def _polar(a):
    return np.real(sqrtm(np.asarray(a).T @ np.asarray(a)))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=8)
    args = p.parse_args(argv)

    from armtrack.calibration.accelerometer import MG
    from armtrack.calibration.cal_json import apply_sensor
    from armtrack.calibration.fit import CalibrationSettings, ModuleData, fit_module
    from armtrack.device.profiles import profile
    from armtrack.simulation.simulator import SimulationSettings, simulate

    sigma = profile("paper").gyro.noise_density * np.sqrt(100.0)
    z, rows = [], []
    for seed in range(1, args.seeds + 1):
        sim = simulate(SimulationSettings(motion="calibration", seed=seed))
        for seg, rec in sim.recordings.items():
            data = ModuleData(rec.t_ns / 1e9, rec.gyro, rec.accel, rec.saturated, rec.mag_t_ns / 1e9, rec.mag)
            block, _, plots = fit_module(seg, data, CalibrationSettings(field_strength=sim.settings.environment.field))
            truth = sim.calibration_truth["segments"][seg]
            used = plots["intervals"].mask(len(rec.t_ns))
            z += list((np.array(block["gyroscope"]["bias"]) - truth["gyroscope"]["bias"]
                       - rec.gyro_drift[used].mean(axis=0)) / (sigma / np.sqrt(used.sum())))
            a_true = np.array(truth["accelerometer"]["matrix"])
            rot = a_true @ np.linalg.inv(_polar(a_true))
            acc = np.array(block["accelerometer"]["matrix"])
            m = block["magnetometer"]
            s_true = _polar(truth["magnetometer"]["soft_iron"])
            aligned_true = rot.T @ np.array(truth["magnetometer"]["soft_iron"])
            clean = apply_sensor(sim.truth.sensors[seg].magnetic_field @ np.linalg.inv(truth["magnetometer"]["soft_iron"]).T
                                 + truth["magnetometer"]["hard_iron"], m, "magnetometer")
            norm = np.linalg.norm(clean, axis=1)
            rows.append({
                "accelerometer bias (mg)": np.abs(np.array(block["accelerometer"]["bias"]) - truth["accelerometer"]["bias"]
                                                  - rec.accel_drift[used].mean(axis=0)).max() / MG,
                "accelerometer scale (%)": np.abs(np.diag(acc) - np.diag(_polar(a_true))).max() * 100,
                "accelerometer misalignment (deg)": np.degrees(np.abs((acc - _polar(a_true))[~np.eye(3, dtype=bool)]).max()),
                "gyro matrix (max element)": np.abs(np.array(block["gyroscope"]["matrix"]) - rot.T @ np.array(truth["gyroscope"]["matrix"])).max(),
                "hard iron (uT)": np.abs(np.array(m["hard_iron"]) - truth["magnetometer"]["hard_iron"]).max() * 1e6,
                "soft iron, symmetric (% Frobenius)": np.linalg.norm(np.array(m["soft_iron_symmetric"]) - s_true) / np.linalg.norm(s_true) * 100,
                "soft iron, aligned (% Frobenius)": np.linalg.norm(np.array(m["soft_iron"]) - aligned_true) / np.linalg.norm(aligned_true) * 100,
                "norm spread beyond noise (%)": m["quality"]["norm_spread_beyond_noise_percent"],
                "norm spread, noise-free field (%)": norm.std() / norm.mean() * 100,
            })
    targets = {"accelerometer bias (mg)": "<= 2", "accelerometer scale (%)": "<= 0.1",
               "accelerometer misalignment (deg)": "<= 0.1", "hard iron (uT)": "<= 0.5",
               "soft iron, symmetric (% Frobenius)": "<= 1", "norm spread beyond noise (%)": "<= 0.5",
               "norm spread, noise-free field (%)": "<= 0.5"}
    print(f"{len(rows)} fits (seeds 1-{args.seeds}, upper arm and forearm)\n")
    print("| figure | target | worst | RMS |")
    print("| --- | --- | ---: | ---: |")
    zr = float(np.sqrt(np.mean(np.square(z))))
    print(f"| gyro bias error / (sigma/sqrt(N)), RMS over {len(z)} axes | <= 1.5 | {np.abs(z).max():.2f} | {zr:.2f} |")
    for key in rows[0]:
        v = np.array([r[key] for r in rows])
        print(f"| {key} | {targets.get(key, '')} | {v.max():.3f} | {np.sqrt(np.mean(v**2)):.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
