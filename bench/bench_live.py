"""Benchmark of the live view: two sensors at 200 Hz over a pty into ``armtrack capture --live``.

    cd /tmp && python3 /path/to/armtrack/bench/bench_live.py [--seconds 30] [--step-ms 5]

A simulated session (``armtrack simulate --rate 200 --profile paper --seed 1``) is streamed as
the modules' frames (:func:`armtrack.pipeline.capture.emulate.frame_stream`, what ``armtrack
emulate`` sends) into a pty, each frame written when its device time comes, in ``--step-ms``
steps, while ``armtrack capture --port PTY --live`` records it and a Foxglove WebSocket client
(tests/live_client.py) subscribes to every topic and reads the orientations.

1. Latency of each fused message (``/upper_arm/orientation``, ``/forearm/orientation``): its
   arrival at the client less (a) its log time, which is the frame's host stamp (the device time
   on the host's clock, :class:`armtrack.device.host_clock.HostClock`), and (b) the time this
   process wrote the frame into the pty; p50, p99 and max, ms. The k-th message of a segment is
   its k-th frame (the filter gives every sample, none is dropped here). The first
   ``--settle`` seconds are left out: the filter starts once it has 2 s of samples (the initial
   attitude), and gives those at once.
With ``--push-cost``, instead: the CPU time of each push of the live capture's arm, in this
process (a client subscribed to the layout's topics in a thread beside it), fed the frames'
samples in 10 ms batches as a capture parses them: p50, mean and p99 over the pushes after the
first 6 s, ms (robust to the machine's load, unlike the latency).

2. The capture process's CPU time (user + system, from ``/proc``) as a % of one core over the
   steady wall time (after ``--settle``) and over the whole run (the kernel's accounting of the
   finished child, start-up and the final write included), with and without ``--live`` (the
   client subscribed to the layout's topics, or to every topic); with ``--live``, split by
   thread: the capture's loop (main), the live side's, foxglove-sdk's server threads.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests"))

from live_client import Client, address_of  # noqa: E402
from pty_wait import wait_until_open  # noqa: E402

ORIENTATIONS = ("/upper_arm/orientation", "/forearm/orientation")


def _opened(proc, tty: str) -> None:
    """Wait until the capture holds the pty open (bytes written before are flushed by the open)."""
    if not wait_until_open(proc, tty, timeout=60.0, settle_s=0.5):
        raise RuntimeError("the capture did not open the pty")


def _cpu_s(pid: int) -> float:
    """User + system CPU time of a running process so far, s (/proc/PID/stat)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _thread_cpu_s(pid: int) -> dict[str, float]:
    """User + system CPU time of each thread of a running process so far, s, by kind: the main
    thread (the capture's loop), the live side's thread, and foxglove-sdk's server threads."""
    out = {"main": 0.0, "live": 0.0, "server": 0.0}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/stat") as f:
                text = f.read()
        except OSError:
            continue
        name = text[text.index("(") + 1:text.rindex(")")]
        fields = text.rsplit(")", 1)[1].split()
        kind = "main" if int(tid) == pid else "server" if name.startswith("tokio") else "live"
        out[kind] += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    return out


def _stream(master: int, data: bytes, t_dev: np.ndarray, step_s: float, pid: int, settle_s: float):
    """Write each 31-byte frame when its device time comes, in steps: the wall time (time_ns) at
    which each frame was written, and the process's CPU time (s, per kind of thread:
    :func:`_thread_cpu_s`) and the wall time from ``settle_s`` after the start to the end of the
    stream (s)."""
    written_at = np.zeros(len(t_dev), np.int64)
    t0 = time.monotonic()
    done = 0
    steady = None
    for step in np.arange(step_s, t_dev[-1] + 2 * step_s, step_s):
        if steady is None and step >= settle_s:
            steady = (_cpu_s(pid), time.monotonic(), _thread_cpu_s(pid))
        due = int(np.searchsorted(t_dev, step - t_dev[0], side="right"))
        if due > done:
            os.write(master, data[31 * done:31 * due])
            written_at[done:due] = time.time_ns()
            done = due
        delay = t0 + step - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    threads = {k: v - steady[2][k] for k, v in _thread_cpu_s(pid).items()}
    return written_at, (_cpu_s(pid) - steady[0], threads), time.monotonic() - steady[1]


