"""Benchmark of ``armtrack merge`` on two long recordings, against reading and writing them.

    cd /tmp && python3 /path/to/armtrack/bench/bench_merge.py [--hours 1] [--repeat 5] [--work DIR]

The pair: ``simulate --motion swing+slow --duration 1800*HOURS --rate 200 --profile modern
--seed 3 --split-clocks --clock forearm=7.3,-65 --sync-taps`` (one file per module, each on its
own clock). Each round, from a cold shell: ``armtrack merge`` with ``--sync tap`` and with
``--sync motion``; then, in a new process too, what merge cannot do without: read both files
the same way (raw blocks, the IMU topics decoded) and write their messages, unmapped, into one
file. Merge's own work is the difference. Medians of the rounds; outputs removed and the
disk synced before each run. The recovered clocks are printed beside the true ones.
"""

from __future__ import annotations

import json
import os
import statistics
import sys

from cold import run, start

READ_AND_WRITE = """
import sys
from armtrack.formats.mcap.reader import read_mcap
from armtrack.formats.mcap.writer import McapWriter
from armtrack.formats.output import atomic_output
recs = [read_mcap(p, (), raw=True, hash_input=True, types=["sensor_msgs/msg/Imu"]) for p in sys.argv[2:]]
with atomic_output(sys.argv[1]) as f:
    w = McapWriter(f)
    for rec in recs:
        for topic, ch in rec.channels.items():
            s = ch.schema
            cid = w.add_channel(topic, s.name, s.encoding, s.data, ch.message_encoding, ch.metadata)
            w.write_block(cid, rec.raw[topic])
    w.finish()
"""


def main(argv=None) -> int:
    args, w = start(__doc__, "bench_merge", argv, 5)
    pair = w(f"pair{args.hours:g}")
    if not os.path.exists(os.path.join(pair, "forearm.mcap")):
        run(["armtrack", "simulate", "--motion", "swing+slow", "--duration", str(int(1800 * args.hours)), "--rate", "200",
             "--profile", "modern", "--seed", "3", "--split-clocks", "--clock", "forearm=7.3,-65", "--sync-taps",
             "-q", "-o", pair])
    files = [os.path.join(pair, "upper_arm.mcap"), os.path.join(pair, "forearm.mcap")]
    sizes = [os.path.getsize(f) / 1e6 for f in files]
    print(f"pair: {' + '.join(f'{s:.0f}' for s in sizes)} MB ({args.hours:g} h each)")
    out = w("merged.mcap")
    commands = {
        "merge --sync tap": ["armtrack", "merge", *files, "--sync", "tap", "-q", "-o", out],
        "merge --sync motion": ["armtrack", "merge", *files, "--sync", "motion", "-q", "-o", out],
        "read and write only": [sys.executable, "-c", READ_AND_WRITE, out, *files],
    }
    walls: dict[str, list[float]] = {name: [] for name in commands}
    clocks = {}
    for _ in range(args.repeat):
        for name, cmd in commands.items():
            if os.path.exists(out):
                os.remove(out)
            os.sync()
            walls[name].append(run(cmd))
            if name.startswith("merge"):
                from armtrack.formats.mcap.reader import read_mcap

                rec = read_mcap(out, ())
                clocks[name] = next(f for f in json.loads(rec.metadata_records("armtrack.merge")[0]["files"])
                                    if f["method"] != "reference")
    os.remove(out)
    base = statistics.median(walls["read and write only"])
    print(f"\n| command | wall s | beyond reading and writing, s |  (medians of {args.repeat})")
    print("| --- | ---: | ---: |")
    for name in commands:
        m = statistics.median(walls[name])
        print(f"| `{name}` | {m:.2f} | {m - base:+.2f} |")
    print("\ntrue: offset +7.300000 s, drift -65.00 ppm")
    for name, c in clocks.items():
        print(f"{name}: offset {c['offset_s']:+.6f} s, drift {c['drift_ppm']:+.2f} ppm, residual "
              f"{c['residual_ms']:.3f} ms, {c['events']} events")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
