"""Waiting for a process to open a terminal: what the capture tests and bench/bench_live.py share."""

from __future__ import annotations

import os
import time


def wait_until_open(proc, tty: str, timeout: float = 30.0, settle_s: float = 0.3) -> bool:
    """Wait until the process ``proc`` (a Popen) holds the terminal ``tty`` open, and ``settle_s``
    longer, for its settings: bytes written before it opens the port are flushed by the open,
    never seen, and a loaded machine starts a process late (a fixed 1.5 s once lost the first 12 %
    of the frames so). False where it was not seen open: it ended, the time ran out, or there is
    no /proc."""
    end = time.monotonic() + timeout
    fds = f"/proc/{proc.pid}/fd"
    while time.monotonic() < end and proc.poll() is None:
        try:
            if any(os.path.realpath(os.path.join(fds, fd)) == tty for fd in os.listdir(fds)):
                time.sleep(settle_s)
                return True
        except OSError:
            pass
        time.sleep(0.05)
    return False
