"""Benchmark of ``armtrack export`` from a cold shell: messages per second and peak memory.

    cd /tmp && python3 /path/to/armtrack/bench/bench_export.py [--repeat 5] [--work DIR]
        [--file FILE_1H.mcap] [--long FILE_10H.mcap] [--armtrack EXECUTABLE]

The 1 h recording is ``armtrack simulate --motion session --duration 3600 --rate 200 --profile
modern --seed 3`` (two IMUs at 200 Hz, 11 topics, 555 MB), made once in ``--work`` and kept
(or ``--file``);
``--long`` names a longer one (the same with ``--duration 36000``, 5.5 GB), exported too, with
its time against the 1 h file's. Each command runs in a new process: ``armtrack export FILE
--topic /forearm/imu --format F -o OUT`` for Parquet and CSV, in rounds of both in turn, the
output removed and the disk synced before each; figures are medians over the rounds of the wall
time, user and system CPU time and peak RSS (``wait4``'s ru_maxrss of the child), and messages
per second are the rows the command says it exported over its wall time. ``--armtrack`` times
another install (e.g. an earlier version's, for a before and after).

Then the start-up every such command pays before its first message, each in a new process of
this Python (medians of ``--repeat``): the interpreter with numpy, pyarrow and click imported;
export's own imports (numba among them); and those plus numba's first call of a cached kernel
(numba loads its typing and lowering registries then, scipy.linalg among them).
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import statistics
import subprocess
import sys
import tempfile
import time

TOPIC = "/forearm/imu"
FORMATS = ("parquet", "csv")


def run(cmd: list[str]) -> tuple[float, float, float, float, int]:
    """(wall s, user s, system s, peak RSS MB, rows exported) of one command in a new process."""
    with tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        err.seek(0)
        said = err.read().decode(errors="replace")
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"failed: {shlex.join(cmd)}\n{said}")
    rows = re.search(r"exported (\d+) rows", said)
    return wall, usage.ru_utime, usage.ru_stime, usage.ru_maxrss / 1024, int(rows.group(1)) if rows else 0


def export_command(armtrack: str, src: str, fmt: str, out: str) -> list[str]:
    return [armtrack, "export", src, "--topic", TOPIC, "--format", fmt, "-o", out]


def measure(armtrack: str, src: str, work: str, repeat: int) -> dict[str, list]:
    """Per format, the runs of ``repeat`` rounds."""
    results: dict[str, list] = {fmt: [] for fmt in FORMATS}
    for _ in range(repeat):
        for fmt in FORMATS:
            out = os.path.join(work, f"export.{fmt}")
            if os.path.exists(out):
                os.unlink(out)
            os.sync()  # the last run's writes on the disk, not in the way of this one's
            results[fmt].append(run(export_command(armtrack, src, fmt, out)))
    for fmt in FORMATS:
        out = os.path.join(work, f"export.{fmt}")
        if os.path.exists(out):
            os.unlink(out)
    return results


def table(name: str, src: str, results: dict[str, list], repeat: int) -> dict[str, float]:
    """Print the medians; returns each format's median wall time."""
    print(f"\n{name}: {src}, {os.path.getsize(src) / 1e6:,.0f} MB (medians of {repeat})")
    print("| format | messages | wall s | user s | sys s | peak RSS MB | M msg/s |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    walls = {}
    for fmt, runs in results.items():
        wall, user, sys_s, rss = (statistics.median(col) for col in list(zip(*runs))[:4])
        rows = runs[0][4]
        walls[fmt] = wall
        print(f"| {fmt} | {rows:,} | {wall:.2f} | {user:.2f} | {sys_s:.2f} | {rss:.0f} | {rows / wall / 1e6:.2f} |")
    return walls


STARTUP = {
    "python, numpy, pyarrow.parquet, click": "import numpy, pyarrow.parquet, click",
    "export's imports (numba among them)": "import pyarrow.parquet, armtrack.cli.export",
    "those and numba's first kernel call": "import numpy, pyarrow.parquet, armtrack.cli.export; "
                                           "from armtrack.formats.mcap.records import index_messages; "
                                           "index_messages(numpy.frombuffer(bytes(64), numpy.uint8))",
}


def startup(repeat: int) -> None:
    """The start-up's parts, each in a new process (medians of ``repeat``)."""
    print(f"\nstart-up, in a new process each (medians of {repeat})")
    print("| what | wall s |")
    print("| --- | ---: |")
    for name, code in STARTUP.items():
        walls = [run([sys.executable, "-c", code])[0] for _ in range(repeat)]
        print(f"| {name} (`python -c \"{code}\"`) | {statistics.median(walls):.2f} |")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--work", default="bench_export")
    p.add_argument("--file", default=None, help="the 1 h recording, where it exists already")
    p.add_argument("--long", default=None, help="a longer recording (10 h) to export too")
    p.add_argument("--long-repeat", type=int, default=3)
    p.add_argument("--armtrack", default="armtrack", help="the armtrack executable to time")
    args = p.parse_args(argv)
    os.makedirs(args.work, exist_ok=True)
    print(f"command: {' '.join([os.path.basename(sys.executable)] + sys.argv)}")
    src = args.file or os.path.join(args.work, "session1h.mcap")
    if not os.path.exists(src):
        print("simulating", src, flush=True)
        subprocess.run([args.armtrack, "simulate", "--motion", "session", "--duration", "3600", "--rate", "200",
                        "--profile", "modern", "--seed", "3", "-o", src, "-q"], check=True)
    for fmt in FORMATS:
        print("timed:", shlex.join(export_command(args.armtrack, src, fmt, os.path.join(args.work, f"export.{fmt}"))))
    short = table("1 h", src, measure(args.armtrack, src, args.work, args.repeat), args.repeat)
    if args.long:
        walls = table("long", args.long, measure(args.armtrack, args.long, args.work, args.long_repeat),
                      args.long_repeat)
        for fmt in FORMATS:
            print(f"{fmt}: long / 1 h wall = {walls[fmt] / short[fmt]:.1f}x")
    startup(args.repeat)
    return 0


if __name__ == "__main__":
    sys.exit(main())
