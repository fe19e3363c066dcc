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
another install's command (e.g. an earlier version's, for a before and after), and nothing else.

Then (not with ``--armtrack``: they measure this checkout) the start-up every such command pays before its first message, each in a new process of
this Python (medians of ``--repeat``): the interpreter with numpy, pyarrow and click imported;
export's own imports (numba among them); those plus numba's first call of a cached kernel
(numba loads its typing and lowering registries then, scipy.linalg among them); and what
``pyarrow.array`` costs the first time (it imports pandas, to look for pandas objects).

Last, the parts of the work on the 1 h topic, in this process (best of ``--repeat``): reading
the topic's chunks alone; pyarrow's Parquet writer on its 65,536-row blocks with the columns of
one value plain and zstd-compressed (as export writes them) or as dictionaries of one entry (as
before); and pyarrow's CSV writer with those columns as string arrays (as export) or dictionaries.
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
    "the interpreter, and pyarrow.array's first call": "import numpy, pyarrow.parquet, click; "
                                                      "pyarrow.array(numpy.zeros(3))",
}


def startup(repeat: int) -> None:
    """The start-up's parts, each in a new process (medians of ``repeat``)."""
    print(f"\nstart-up, in a new process each (medians of {repeat})")
    print("| what | wall s |")
    print("| --- | ---: |")
    for name, code in STARTUP.items():
        walls = [run([sys.executable, "-c", code])[0] for _ in range(repeat)]
        print(f"| {name} (`python -c \"{code}\"`) | {statistics.median(walls):.2f} |")


def parts(src: str, repeat: int) -> None:
    """The work's parts on the 1 h topic, in this process (best of ``repeat``)."""
    import numpy as np
    import pyarrow as pa
    import pyarrow.csv as pcsv
    import pyarrow.parquet as pq

    from armtrack.formats.mcap.topic_blocks import concatenate, constant_column, read_index, rows, topic_pieces
    from armtrack.formats.tables import export as te

    def best(fn) -> float:
        times = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
        return min(times)

    rec = read_index(src)
    next(topic_pieces(rec, TOPIC))  # numba's kernels loaded
    read = best(lambda: sum(len(p) for p in topic_pieces(rec, TOPIC)))
    whole = concatenate(list(topic_pieces(rec, TOPIC)))
    blocks = [te.flat_columns(rows(whole, slice(a, a + te.BLOCK_ROWS))) for a in range(0, len(whole), te.BLOCK_ROWS)]
    one = [name for name, col in blocks[0].items() if constant_column(col)]
    zeros = pa.Array.from_buffers(pa.int8(), te.BLOCK_ROWS, [None, pa.py_buffer(np.zeros(te.BLOCK_ROWS, np.int8))])

    def tables(one_value) -> list:
        return [pa.Table.from_arrays([one_value(col) if name in one else te._arrow(col) for name, col in b.items()],
                                     names=list(b)) for b in blocks]

    def dictionary(values):
        return lambda col: pa.DictionaryArray.from_arrays(zeros.slice(0, len(col)), values(col))

    def parquet(tabs, **options):
        def write():
            w = pq.ParquetWriter(pa.BufferOutputStream(), tabs[0].schema, store_schema=False, **options)
            for t in tabs:
                w.write_table(t, row_group_size=t.num_rows)
            w.close()
        return best(write)

    def csv(tabs):
        options = pcsv.WriteOptions(include_header=False, quoting_style="none")
        return best(lambda: [pcsv.write_csv(t, pa.BufferOutputStream(), options) for t in tabs])

    plain = tables(te._Repeated())
    as_dict = tables(dictionary(lambda col: te._arrow(col[:1])))
    texts = te._RepeatedText()
    as_text = tables(lambda col: texts(te._text(col[0]), len(col)))
    as_text_dict = tables(dictionary(lambda col: texts(te._text(col[0]), 1)))
    cid = rec.channels[TOPIC].id
    chunks = sum(cid in c.ref.index_offsets for c in rec.kept_chunks)
    figures = [
        (f"read {TOPIC}'s {chunks} chunks (of {len(rec.kept_chunks)}), a chunk at a time", read),
        ("Parquet: one-value columns plain, zstd (export)",
         parquet(plain, use_dictionary=False, compression={n: "zstd" if n in one else "snappy" for n in blocks[0]})),
        ("Parquet: one-value columns as dictionaries (before)", parquet(as_dict, use_dictionary=one)),
        ("CSV: one-value columns as string arrays (export)", csv(as_text)),
        ("CSV: one-value columns as dictionaries (before)", csv(as_text_dict)),
    ]
    print(f"\nthe work on {src}'s {TOPIC}: {len(whole):,} messages, {len(blocks)} blocks of {te.BLOCK_ROWS:,} rows, "
          f"{len(one)} of {len(blocks[0])} columns of one value (in this process, best of {repeat})")
    print("| part | s |")
    print("| --- | ---: |")
    for name, seconds in figures:
        print(f"| {name} | {seconds:.3f} |")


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
    if args.armtrack == "armtrack":
        startup(args.repeat)
        parts(src, args.repeat)
    return 0


if __name__ == "__main__":
    sys.exit(main())
