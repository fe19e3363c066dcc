"""Benchmark of ``armtrack simulate``: 1 hour of two IMUs at 200 Hz, simulated and written.

    cd /tmp && python3 /path/to/armtrack/bench/bench_simulate.py [--hours 1] [--repeat 3]

Prints the median wall time of the simulation (motion, exact signals, sensor errors) and of
writing the MCAP file, over ``--repeat`` runs in this process (the first call's numba and
import costs are measured apart). The target is <= 10 s for the whole hour.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import tempfile
import time

import numpy as np


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--hours", type=float, default=1.0)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--rate", type=float, default=200.0)
    p.add_argument("--motion", default="fast")
    args = p.parse_args(argv)

    from armtrack.pipeline.recordings.simulate import write_simulation
    from armtrack.simulation.simulator import SimulationSettings, simulate

    settings = SimulationSettings(motion=args.motion, duration_s=args.hours * 3600, rate_hz=args.rate,
                                  profile="paper", seed=1)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        write_simulation(simulate(SimulationSettings(motion="fast", duration_s=5, seed=0)),
                         os.path.join(tmp, "warm.mcap"))
        warm = time.perf_counter() - t0
        sims, writes, sizes = [], [], []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            sim = simulate(settings)
            t1 = time.perf_counter()
            counts = write_simulation(sim, os.path.join(tmp, "hour.mcap"))
            t2 = time.perf_counter()
            sims.append(t1 - t0)
            writes.append(t2 - t1)
            sizes.append(os.path.getsize(os.path.join(tmp, "hour.mcap")))
            del sim
    n = counts["/upper_arm/imu"]
    total = [a + b for a, b in zip(sims, writes)]
    print(f"command: {' '.join([os.path.basename(sys.executable)] + sys.argv)}")
    print(f"machine: nproc={os.cpu_count()}, python {platform.python_version()}, numpy {np.__version__}")
    print(f"data: {args.hours} h of {args.motion}, two IMUs at {args.rate:g} Hz ({n:,} IMU samples per segment), "
          f"{sum(counts.values()):,} messages in {len(counts)} topics, file {sizes[-1] / 1e6:.1f} MB")
    print(f"first call (imports, kernels, 5 s warm-up): {warm:.2f} s")
    print(f"simulate: median {statistics.median(sims):.2f} s (min {min(sims):.2f}, max {max(sims):.2f})")
    print(f"write:    median {statistics.median(writes):.2f} s (min {min(writes):.2f}, max {max(writes):.2f})")
    print(f"total:    median {statistics.median(total):.2f} s over {args.repeat} runs (target <= 10 s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
