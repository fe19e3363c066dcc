"""The command line's process settings, made before numpy loads: each one measured on
``armtrack fuse`` of a 1 h recording (docs/benchmarks.md).

- BLAS threads: armtrack's matrices are 3x3 and 4x4, and the stages run their own threads;
  OpenBLAS's idle workers spun beside them (a tenth of fuse's CPU, on 2 cores).
- malloc: a stage streams blocks of a few MB; glibc gave each large array fresh pages from
  mmap and returned them on free, so every block paid page faults and zeroing (a second of
  system time per hour of data). The heap keeps them for reuse instead.
- The garbage collector is held off while the imports run (they make hundreds of thousands of
  objects that live as long as the process), and those are then frozen out of its walks.

A user's own environment settings win.
"""

from __future__ import annotations

import ctypes
import gc
import os
import sys

# mallopt's parameters (malloc.h)
M_TRIM_THRESHOLD = -1
M_TOP_PAD = -2
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD = 256 << 20  # arrays below this come from the heap, and go back to it
TRIM_THRESHOLD = 512 << 20  # free memory at the heap's top kept for the next block


def tune_process() -> None:
    """Before numpy is imported: BLAS single-threaded, malloc that reuses, the collector paused."""
    for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(name, "1")
    if sys.platform.startswith("linux") and not any(k.startswith("MALLOC_") for k in os.environ):
        try:
            libc = ctypes.CDLL(None)
            libc.mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)
            libc.mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD)
            libc.mallopt(M_TOP_PAD, 64 << 20)
        except (OSError, AttributeError):  # not glibc: its defaults
            pass
    gc.disable()


def imports_done() -> None:
    """After a command's imports: what they made is frozen, and the collector runs again."""
    gc.freeze()
    gc.enable()
