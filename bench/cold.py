"""What the cold-shell benchmarks share: a command's wall time in a new process, and their
common options (--hours, --repeat, --work) and working folder."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time


def run(cmd: list[str]) -> float:
    """Wall seconds of ``cmd`` in a new process; a failure stops the benchmark with its stderr."""
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"failed: {' '.join(cmd)}\n{proc.stderr}")
    return wall


def start(doc: str, work: str, argv, repeat: int, more=None):
    """Parse --hours, --repeat, --work (and what ``more(parser)`` adds); make the folder; print
    the command. Returns (args, path-in-work-folder function)."""
    p = argparse.ArgumentParser(description=doc.splitlines()[0])
    p.add_argument("--hours", type=float, default=1.0)
    p.add_argument("--repeat", type=int, default=repeat)
    p.add_argument("--work", default=work)
    if more is not None:
        more(p)
    args = p.parse_args(argv)
    os.makedirs(args.work, exist_ok=True)
    print(f"command: {' '.join([os.path.basename(sys.executable)] + sys.argv)}")
    return args, lambda name: os.path.join(args.work, name)
