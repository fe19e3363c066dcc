"""Benchmark of ``armtrack fuse``: the filter's throughput beside VQF, and end to end on 1 h.

    cd /tmp && python3 /path/to/armtrack/bench/bench_fuse.py [--hours 1] [--repeat 3]

1. Per-sensor throughput of the forward filter (9D) and of the smoother, against
   ``vqf.VQF.updateBatch`` and ``vqf.offlineVQF`` on the same simulated arrays (paper profile,
   `fast` motion, 200 Hz, raw: the field carries the simulated hard and soft iron), in the same
   run, in rounds of the four in turn.
2. End to end: ``fuse_file`` on a simulated 1 h, two IMUs at 200 Hz file (MCAP read, fusion with
   and without compensation, MCAP write), wall time.
Medians of ``--repeat`` runs.

``--phases FILE [FUSE OPTION...]`` instead runs ``armtrack fuse FILE`` once in this process and
prints where its wall time goes, per thread: each phase's wall and CPU seconds (its thread's CPU
time, which other work on the machine does not inflate), its calls, and when it first began and
last ended (s from the command's start); what py-spy's samples on two busy cores blur.

    cd /tmp && python3 /path/to/armtrack/bench/bench_fuse.py --phases h1.mcap --compensation both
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


def _phases(path: str, fuse_options: list[str]) -> int:
    """``armtrack fuse path -o (a temporary file) fuse_options``, its phases timed (module docstring)."""
    import functools
    import resource
    import threading

    start = time.perf_counter()
    from armtrack.cli.main import cli
    from armtrack.formats.mcap import writer
    from armtrack.fusion import arm_stream, derivative, stream
    from armtrack.pipeline.engine import source
    from armtrack.pipeline.fuse import bank, feed, run

    imported = time.perf_counter() - start
    spans = []  # (thread, phase, wall start, wall end, cpu s)

    def timed(owner, name, phase, generator=False):
        real = getattr(owner, name)

        def note(t0, c0):
            spans.append((threading.current_thread().name, phase, t0, time.perf_counter(), time.thread_time() - c0))

        @functools.wraps(real)
        def call(*a, **k):
            t0, c0 = time.perf_counter(), time.thread_time()
            try:
                return real(*a, **k)
            finally:
                note(t0, c0)

        @functools.wraps(real)
        def items(*a, **k):  # each item of the generator, as its consumer waits for it
            it = iter(real(*a, **k))
            while True:
                t0, c0 = time.perf_counter(), time.thread_time()
                try:
                    item = next(it)
                except StopIteration:
                    return
                finally:
                    note(t0, c0)
                yield item

        setattr(owner, name, items if generator else call)

    for owner, name, phase, *generator in (
        (source, "open_indexed", "open the index, start the hash"),
        (run, "read_fields", "judge the fields (first pass, two threads)"),
        (run, "read_ahead", "wait for the next block", True),
        (run, "read_blocks", "read and assemble a block", True),
        (feed.SegmentFeed, "push", "SegmentFeed.push (rails, calibration)"),
        (feed.SegmentFeed, "take", "SegmentFeed.take (field, flags)"),
        (bank.FilterBank, "_collect", "wait for the filters"),
        (bank.FilterBank, "finish", "the filters' last samples"),
        (arm_stream.ArmStream, "push_upper", "ArmStream.push_upper"),
        (arm_stream.ArmStream, "push_forearm", "ArmStream.push_forearm"),
        (arm_stream.SegmentStream, "push", "SegmentStream.push"),
        (derivative.DerivativeStream, "push", "DerivativeStream.push"),
        (stream, "eskf_forward", "eskf_forward (the kernel)"),
        (writer.McapWriter, "write_topic", "McapWriter.write_topic (encode)"),
        (writer.McapWriter, "flush_behind", "McapWriter.flush_behind (wait for the last)"),
        (writer.McapWriter, "_write_chunks", "McapWriter._write_chunks (pack, compress)"),
        (writer.McapWriter, "finish", "McapWriter.finish (the rest, the copy)"),
        (source.IndexedSource, "sha256", "wait for the input's hash"),
        (os, "fsync", "fsync the output"),
        (os, "replace", "rename the output into place"),
    ):
        timed(owner, name, phase, *generator)
    with tempfile.TemporaryDirectory(dir=os.path.dirname(os.path.abspath(path))) as tmp:
        begun = time.perf_counter()
        cli(["fuse", path, "-o", os.path.join(tmp, "fused.mcap"), "-q", *fuse_options], prog_name="armtrack",
            standalone_mode=False)
        ended = time.perf_counter()
    use = resource.getrusage(resource.RUSAGE_SELF)
    print(f"command: {' '.join([os.path.basename(sys.executable)] + sys.argv)}")
    print(f"imports {imported:.2f} s, fuse {ended - begun:.2f} s wall; process {use.ru_utime:.2f} s user, "
          f"{use.ru_stime:.2f} s sys")
    print("\n| thread | phase | wall s | cpu s | calls | from s | to s |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: |")
    rows: dict[tuple[str, str], list] = {}
    for thread, phase, t0, t1, cpu in spans:
        r = rows.setdefault((thread, phase), [0.0, 0.0, 0, t0, t1])
        r[0] += t1 - t0
        r[1] += cpu
        r[2] += 1
        r[3], r[4] = min(r[3], t0), max(r[4], t1)
    for (thread, phase), (wall, cpu, calls, t0, t1) in sorted(rows.items(), key=lambda kv: (kv[0][0], kv[1][3])):
        print(f"| {thread} | {phase} | {wall:.2f} | {cpu:.2f} | {calls} | {t0 - begun:.2f} | {t1 - begun:.2f} |")
    return 0


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] == "--phases":
        if len(argv) < 2:
            raise SystemExit("--phases needs the file to fuse")
        return _phases(argv[1], argv[2:])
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
