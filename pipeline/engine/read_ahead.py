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
