"""Blocks made on another thread while the stage works on the ones before."""

from __future__ import annotations

import queue
import threading


def read_ahead(blocks, depth: int = 2):
    """The items of the iterator ``blocks``, made on another thread up to ``depth`` ahead (lz4 and
    the decoding kernels release the GIL), so that reading overlaps filtering and writing; an
    exception there is raised here, in order; stopping early stops the thread."""
    items: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()
    end = object()

    def produce():
        try:
            for item in blocks:
                while not stop.is_set():
                    try:
                        items.put((item, None), timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if stop.is_set():
                    return
            items.put((end, None))
        except BaseException as e:  # noqa: BLE001 - handed to the consumer, which raises it
            items.put((end, e))

    thread = threading.Thread(target=produce, name="armtrack-read", daemon=True)
    thread.start()
    try:
        while True:
            item, error = items.get()
            if error is not None:
                raise error
            if item is end:
                return
            yield item
    finally:
        stop.set()
        thread.join()


def import_behind(*modules: str) -> None:
    """Import ``modules``, which a later step needs, on another thread now: a pass that reads
    leaves a core idle, and the step after it would otherwise wait for the import (scipy.optimize
    takes about 0.5 s). Python's import lock makes the step's own import wait for this one."""
    import importlib

    def load():
        for name in modules:
            try:
                importlib.import_module(name)
            except ImportError:  # the step's own import says so, where it is needed
                return

    threading.Thread(target=load, name="armtrack-import", daemon=True).start()
