"""Progress on stderr for long work: only when stderr is a terminal, and never with -q."""

from __future__ import annotations

import sys
import time


class Progress:
    """``progress("fusing forearm")`` prints ``armtrack fuse: fusing forearm (1.2 s)``."""

    def __init__(self, command: str, quiet: bool):
        self.command = command
        self.enabled = not quiet and sys.stderr.isatty()
        self.start = time.perf_counter()

    def __call__(self, step: str) -> None:
        if self.enabled:
            elapsed = time.perf_counter() - self.start
            print(f"armtrack {self.command}: {step} ({elapsed:.1f} s)", file=sys.stderr, flush=True)


class BatchProgress:
    """One line for a batch on stderr, rewritten as files finish (only on a terminal, never with
    -q): ``armtrack fuse: 3/16 files, 1 failed, about 2 min left``."""

    def __init__(self, command: str, total: int, quiet: bool, stream=None):
        self.command = command
        self.total = total
        self.stream = stream or sys.stderr
        self.enabled = not quiet and self.stream.isatty()
        self.start = time.perf_counter()
        self.done = self.failed = self.skipped = 0

    def note(self, text: str) -> None:
        """A line of its own above the progress line (where the cluster's dashboard is)."""
        if self.enabled:
            print(f"\rarmtrack {self.command}: {text}", file=self.stream, flush=True)

    def __call__(self, outcome) -> None:
        self.done += 1
        self.failed += outcome.status == "failed"
        self.skipped += outcome.status == "skipped"
        if self.enabled:
            print(f"\r{self.line()}\x1b[K", end="" if self.done < self.total else "\n", file=self.stream, flush=True)

    def line(self) -> str:
        parts = [f"armtrack {self.command}: {self.done}/{self.total} files"]
        if self.failed:
            parts.append(f"{self.failed} failed")
        if self.skipped:
            parts.append(f"{self.skipped} skipped")
        ran = self.done - self.skipped
        left = self.total - self.done
        if left and ran:
            per_file = (time.perf_counter() - self.start) / ran
            parts.append(f"about {_duration(per_file * left)} left")
        elif not left:
            parts.append(f"in {_duration(time.perf_counter() - self.start)}")
        return ", ".join(parts)


def _duration(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 90 * 60:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"