def _layout_topics(channels) -> list[str]:
    """The advertised topics that foxglove/armtrack_layout.json shows, and the orientations."""
    with open(os.path.join(HERE, "..", "foxglove", "armtrack_layout.json")) as f:
        text = f.read()
    return sorted({t for t in channels if f'"{t}"' in text or f'"{t}.' in text} | set(ORIENTATIONS))


def _run(sim: str, d: str, seconds: float, step_s: float, subscribe: str | None, settle_s: float):
    live = subscribe is not None
    from armtrack.device.wire_profile import WireProfile
    from armtrack.pipeline.capture.emulate import frame_stream

    data, module, t_dev, _ = frame_stream(sim, WireProfile.from_device("paper"))
    keep = t_dev < t_dev[0] + seconds
    frames = np.frombuffer(data, np.uint8).reshape(-1, 31)[keep]
    data, module, t_dev = frames.tobytes(), module[keep], t_dev[keep]
    master, slave = os.openpty()
    tty = os.ttyname(slave)
    out = os.path.join(d, f"live_{subscribe}.mcap")
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    args = ["armtrack", "capture", "--port", tty, "-o", out] + (["--live", "--live-port", "0"] if live else [])
    t_start = time.monotonic()
    proc = subprocess.Popen(args, stderr=subprocess.PIPE, cwd=d)
    got: list = []
    client = None
    if live:
        url, _ = address_of(proc)
        client = Client(url)
        client.wait_for(ORIENTATIONS)
        client.subscribe(sorted(client.channels) if subscribe == "all" else _layout_topics(client.channels))
    _opened(proc, tty)
    reader = None
    if client is not None:
        def read():
            while proc.poll() is None:
                got.extend(m for m in client.messages(10_000, timeout=1.0) if m[0] in ORIENTATIONS)
        reader = threading.Thread(target=read, daemon=True)
        reader.start()
    written_at, steady_cpu, steady_wall = _stream(master, data, t_dev, step_s, proc.pid, settle_s)
    time.sleep(1.0)
    proc.send_signal(2)
    err = proc.communicate(timeout=120)[1].decode()
    wall = time.monotonic() - t_start
    if reader is not None:
        reader.join(10)
        client.close()
    os.close(master)
    os.close(slave)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if proc.returncode != 0:
        raise RuntimeError(err)
    return cpu, wall, steady_cpu, steady_wall, got, module, t_dev, written_at, err


def _push_cost(sim: str, seconds: float) -> None:
    """Print the CPU time of each push of a LiveCapture's arm (see the module docstring)."""
    from armtrack.device.wire_profile import WireProfile
    from armtrack.formats.wire.binary import FrameParser
    from armtrack.formats.wire.samples import frames_to_samples
    from armtrack.pipeline.capture.emulate import frame_stream
    from armtrack.pipeline.live.capture import LiveCapture

    wire = WireProfile.from_device("paper")
    data, _, t_dev, _ = frame_stream(sim, wire)
    keep = t_dev < t_dev[0] + seconds
    samples = frames_to_samples(FrameParser().feed(np.frombuffer(data, np.uint8).reshape(-1, 31)[keep].tobytes()),
                                wire)
    t_dev = t_dev[keep] - t_dev[0]
    live = LiveCapture(wire, "paper", port=0, say=lambda text: None)
    live.view.close()  # pushed here, by hand
    client = Client(f"ws://127.0.0.1:{live.server.port}")
    client.wait_for(ORIENTATIONS)
    client.subscribe(_layout_topics(client.channels))
    time.sleep(0.5)
    done = threading.Event()

    def read():  # as a client would: what it is sent, read as it comes
        while not done.is_set():
            client.messages(10_000, timeout=0.5)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    costs, start = [], 0
    host_ns = time.time_ns()
    for end in np.searchsorted(t_dev, np.arange(0.01, seconds, 0.01)):
        if end <= start:
            continue
        cpu = time.thread_time()
        live._show((samples.select(np.arange(start, end)), host_ns + int(t_dev[end - 1] * 1e9)))
        costs.append(time.thread_time() - cpu)
        start = end
        time.sleep(0.008)  # the view's spacing, about
    done.set()
    reader.join(5)
    client.close()
    live.server.stop()
    ms = 1e3 * np.array(costs[600:])
    print(f"\na push of the live capture's arm (2 sensors x 200 Hz, 10 ms of samples, the layout's topics "
          f"watched), {len(ms)} pushes after the first 6 s: CPU p50 {np.median(ms):.2f} ms, mean {ms.mean():.2f} ms, "
          f"p99 {np.percentile(ms, 99):.2f} ms")


