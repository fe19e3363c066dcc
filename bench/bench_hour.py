"""Benchmark of the stages on a long recording, each from a cold shell (a new process), as a user runs them.

    cd /tmp && python3 /path/to/armtrack/bench/bench_hour.py [--hours 1] [--repeat 5] [--work DIR]

The recording is ``armtrack simulate --motion slow --duration 3600*HOURS --rate 200 --profile
modern --seed 3`` (two IMUs, 11 topics), made once in ``--work`` and kept. Each round runs
every command once, in turn, so that the machine's noise falls on all alike; the figures are
medians over the rounds of the wall time, the user and system CPU time, and the peak RSS
(``wait4``'s ru_maxrss of the child). Outputs are removed before each run (replacing a large
file costs its unlink). ``--only`` picks commands by name.

The floor beside them: the disk (``dd`` of the input, and of a file of the output's size), the
input's SHA-256, and lz4 decompression of the chunks that fuse reads.
"""

from __future__ import annotations

import argparse
import os
import shlex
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
    commands = {
        "version": ["armtrack", "--version"],
        "fuse on": ["armtrack", "fuse", src, "-o", w("out.mcap"), "--compensation", "on", "-q"],
        "fuse both": ["armtrack", "fuse", src, "-o", w("out.mcap"), "--compensation", "both", "-q"],
        "fuse off": ["armtrack", "fuse", src, "-o", w("out.mcap"), "--compensation", "off", "-q"],
        "kinematics": ["armtrack", "kinematics", fused, "-o", w("out.mcap"), "-q"],
        "export imu": ["armtrack", "export", src, "--topic", "/upper_arm/imu", "-o", w("imu.parquet"), "-q"],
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
            results[name].append(run(cmd))
    print(f"\n| command | wall s | user s | sys s | peak RSS MB |  (medians of {args.repeat})")
    print("| --- | ---: | ---: | ---: | ---: |")
    for name, rows in results.items():
        med = [statistics.median(col) for col in zip(*rows)]
        print(f"| `{shlex.join(commands[name][:2])} ...` {name} | {med[0]:.2f} | {med[1]:.2f} | {med[2]:.2f} | "
              f"{med[3]:.0f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
