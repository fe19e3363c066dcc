"""Benchmark of the stages on a long recording, each from a cold shell (a new process), as a user runs them.

    cd /tmp && python3 /path/to/armtrack/bench/bench_hour.py [--hours 1] [--repeat 5] [--work DIR]

The recording is ``armtrack simulate --motion slow --duration 3600*HOURS --rate 200 --profile
modern --seed 3`` (two IMUs, 11 topics), made once in ``--work`` and kept. Each round runs
every command once, in turn, so that the machine's noise falls on all alike; the figures are
medians over the rounds of the wall time, the user and system CPU time, and the peak RSS
(``wait4``'s ru_maxrss of the child). Outputs are removed before each run (replacing a large
file costs its unlink), and the disk synced (the last run's writes would slow this one's).
``--only`` picks commands by name.

The floor beside them: the disk (``dd`` of the input, and of a file of the output's size), the
input's SHA-256, and lz4 decompression of the chunks that fuse reads.
"""

from __future__ import annotations

import argparse
import os
import shlex
import shutil
import statistics
import subprocess
import sys
import time


def run(cmd: list[str]) -> tuple[float, float, float, float]:
    """(wall s, user s, system s, peak RSS MB) of one command in a new process."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"failed: {shlex.join(cmd)}")
    return wall, usage.ru_utime, usage.ru_stime, usage.ru_maxrss / 1024


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--hours", type=float, default=1.0)
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--work", default="bench_hour")
    p.add_argument("--only", nargs="*", default=None)
    p.add_argument("--no-floor", action="store_true", help="skip the floor's measurements")
    args = p.parse_args(argv)
    os.makedirs(args.work, exist_ok=True)
    w = lambda name: os.path.join(args.work, name)  # noqa: E731
    src = w(f"hour{args.hours:g}.mcap")
    print(f"command: {' '.join([os.path.basename(sys.executable)] + sys.argv)}")
    if not os.path.exists(src):
        print("simulating", src, flush=True)
        wall, *_ , rss = run(["armtrack", "simulate", "--motion", "slow", "--duration", str(int(3600 * args.hours)),
                              "--rate", "200", "--profile", "modern", "--seed", "3", "-o", src, "-q"])
        print(f"simulate: {wall:.1f} s, peak RSS {rss:.0f} MB")
    fused = w("fused.mcap")
    if not os.path.exists(fused):
        run(["armtrack", "fuse", src, "-o", fused, "--compensation", "on", "-q"])
    cal = w("cal.json")
    if not os.path.exists(cal):
        from armtrack.formats.mcap.reader import read_mcap

        with open(cal, "wb") as f:
            f.write(read_mcap(src, ()).attachment("truth_calibration.json").data)
    commands = {
        "version": ["armtrack", "--version"],
        "fuse on": ["armtrack", "fuse", src, "-o", w("out.mcap"), "--compensation", "on", "-q"],
        "fuse both": ["armtrack", "fuse", src, "-o", w("out.mcap"), "--compensation", "both", "-q"],
        "fuse off": ["armtrack", "fuse", src, "-o", w("out.mcap"), "--compensation", "off", "-q"],
        "fuse smoother": ["armtrack", "fuse", src, "-o", w("out.mcap"), "--compensation", "on", "--smoother", "-q"],
        "calibrate apply": ["armtrack", "calibrate", "apply", src, "--cal", cal, "-o", w("out.mcap"), "-q"],
        "kinematics": ["armtrack", "kinematics", fused, "-o", w("out.mcap"), "-q"],
        "report": ["armtrack", "report", fused, "-o", w("report"), "-q"],
        "export imu": ["armtrack", "export", src, "--topic", "/upper_arm/imu", "--format", "parquet", "-o", w("imu.parquet")],
    }
    if args.only:
        commands = {k: v for k, v in commands.items() if any(o in k for o in args.only)}
    print(f"input: {src}, {os.path.getsize(src) / 1e6:.0f} MB")
    results: dict[str, list] = {name: [] for name in commands}
    for _ in range(args.repeat):
        for name, cmd in commands.items():
            for out in (w("out.mcap"), w("imu.parquet")):
                if os.path.exists(out):
                    os.unlink(out)
            shutil.rmtree(w("report"), ignore_errors=True)
            os.sync()  # the last run's writes on the disk, not in the way of this one's
            results[name].append(run(cmd))
    floor = {} if args.no_floor else measure_floor(src, w("floor.bin"), fused, args.repeat)
    print(f"\n| command | wall s | user s | sys s | peak RSS MB |  (medians of {args.repeat})")
    print("| --- | ---: | ---: | ---: | ---: |")
    for name, rows in results.items():
        med = [statistics.median(col) for col in zip(*rows)]
        print(f"| `{shlex.join(commands[name][:2])} ...` {name} | {med[0]:.2f} | {med[1]:.2f} | {med[2]:.2f} | "
              f"{med[3]:.0f} |")
    if "export imu" in results:
        runs = [export_reference(src, w("reference.parquet")) for _ in range(3)]
        rate, n = statistics.median(r[0] for r in runs), runs[0][1]
        ours = 720_000 * args.hours / statistics.median(r[0] for r in results["export imu"])
        print(f"\nexport reference: the mcap library's per-message path (make_reader, mcap_ros2's decoder, a "
              f"row per message, pandas, Parquet) on the first {n:,} messages, in this process, median of 3: "
              f"{rate:,.0f} msg/s; "
              f"armtrack export from a cold shell: {ours:,.0f} msg/s = {ours / rate:.1f}x")
    if floor:
        print("\n| floor | s | |")
        print("| --- | ---: | --- |")
    for name, (seconds, note) in floor.items():
        print(f"| {name} | {seconds:.2f} | {note} |")
    return 0


def export_reference(src: str, out: str, limit: int = 72_000) -> tuple[float, int]:
    """The mcap library's per-message path for what ``armtrack export`` does, on the first
    ``limit`` messages of /upper_arm/imu: messages/s (imports not counted)."""
    import pandas as pd
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    t0 = time.perf_counter()
    rows = []
    with open(src, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, _, message, m in reader.iter_decoded_messages(topics=["/upper_arm/imu"]):
            rows.append({
                "t_ns": m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, "log_time_ns": message.log_time,
                "orientation.w": m.orientation.w, "orientation.x": m.orientation.x,
                "orientation.y": m.orientation.y, "orientation.z": m.orientation.z,
                **{f"orientation_covariance[{i}]": v for i, v in enumerate(m.orientation_covariance)},
                "angular_velocity.x": m.angular_velocity.x, "angular_velocity.y": m.angular_velocity.y,
                "angular_velocity.z": m.angular_velocity.z,
                **{f"angular_velocity_covariance[{i}]": v for i, v in enumerate(m.angular_velocity_covariance)},
                "linear_acceleration.x": m.linear_acceleration.x, "linear_acceleration.y": m.linear_acceleration.y,
                "linear_acceleration.z": m.linear_acceleration.z,
                **{f"linear_acceleration_covariance[{i}]": v for i, v in enumerate(m.linear_acceleration_covariance)},
            })
            if len(rows) == limit:
                break
    pd.DataFrame(rows).to_parquet(out, index=False)
    os.unlink(out)
    return len(rows) / (time.perf_counter() - t0), len(rows)


def measure_floor(src: str, scratch: str, fused: str, repeat: int) -> dict[str, tuple[float, str]]:
    """What the machine needs for fuse's bytes and work, each a median of ``repeat``."""
    import hashlib

    import lz4.frame
    import numpy as np

    from armtrack.formats.mcap.reader import read_mcap
    from armtrack.pipeline.engine.source import open_indexed
    from armtrack.pipeline.fuse.bank import FilterBank, read_blocks, segment_feed
    from armtrack.pipeline.fuse.run import _job

    size_in, size_out = os.path.getsize(src), os.path.getsize(fused)
    out: dict[str, list] = {}

    def timed(name, fn):
        t0 = time.perf_counter()
        fn()
        out.setdefault(name, []).append(time.perf_counter() - t0)

    def dd_write():
        subprocess.run(["dd", "if=/dev/zero", f"of={scratch}", "bs=4M", f"count={size_out >> 22}", "conv=fsync"],
                       check=True, capture_output=True)

    def dd_read():
        subprocess.run(["dd", f"if={src}", "of=/dev/null", "bs=4M"], check=True, capture_output=True)

    def sha():
        h = hashlib.sha256()
        with open(src, "rb", buffering=0) as f:
            buf = bytearray(1 << 22)
            while n := f.readinto(buf):
                h.update(memoryview(buf)[:n])

    rec = read_mcap(src, (), keep_chunks=True)
    needed = {rec.channels[t].id for t in ("/upper_arm/imu", "/upper_arm/mag", "/forearm/imu", "/forearm/mag")}
    chunks = [c for c in rec.kept_chunks if set(c.ref.index_offsets) & needed]

    def decompress():
        with open(src, "rb") as f:
            for c in chunks:
                f.seek(c.ref.start)
                record = f.read(c.ref.length)
                head = 9 + 8 + 8 + 8 + 4
                n = int.from_bytes(record[head:head + 4], "little")
                lz4.frame.decompress(record[head + 4 + n + 8:])

    source = open_indexed(src)
    structure = source.rec
    feeds = {seg: segment_feed(source, seg, None) for seg in sorted(structure.segments)}
    has_mag = {seg: feed.topics["mag"] is not None for seg, feed in feeds.items()}
    blocks = list(read_blocks(source, feeds))
    for _ in range(repeat):
        timed("dd write", dd_write)
        os.unlink(scratch)
        timed("dd read (page cache)", dd_read)
        timed("sha256", sha)
        timed("lz4", decompress)
        for mode in ("on", "both"):
            job = _job(structure, mode, None, "armtrack", "auto")

            def filters():
                bank = FilterBank(sorted(structure.segments), has_mag, job)
                for b in blocks:
                    bank.push(b)
                bank.finish()

            timed(f"filters {mode}", filters)
    mb_out, mb_in = size_out / 1e6, size_in / 1e6
    med = {k: float(np.median(v)) for k, v in out.items()}
    unpacked = sum(c.ref.uncompressed_size for c in chunks) / 1e6
    return {
        f"write {mb_out:.0f} MB (dd, fsync)": (med["dd write"], f"{mb_out / med['dd write']:.0f} MB/s"),
        f"read {mb_in:.0f} MB (dd, page cache)": (med["dd read (page cache)"],
                                                   f"{mb_in / med['dd read (page cache)']:.0f} MB/s"),
        f"SHA-256 of {mb_in:.0f} MB (provenance)": (med["sha256"], "another core, beside the rest"),
        f"lz4 of fuse's {len(chunks)} chunks ({unpacked:.0f} MB out)": (med["lz4"], "with the frames' checksums"),
        "filters, --compensation on (both cores)": (med["filters on"], "inputs in memory"),
        "filters, --compensation both (both cores)": (med["filters both"], "inputs in memory"),
    }


if __name__ == "__main__":
    raise SystemExit(main())