def _percentiles(x_ms: np.ndarray) -> str:
    p50, p99 = np.percentile(x_ms, [50, 99])
    return f"p50 {p50:.1f} ms, p99 {p99:.1f} ms, max {x_ms.max():.1f} ms"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=30.0, help="s of frames streamed per run")
    p.add_argument("--step-ms", type=float, default=5.0, help="ms between writes into the pty")
    p.add_argument("--settle", type=float, default=5.0, help="s at the start left out of the latency")
    p.add_argument("--push-cost", action="store_true", help="measure the CPU time of a push in-process instead")
    args = p.parse_args(argv)
    print(f"command: {' '.join([os.path.basename(sys.executable)] + sys.argv)}")
    print(f"load average at the start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    with tempfile.TemporaryDirectory() as d:
        sim = os.path.join(d, "sim.mcap")
        subprocess.run(["armtrack", "simulate", "--motion", "session", "--rate", "200", "--profile", "paper",
                        "--seed", "1", "-o", sim], check=True, capture_output=True)
        if args.push_cost:
            _push_cost(sim, args.seconds)
            return 0
        runs = {what: _run(sim, d, args.seconds, args.step_ms / 1e3, what, args.settle)
                for what in (None, "layout", "all")}
    print(f"\n2 sensors x 200 Hz over a pty for {args.seconds:g} s, written in {args.step_ms:g} ms steps")
    for what, label in ((None, "without --live"), ("layout", "--live, the layout's topics watched"),
                        ("all", "--live, every topic watched")):
        cpu, wall, (steady_cpu, threads), steady_wall, *_, err = runs[what]
        print(f"  capture CPU {label}: {100 * steady_cpu / steady_wall:.1f} % of one core after the first "
              f"{args.settle:g} s ({steady_cpu:.2f} s over {steady_wall:.1f} s)" + ("" if what is None else
                                                                                     " (target <= 30 %)")
              + f"; {100 * cpu / wall:.1f} % over the whole run, start-up and final write included")
        if what is not None:
            print("    threads: " + ", ".join(f"{k} {100 * v / steady_wall:.1f} %" for k, v in threads.items()))
            print("    " + next((line for line in err.splitlines() if line.startswith("live view:") and "blocks" in line),
                              ""))
    print(f"  load average at the end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    *_, got, module, t_dev, written_at, _ = runs["layout"]
    print("  latency, the layout's topics watched:")
    for topic, mid in zip(ORIENTATIONS, (1, 2)):
        mine = [(t, arrived) for name, t, _, arrived in got if name == topic]
        frames = np.flatnonzero(module == mid)
        if not mine:
            print(f"  {topic}: no message")
            continue
        stamps = np.array([t for t, _ in mine], np.int64)
        arrived = np.array([a for _, a in mine], np.int64)
        k = min(len(mine), len(frames))
        settled = t_dev[frames[:k]] >= t_dev[0] + args.settle
        from_stamp = (arrived[:k] - stamps[:k])[settled] / 1e6
        from_write = (arrived[:k] - written_at[frames[:k]])[settled] / 1e6
        print(f"  {topic}: {len(mine)} messages of {len(frames)} frames; after the first {args.settle:g} s "
              f"({settled.sum()} messages):")
        print(f"    from the frame's host stamp (its log time): {_percentiles(from_stamp)} (target p99 <= 20 ms)")
        print(f"    from the frame's write into the pty:        {_percentiles(from_write)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
