"""The smoother in blocks with its blocks on disk: its time beside offlineVQF's, its memory from 1 h to 10 h.

    armtrack simulate --motion session --duration 3600 --rate 200 --profile modern --seed 3 -o /tmp/wt-smoother-h1.mcap
    cd /tmp && python3 /path/to/armtrack/bench/bench_smoother_stream.py [--input /tmp/wt-smoother-h1.mcap]
        [--repeat 3] [--hours 1 10] [--spill DIR]

The recording's two IMUs are read once (rates, specific force, the field interpolated at the
IMU's times; arm.json's geometry), then in the same run, in rounds of the three in turn:

- ``smoother, blocks on disk``: the compensated arm (``fuse --compensation on --smoother``'s
  fusion) as :class:`armtrack.fusion.arm_smoother.SmoothedArmStream`, pushed blocks of 32,768
  samples of each IMU, its blocks in a :class:`armtrack.pipeline.engine.spill.DiskStore` in
  ``--spill`` (default: the input's folder), every output block read;
- ``smoother, blocks in memory``: the same, :func:`armtrack.fusion.arm.fuse_arm` with
  ``smoother=True`` (a :class:`~armtrack.fusion.block_store.MemoryStore`);
- ``offlineVQF``: ``vqf.offlineVQF(gyr, acc, mag, Ts)`` on each IMU's arrays (9D), both IMUs.

Then memory: for each ``--hours`` H, a fresh interpreter loads the hour's arrays (saved by this
run as a .npz beside the spill files, so that no MCAP read's peak hides the smoothing's) and
smooths H hours made of them again and again (time running on), blocks on disk: its RSS after
loading, its peak RSS (VmHWM), the peak of what the smoothing itself allocated
(tracemalloc, which also slows it: its wall time is not the speed), and the most the spill files
held at once. Medians of ``--repeat`` rounds; times in s.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

import numpy as np

BLOCK = 1 << 15


def read_inputs(path: str):
    """The two IMUs' SegmentInputs (the field at the IMU's times) and the arm's geometry."""
    from armtrack.arm import ArmGeometry
    from armtrack.formats.mcap.reader import read_mcap
    from armtrack.fusion.arm import SegmentInput, interpolate_rows

    rec = read_mcap(path, [f"/{seg}/{kind}" for seg in ("upper_arm", "forearm") for kind in ("imu", "mag")])
    geometry = ArmGeometry.from_json(rec.attachment("arm.json").data.decode())
    inputs = {}
    for seg in ("upper_arm", "forearm"):
        imu, mag = rec.topic(f"/{seg}/imu"), rec.topic(f"/{seg}/mag")
        inputs[seg] = SegmentInput(imu.t / 1e9, np.ascontiguousarray(imu["angular_velocity"]),
                                   np.ascontiguousarray(imu["linear_acceleration"]),
                                   interpolate_rows(imu.t, mag.t, mag["magnetic_field"]))
    return inputs, geometry


def settings():
    from armtrack.fusion import FusionSettings

    return FusionSettings(gyro_sampling="instant")  # what fuse picks for a recording simulate made


def smooth_on_disk(inputs, geometry, folder: str, repeats: int = 1) -> tuple[int, int]:
    """The compensated arm smoothed with its blocks on disk, the recording fed ``repeats``
    times (time running on); (samples given back, the most the spill files held, bytes)."""
    from armtrack.fusion.arm_smoother import SmoothedArmStream
    from armtrack.fusion.arm_stream import samples
    from armtrack.pipeline.engine.spill import DiskStore

    u, f = inputs["upper_arm"], inputs["forearm"]
    span = max(u.t_s[-1], f.t_s[-1]) - min(u.t_s[0], f.t_s[0]) + float(np.median(np.diff(u.t_s[:1000])))
    per = SmoothedArmStream.bytes_per_sample(True, True)
    with DiskStore(folder, expected_bytes=per * len(u.t_s) * repeats) as store:
        arm = SmoothedArmStream(geometry, settings(), upper_mag=True, forearm_mag=True, store=store)
        for k in range(repeats):
            for a in range(0, max(len(u.t_s), len(f.t_s)), BLOCK):
                b = a + BLOCK
                arm.push(samples(u.t_s[a:b] + k * span, u.gyro[a:b], u.acc[a:b], u.mag[a:b]),
                         samples(f.t_s[a:b] + k * span, f.gyro[a:b], f.acc[a:b], f.mag[a:b]))
        n = sum(len(out) for _, out in arm.finish())
        return n, store.peak


def save_inputs(inputs, geometry, path: str) -> None:
    np.savez(path, geometry=geometry.to_json(),
             **{f"{seg}.{k}": getattr(x, k) for seg, x in inputs.items() for k in ("t_s", "gyro", "acc", "mag")})


def load_inputs(path: str):
    from armtrack.arm import ArmGeometry
    from armtrack.fusion.arm import SegmentInput

    z = np.load(path)
    inputs = {seg: SegmentInput(*(z[f"{seg}.{k}"] for k in ("t_s", "gyro", "acc", "mag")))
              for seg in ("upper_arm", "forearm")}
    return inputs, ArmGeometry.from_json(str(z["geometry"]))


