"""The live view beside a recording: its own thread, behind a bounded queue.

The capture's loop hands each parsed block to :meth:`LiveView.offer`, which never waits: when the
live side has fallen :data:`QUEUE_BLOCKS` blocks behind, the block is dropped and counted, and
the recording goes on as if nobody watched (what is recorded never depends on the view). A
replay has nothing to protect and waits instead (``wait=True``): every block is shown.

The thread runs ``consume(block)`` for each block (the live arm's push), and ``idle()`` when
no block has come for ``idle_s`` and at the end (the live arm's :meth:`flush`); with ``merge``, the
blocks waiting when it comes for the next are merged into one first (``merge(blocks)``), so
that a live side behind by a few blocks catches up at the cost of one; ``interval_s`` spaces
the pushes (each costs about the same, whatever its size), and with ``cpu_share`` (of one
core) the pushes rest long enough that the live side's thread stays within that share on
average: a push dearer than the others (the live arm's every few) is paid for by the cheaper
ones around it, within :data:`CPU_CREDIT_S`, rather than by a long rest after it. The view's
latency then grows on a slow or busy machine, and the recording keeps its share. An error
there stops the view, not the recording, and is told at the end.
"""

from __future__ import annotations

import queue
import threading
import time

import numpy as np

#: blocks waiting for the live side at most (about 2-5 s of a capture's blocks)
QUEUE_BLOCKS = 100
#: s of CPU the live side may have spent under its share and spend later at most (a burst)
CPU_CREDIT_S = 0.02
#: pushes over which what is owed to the share is rested: a dear push (the arm's every few)
#: spaces the next ones a little, rather than leaving one long gap in the view
CPU_SPREAD = 4
_END = object()


class CpuBudget:
    """A share of one core (``share``) kept on average over pushes: CPU spent under it is kept
    as a credit of ``credit_s`` at most, so that a push dearer than most costs no longer rest,
    and what is spent over it is rested over the next :data:`CPU_SPREAD` pushes."""

    def __init__(self, share: float, credit_s: float = CPU_CREDIT_S):
        self.share, self.credit_s = share, credit_s
        self.owed_s = -credit_s  # CPU time spent over the share so far (negative: under it), s

    def rest(self, used_s: float, elapsed_s: float) -> float:
        """s to rest after a push that took ``used_s`` of CPU, ``elapsed_s`` after the end of the one before."""
        self.owed_s = max(-self.credit_s, self.owed_s + used_s - self.share * elapsed_s)
        return max(0.0, self.owed_s / self.share / CPU_SPREAD)


class LiveView:
    """``consume(block)`` on a thread of its own, for every block offered (or dropped: see the
    module docstring)."""

    def __init__(self, consume, *, wait: bool = False, merge=None, interval_s: float = 0.0,
                 cpu_share: float | None = None, idle=None, idle_s: float = 0.05):
        self.consume = consume
        self.idle, self.idle_s = idle, idle_s
        self.wait = wait
        self.merge = merge
        self.interval_s = interval_s
        self.cpu_share = cpu_share
        self.spacing_s: list[float] = []  # the spacing each push was given, s
        self.cpu_s = 0.0  # CPU time the pushes took, s
        self.budget = CpuBudget(cpu_share) if cpu_share else None
        self.started = self.last = time.monotonic()
        self.ended: float | None = None
        self.queue: queue.Queue = queue.Queue(QUEUE_BLOCKS)
        self.offered = self.dropped = self.shown = 0
        self.failure: BaseException | None = None
        self.thread = threading.Thread(target=self._run, name="armtrack-live", daemon=True)
        self.thread.start()

    def offer(self, block) -> None:
        """Queue a block for the live side (never waits unless ``wait``; a full queue drops it)."""
        self.offered += 1
        if self.failure is not None:
            self.dropped += 1
            return
        try:
            if self.wait:
                self.queue.put(block)
            else:
                self.queue.put_nowait(block)
        except queue.Full:
            self.dropped += 1

    def _run(self) -> None:
        while True:
            try:
                blocks = [self.queue.get(timeout=self.idle_s if self.idle is not None else None)]
            except queue.Empty:
                self._idle()
                continue
            started, cpu = time.monotonic(), time.thread_time()
            while self.merge is not None and blocks[-1] is not _END:
                try:
                    blocks.append(self.queue.get_nowait())
                except queue.Empty:
                    break
            end = blocks[-1] is _END
            blocks = blocks[:-1] if end else blocks
            if blocks and self.failure is None:
                self._show(blocks)
            if end:
                self._idle()
                self.cpu_s += time.thread_time() - cpu
                self.ended = time.monotonic()
                return
            now = time.monotonic()
            used = time.thread_time() - cpu
            self.cpu_s += used
            rest = started + self.interval_s - now
            if self.budget is not None:
                rest = max(rest, self.budget.rest(used, now - self.last))
            self.last = now
            self.spacing_s.append(now - started + max(rest, 0.0))
            if rest > 0:  # let the next blocks gather: each push costs the same, small or large
                time.sleep(rest)

    def _idle(self) -> None:
        """Nothing came for ``idle_s`` (or the end came): ``idle()``, what was held back shown."""
        if self.idle is None or self.failure is not None:
            return
        cpu = time.thread_time()
        try:
            self.idle()
        except Exception as e:  # noqa: BLE001 - the view stops; the recording must not
            self.failure = e
        self.cpu_s += time.thread_time() - cpu

    def _show(self, blocks: list) -> None:
        for block in [self.merge(blocks)] if self.merge is not None else blocks:
            try:
                self.consume(block)
            except Exception as e:  # noqa: BLE001 - the view stops; the recording must not
                self.failure = e
                return
        self.shown += len(blocks)

    def close(self, timeout_s: float = 5.0) -> None:
        """Let the blocks queued through (for ``timeout_s`` at most: the recording is complete,
        and does not wait for its view), then stop the thread."""
        end = time.monotonic() + timeout_s
        try:
            self.queue.put(_END, timeout=timeout_s)
        except queue.Full:
            return  # the thread (a daemon) ends with the process
        self.thread.join(max(0.0, end - time.monotonic()))

    def summary(self) -> str:
        text = f"live view: {self.shown} of {self.offered} blocks shown"
        if self.dropped:
            text += f", {self.dropped} dropped (the live side fell behind; the recording has them all)"
        waiting = self.offered - self.dropped - self.shown
        if waiting and self.failure is None:
            text += f", {waiting} not yet shown when it ended"
        if self.spacing_s:
            text += f", a push every {1e3 * float(np.median(self.spacing_s)):.0f} ms (median)"
            wall = (self.ended or time.monotonic()) - self.started
            text += f", {100 * self.cpu_s / wall:.1f} % of a core"
        if self.failure is not None:
            text += f"; it stopped: {type(self.failure).__name__}: {self.failure}"
        return text
