"""Where ``armtrack report``'s time goes, part by part, in one process: the floor account's figures.

    cd /tmp && python3 /path/to/armtrack/bench/bench_report_parts.py KINEMATICS.mcap [--repeat 3]

Each round, in this order (medians of ``--repeat`` rounds; s):

- ``imports``: armtrack's report modules (the CLI's own start-up is not in it);
- ``pass``: :func:`armtrack.pipeline.report.data.read_report_data`, its wall time, the CPU of the
  reading thread (read, decompress, decode: the engine's read-ahead) and of the thread that joins
  and sums (this one);
- ``matplotlib``: its import (the command does it on a thread during the pass);
- ``figures, here`` and ``figures, two processes``: every figure one after the other, then as the
  command draws them (:mod:`armtrack.pipeline.report.drawing`: a forked copy draws about half),
  wall and CPU (this process's and its children's).

The rounds after the first find matplotlib loaded and numba's kernels in memory: the first
round's ``imports`` and ``pass`` are the ones a cold command pays.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import time


def _cpu_with_children() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _round(path: str) -> dict[str, float]:
    out: dict[str, float] = {}
    t = time.perf_counter()
    import armtrack.pipeline.engine.read_ahead as read_ahead
    from armtrack.pipeline.report import drawing, figures
    from armtrack.pipeline.report.data import read_report_data

    out["imports"] = time.perf_counter() - t

    reader_cpu = []
    produce = read_ahead.read_ahead

    def timed(blocks, depth=2):
        def on_the_reading_thread():
            start = time.thread_time()
            yield from blocks
            reader_cpu.append(time.thread_time() - start)
        yield from produce(on_the_reading_thread(), depth)

    import armtrack.pipeline.engine.joined as joined

    joined.read_ahead = timed
    try:
        t, c = time.perf_counter(), time.thread_time()
        data = read_report_data(path)
        out["pass wall"], out["pass, joining thread CPU"] = time.perf_counter() - t, time.thread_time() - c
        out["pass, reading thread CPU"] = sum(reader_cpu)
    finally:
        joined.read_ahead = produce

    t = time.perf_counter()
    figures._pyplot()
    out["matplotlib"] = time.perf_counter() - t

    jobs = figures.figure_jobs(data)
    may_fork = drawing._may_fork
    for name, fork in (("figures, here", False), ("figures, two processes", True)):
        drawing._may_fork = may_fork if fork else (lambda: False)
        try:
            t, c = time.perf_counter(), _cpu_with_children()
            drawing.draw_figures(jobs)
            out[f"{name} wall"], out[f"{name} CPU"] = time.perf_counter() - t, _cpu_with_children() - c
        finally:
            drawing._may_fork = may_fork
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("input", help="a kinematics (or fused) MCAP file")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    rounds = [_round(args.input) for _ in range(args.repeat)]
    print(f"{'part':<34} {'first':>7} {'median':>7}  (s, {args.repeat} rounds)")
    for key in rounds[0]:
        print(f"{key:<34} {rounds[0][key]:7.2f} {statistics.median(r[key] for r in rounds):7.2f}")


if __name__ == "__main__":
    main()