def _status(field: str) -> int:
    """A /proc/self/status figure, bytes: VmRSS (now) or VmHWM (the peak; unlike ru_maxrss, which a
    child started by fork and exec takes over from its parent, its own)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1]) * 1024
    raise KeyError(field)


def child(arrays: str, hours: int, folder: str) -> None:
    """One memory run, in this fresh interpreter: prints a JSON line."""
    import tracemalloc

    inputs, geometry = load_inputs(arrays)
    smooth_on_disk({seg: _head(x, 3000) for seg, x in inputs.items()}, geometry, folder)  # load the kernels
    loaded = _status("VmRSS")
    tracemalloc.start()
    t0 = time.perf_counter()
    n, spill = smooth_on_disk(inputs, geometry, folder, hours)
    wall = time.perf_counter() - t0
    _, traced = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    rss = _status("VmHWM")
    print(json.dumps({"hours": hours, "samples": n, "wall_s": wall, "loaded": loaded, "rss": rss, "traced": traced,
                      "spill": spill}))


def _head(x, n):
    from armtrack.fusion.arm import SegmentInput

    return SegmentInput(x.t_s[:n], x.gyro[:n], x.acc[:n], x.mag[:n])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--input", default="/tmp/wt-smoother-h1.mcap")
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--hours", type=int, nargs="*", default=[1, 10])
    p.add_argument("--spill", default=None, help="the folder for the spill files (default: the input's)")
    p.add_argument("--child", nargs=2, default=None, help=argparse.SUPPRESS)  # ARRAYS.npz HOURS
    args = p.parse_args(argv)
    folder = args.spill or os.path.dirname(os.path.abspath(args.input))
    if args.child is not None:
        child(args.child[0], int(args.child[1]), folder)
        return 0

    from vqf import offlineVQF

    from armtrack.fusion.arm import fuse_arm

    print(f"command: {' '.join([os.path.basename(sys.executable)] + sys.argv)}")
    inputs, geometry = read_inputs(args.input)
    n = len(inputs["upper_arm"].t_s)
    duration = inputs["upper_arm"].t_s[-1] - inputs["upper_arm"].t_s[0]
    print(f"input: {args.input}, {n:,} samples per IMU ({duration:.0f} s), read once; spill files in {folder}")
    smooth_on_disk({seg: _head(x, 3000) for seg, x in inputs.items()}, geometry, folder)  # load the kernels
    s = settings()
    calls = {
        "armtrack smoother, compensated arm, blocks on disk": lambda: smooth_on_disk(inputs, geometry, folder),
        "armtrack smoother, compensated arm, blocks in memory": lambda: fuse_arm(inputs["upper_arm"], inputs["forearm"],
                                                                                 geometry, s, smoother=True),
        "offlineVQF 9D, both IMUs": lambda: [offlineVQF(x.gyro, x.acc, x.mag * 1e6, float(np.median(np.diff(x.t_s))))
                                             for x in inputs.values()],
    }
    times = {name: [] for name in calls}
    for _ in range(args.repeat):  # rounds of all in turn, so that the machine's noise falls on each alike
        for name, fn in calls.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    print(f"\ntime, two IMUs of {n:,} samples each, median of {args.repeat}:\n")
    print("| estimator | median s | M samples/s (both IMUs) |")
    print("| --- | ---: | ---: |")
    med = {name: statistics.median(v) for name, v in times.items()}
    for name, v in med.items():
        print(f"| {name} | {v:.2f} | {2 * n / v / 1e6:.2f} |")
    disk, memory, vqf = med.values()
    print(f"\nsmoother on disk / offlineVQF: {disk / vqf:.2f}x (goal <= 2x); in memory / offlineVQF: "
          f"{memory / vqf:.2f}x")

    print("\nmemory, a fresh interpreter per row, the hour's arrays loaded first "
          f"({sum(x.gyro.nbytes + x.acc.nbytes + x.mag.nbytes + x.t_s.nbytes for x in inputs.values()) / 1e6:.0f} MB):\n")
    print("| recording | samples per IMU | wall s (traced) | RSS loaded MB | peak RSS MB | "
          "peak allocated by the smoothing MB | spill files at most MB |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    arrays = os.path.join(folder, f".bench-smoother-stream-{os.getpid()}.npz")
    save_inputs(inputs, geometry, arrays)
    try:
        for hours in args.hours:
            out = subprocess.run([sys.executable, os.path.abspath(__file__), "--spill", folder, "--child", arrays,
                                  str(hours)], capture_output=True, text=True, check=True)
            r = json.loads(out.stdout.strip().splitlines()[-1])
            print(f"| {hours} x the hour | {r['samples'] // 2:,} | {r['wall_s']:.1f} | {r['loaded'] / 1e6:.0f} | "
                  f"{r['rss'] / 1e6:.0f} | {r['traced'] / 1e6:.0f} | {r['spill'] / 1e6:,.0f} |")
    finally:
        os.remove(arrays)
    return 0


if __name__ == "__main__":
    sys.exit(main())
