"""Benchmark of a study: many recordings through ``armtrack fuse`` on each engine, side by side.

    cd /tmp && python3 /path/to/armtrack/bench/bench_batch.py [--files 16] [--hours 1] [--repeat 3] [--work DIR]

The study: ``--files`` copies of one simulated recording (``simulate --motion slow --duration
3600*HOURS --rate 200 --profile modern --seed 3``; the same bytes in each, which changes no
work). Each round runs, in turn, from a cold shell:

- ``armtrack fuse STUDY/ -o OUT/ --compensation both -q --jobs 1`` (one process, file after file),
- the same with ``--jobs 2`` (two local processes),
- the same with ``--scheduler ADDRESS`` of a ``dask.distributed.LocalCluster`` with two worker
  processes (one thread each, started once for the whole benchmark, as a cluster is).

Medians over the rounds of the wall time; the outputs are removed and the disk synced before
each run (and once after the study is copied, with one fuse run first to fill numba's cache). Then the overhead per task: ``--tiny`` recordings of 10 s each, where the work of a
task is small beside what an engine adds, on the same three engines; the overhead is the
engine's time per task beyond the task's own (the ``seconds`` of batch.json), that is
``(wall * workers - sum of task seconds) / tasks``. And Dask's own round trip for a task that
does nothing.
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import time

from cold import run, start


def study(folder: str, source: str, files: int) -> None:
    os.makedirs(folder, exist_ok=True)
    for i in range(files):
        target = os.path.join(folder, f"subject{i:02d}.mcap")
        if not os.path.exists(target) or os.path.getsize(target) != os.path.getsize(source):
            shutil.copyfile(source, target)


def engines(address: str) -> dict[str, tuple[list[str], int]]:
    """Name -> (the options, the workers)."""
    return {"--jobs 1": (["--jobs", "1"], 1), "--jobs 2": (["--jobs", "2"], 2),
            "LocalCluster, 2 workers": (["--scheduler", address], 2)}


def fuse_batch(folder: str, out: str, options: list[str]) -> tuple[float, dict]:
    shutil.rmtree(out, ignore_errors=True)
    os.sync()
    wall = run(["armtrack", "fuse", folder, "-o", out, "--compensation", "both", "-q", *options])
    with open(os.path.join(out, "batch.json")) as f:
        summary = json.load(f)
    return wall, summary


def main(argv=None) -> int:
    def more(p):
        p.add_argument("--files", type=int, default=16)
        p.add_argument("--tiny", type=int, default=48)

    args, w = start(__doc__, "bench_batch", argv, 3, more)
    from distributed import Client, LocalCluster
    source = w(f"hour{args.hours:g}.mcap")
    if not os.path.exists(source):
        run(["armtrack", "simulate", "--motion", "slow", "--duration", str(int(3600 * args.hours)), "--rate", "200",
             "--profile", "modern", "--seed", "3", "-o", source, "-q"])
    study(w("study"), source, args.files)
    tiny = w("tiny.mcap")
    if not os.path.exists(tiny):
        run(["armtrack", "simulate", "--motion", "fast", "--duration", "10", "--seed", "1", "-o", tiny, "-q"])
    study(w("tiny_study"), tiny, args.tiny)
    os.sync()  # the copies' writes, done before anything is timed
    run(["armtrack", "fuse", source, "-o", w("warm.mcap"), "-q"])  # numba's cache filled, once
    os.remove(w("warm.mcap"))
    size = os.path.getsize(source) / 1e6
    print(f"study: {args.files} x {size:.0f} MB ({args.hours:g} h each); tiny: {args.tiny} x "
          f"{os.path.getsize(tiny) / 1e6:.1f} MB (10 s each)")

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=50) as cluster:
        by_engine = engines(cluster.scheduler_address)
        walls: dict[str, list[float]] = {name: [] for name in by_engine}
        task_s: dict[str, list[float]] = {name: [] for name in by_engine}
        for _ in range(args.repeat):
            for name, (options, _) in by_engine.items():
                wall, summary = fuse_batch(w("study"), w("out"), options)
                walls[name].append(wall)
                task_s[name].append(statistics.median(row["seconds"] for row in summary["files"]))
        shutil.rmtree(w("out"), ignore_errors=True)
        print(f"\n| engine | wall s, {args.files} files | s per file | median task s | x --jobs 1 |  (medians of {args.repeat})")
        print("| --- | ---: | ---: | ---: | ---: |")
        base = statistics.median(walls["--jobs 1"])
        for name in by_engine:
            m = statistics.median(walls[name])
            print(f"| {name} | {m:.1f} | {m / args.files:.2f} | {statistics.median(task_s[name]):.2f} | "
                  f"{base / m:.2f} |")

        print(f"\n| engine | wall s, {args.tiny} tiny files | median task s | overhead per task, ms |  (medians of "
              f"{args.repeat})")
        print("| --- | ---: | ---: | ---: |")
        for name, (options, workers) in by_engine.items():
            rows = []
            for _ in range(args.repeat):
                wall, summary = fuse_batch(w("tiny_study"), w("tiny_out"), options)
                seconds = [row["seconds"] for row in summary["files"]]
                rows.append((wall, statistics.median(seconds), (wall * workers - sum(seconds)) / len(seconds)))
            print(f"| {name} | {statistics.median(r[0] for r in rows):.2f} | {statistics.median(r[1] for r in rows):.3f} | "
                  f"{1000 * statistics.median(r[2] for r in rows):.0f} |")
        shutil.rmtree(w("tiny_out"), ignore_errors=True)

        with Client(cluster.scheduler_address) as client:
            client.submit(int, 0).result()
            rounds = []
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                client.gather(client.map(int, range(1000), pure=False))
                rounds.append((time.perf_counter() - t0) / 1000)
        print(f"\nDask's round trip for a task that does nothing (1,000 at once): {1e3 * statistics.median(rounds):.2f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
