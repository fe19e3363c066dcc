"""The report's figures drawn on two cores: a forked copy of this process draws about half.

matplotlib draws on one core, and its drawing is the longest part of a report after the pass
over the recording (about 3 s of CPU for an hour's nine figures): the pass's reading thread has
finished by then and its core is idle. A fork shares the series already in memory and the
matplotlib already imported, so the copy starts at once; it sends back only PNG bytes. The
figures are the same either way: each is drawn by the same function from the same series.

The fork is taken only where it is safe and can help: a ``fork`` start method, more than one
processor allowed, a process with one thread (a fork copies the locks other threads hold) and
not itself a daemonic worker (which may have no children). Otherwise the figures are drawn here,
one after the other.
"""

from __future__ import annotations

import multiprocessing
import os
import threading
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass


@dataclass(frozen=True)
class FigureJob:
    """One figure: ``draw(*args)`` gives its PNG bytes; ``cost``: its drawing time relative to a
    one-panel figure's (to share the work out evenly)."""

    name: str
    draw: Callable[..., bytes]
    args: tuple
    cost: float = 1.0


def draw_figures(jobs: list[FigureJob]) -> dict[str, bytes]:
    """Every job's PNG bytes, by name, in the jobs' order."""
    theirs = _share(jobs) if len(jobs) > 1 and _may_fork() else []
    if not theirs:
        return {job.name: job.draw(*job.args) for job in jobs}
    names = {job.name for job in theirs}
    with ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("fork")) as pool:
        future = pool.submit(_draw_all, theirs)
        drawn = {job.name: job.draw(*job.args) for job in jobs if job.name not in names}
        drawn.update(zip((job.name for job in theirs), future.result()))
    return {job.name: drawn[job.name] for job in jobs}


def _draw_all(jobs: list[FigureJob]) -> list[bytes]:
    return [job.draw(*job.args) for job in jobs]


def _share(jobs: list[FigureJob]) -> list[FigureJob]:
    """The jobs for the other process: the costliest first, each to the one with less so far."""
    here = there = 0.0
    theirs = []
    for job in sorted(jobs, key=lambda j: -j.cost):
        if there < here:
            theirs.append(job)
            there += job.cost
        else:
            here += job.cost
    return theirs


def _may_fork() -> bool:
    allowed = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    return ("fork" in multiprocessing.get_all_start_methods() and allowed > 1
            and threading.active_count() == 1 and not multiprocessing.current_process().daemon)
