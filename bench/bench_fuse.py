"""Benchmark of ``armtrack fuse``: the filter's throughput beside VQF, and end to end on 1 h.

    cd /tmp && python3 /path/to/armtrack/bench/bench_fuse.py [--hours 1] [--repeat 3]

1. Per-sensor throughput of the forward filter (9D) and of the smoother, against
   ``vqf.VQF.updateBatch`` and ``vqf.offlineVQF`` on the same simulated arrays (paper profile,
   `fast` motion, 200 Hz, raw: the field carries the simulated hard and soft iron), in the same
   run, in rounds of the four in turn.
2. End to end: ``fuse_file`` on a simulated 1 h, two IMUs at 200 Hz file (MCAP read, fusion with
   and without compensation, MCAP write), wall time.
Medians of ``--repeat`` runs.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time

import numpy as np


def _median_time(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--hours", type=float, default=1.0)
    p.add_argument("--repeat", type=int, default=3)
    args = p.parse_args(argv)

    from vqf import VQF, offlineVQF

    from armtrack.pipeline.fuse import fuse_file
    from armtrack.pipeline.recordings.simulate import write_simulation
    from armtrack.fusion.filter import estimate_orientation
    from armtrack.simulation.simulator import SimulationSettings, simulate

    print(f"command: {' '.join([os.path.basename(sys.executable)] + sys.argv)}")
    sim = simulate(SimulationSettings(motion="fast", duration_s=args.hours * 3600, rate_hz=200, mag_rate_hz=200, seed=1))
    rec = sim.recordings["upper_arm"]
    t, gyro, acc, mag = rec.t_ns / 1e9, rec.gyro, rec.accel, rec.mag
    n = len(t)
    estimate_orientation(t[:500], gyro[:500], acc[:500], mag[:500])  # load the kernel
    calls = {
        "armtrack forward 9D": lambda: estimate_orientation(t, gyro, acc, mag),
        "VQF updateBatch 9D": lambda: VQF(0.005).updateBatch(gyro, acc, mag * 1e6),
        "armtrack smoother 9D": lambda: estimate_orientation(t, gyro, acc, mag, smoother=True),
        "offlineVQF 9D": lambda: offlineVQF(gyro, acc, mag * 1e6, 0.005),
    }
    # rounds of all four in turn, so that the machine's noise falls on every estimator alike
    times = {name: [] for name in calls}
    for _ in range(args.repeat):
        for name, fn in calls.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    rows = [(name, statistics.median(v)) for name, v in times.items()]
    print(f"\nper-sensor throughput, {n:,} samples ({args.hours} h at 200 Hz):\n")
    print("| estimator | median s | samples/s |")
    print("| --- | ---: | ---: |")
    for name, s in rows:
        print(f"| {name} | {s:.3f} | {n / s / 1e6:.2f} M |")
    fwd, vqf, smo, off = (n / s for _, s in rows)
    print(f"\nforward / VQF: {fwd / vqf:.2f}x; smoother / offlineVQF: {smo / off:.2f}x")

    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "arm.mcap")
        write_simulation(sim, path)
        import json
        from armtrack.formats.mcap.reader import read_mcap

        cal = os.path.join(tmp, "cal.json")
        with open(cal, "wb") as f:
            f.write(read_mcap(path, ()).attachment("truth_calibration.json").data)
        size = os.path.getsize(path)
        e2e = _median_time(lambda: fuse_file(path, os.path.join(tmp, "fused.mcap"), compensation="both", cal_file=cal),
                           args.repeat)
        e2e_on = _median_time(lambda: fuse_file(path, os.path.join(tmp, "fused.mcap"), compensation="on", cal_file=cal),
                              args.repeat)
        # a capture-like file: the four sensor topics and arm.json only
        from armtrack.formats.mcap.writer import McapWriter

        sensors = os.path.join(tmp, "sensors.mcap")
        full = read_mcap(path, (), raw=True)
        with open(sensors, "wb") as f:
            w = McapWriter(f)
            w.copy_recording(full, skip_topics={t for t in full.raw if t.startswith("/truth/")})
            w.finish()
        del full
        s_size = os.path.getsize(sensors)
        s_both = _median_time(lambda: fuse_file(sensors, os.path.join(tmp, "f2.mcap"), compensation="both",
                                                cal_file=cal), args.repeat)
        s_on = _median_time(lambda: fuse_file(sensors, os.path.join(tmp, "f2.mcap"), compensation="on",
                                              cal_file=cal), args.repeat)
    print(f"\nend to end (fuse_file: MCAP read, fusion, MCAP write with the inputs copied through), "
          f"{args.hours} h of two IMUs at 200 Hz, target <= 5 s:")
    print(f"  simulate's file ({size / 1e6:.0f} MB, 11 topics): --compensation both {e2e:.2f} s, on {e2e_on:.2f} s")
    print(f"  sensor topics only ({s_size / 1e6:.0f} MB, 4 topics): --compensation both {s_both:.2f} s, on {s_on:.2f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
