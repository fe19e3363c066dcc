"""Benchmark of ``armtrack capture``: frame parsing on replay, and a live 2 x 1 kHz capture over a pty.

    cd /tmp && python3 /path/to/armtrack/bench/bench_capture.py [--repeat 5] [--live-s 10]

1. Replay: frames of two modules at 1 kHz for 10 min (1.2 M frames, 37 MB) parsed from memory
   (FrameParser.feed in 64 kB chunks, as capture reads them), and the whole ``capture_file``
   (parse, convert, write MCAP), frames per second; median of ``--repeat``. Target >= 500 k/s.
2. Live: ``armtrack capture --port`` on a pty while this process writes 2 x 1000 frames/s into
   it in 10 ms bursts for ``--live-s`` seconds; the capture process's CPU time (user + system,
   from the kernel's accounting of the finished child) as a % of one core over the wall time.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np


def _frames(n_per_module: int, rate_hz: float):
    from armtrack.formats.wire.binary import encode_frames

    rng = np.random.default_rng(0)
    n = 2 * n_per_module
    counts = rng.integers(-3000, 3000, (n, 9)).astype(np.int16)
    module = np.tile([1, 2], n_per_module)
    seq = np.repeat(np.arange(n_per_module), 2) % 65536
    t_us = (np.repeat(np.arange(n_per_module), 2) * (1e6 / rate_hz)).astype(np.int64) % 2**32
    return encode_frames(module, seq, t_us, np.repeat(np.arange(n_per_module) % 10 == 0, 2), counts), n


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--live-s", type=float, default=10.0)
    args = p.parse_args(argv)
    from armtrack.pipeline.capture.run import capture_file
    from armtrack.formats.wire.binary import FrameParser

    print(f"command: {' '.join([os.path.basename(sys.executable)] + sys.argv)}")
    data, n = _frames(600_000, 1000.0)
    FrameParser().feed(data[:10_000])  # load the kernel

    def parse_all():
        parser = FrameParser()
        total = 0
        for i in range(0, len(data), 1 << 16):
            total += len(parser.feed(data[i:i + (1 << 16)]))
        assert total == n

    times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        parse_all()
        times.append(time.perf_counter() - t0)
    parse_s = statistics.median(times)
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "bytes.bin")
        with open(path, "wb") as f:
            f.write(data)
        e2e = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            capture_file(path, os.path.join(d, "out.mcap"))
            e2e.append(time.perf_counter() - t0)
        e2e_s = statistics.median(e2e)
        print(f"\nreplay, {n:,} frames ({len(data) / 1e6:.0f} MB), median of {args.repeat}:")
        print(f"  parsing alone: {parse_s:.3f} s = {n / parse_s / 1e6:.2f} M frames/s (target >= 0.5 M/s)")
        print(f"  capture_file (parse, convert, write MCAP): {e2e_s:.3f} s = {n / e2e_s / 1e6:.2f} M frames/s")

        # live: 2 x 1 kHz over a pty
        live, _ = _frames(int(1000 * args.live_s), 1000.0)
        master, slave = os.openpty()
        out = os.path.join(d, "live.mcap")
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        proc = subprocess.Popen(["armtrack", "capture", "--port", os.ttyname(slave), "-q", "-o", out], cwd=d)
        time.sleep(2.0)
        burst = 20 * 31  # 10 ms of two modules at 1 kHz
        t0 = time.monotonic()
        for i, k in enumerate(range(0, len(live), burst)):
            os.write(master, live[k:k + burst])
            delay = t0 + (i + 1) * 0.01 - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        wall = time.monotonic() - t0 + 2.0
        time.sleep(0.5)
        proc.send_signal(2)
        proc.wait(timeout=60)
        os.close(master)
        os.close(slave)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        from armtrack.formats.mcap.reader import read_mcap

        rec = read_mcap(out, None)
        got = len(rec.topic("/upper_arm/imu")) + len(rec.topic("/forearm/imu"))
        print(f"\nlive, 2 x 1 kHz over a pty for {args.live_s:g} s ({len(live) // 31:,} frames sent, {got:,} in the file):")
        print(f"  capture process CPU {cpu:.2f} s over {wall:.1f} s wall = {100 * cpu / wall:.1f} % of one core "
              f"(start-up and the final write included)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
