"""Many recordings at once: input lists and folders, one output per input, in parallel processes.

``fuse`` and ``report`` take several files or folders (every ``*.mcap`` and ROS 2 bag inside,
sorted; a bag folder itself is one recording). With
more than one input the output is a folder, and each input's result is named after it. Each
file is one job; ``jobs`` processes share them. A file that fails does not stop the others; the
failures are reported together at the end.
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

from armtrack.errors import ArmtrackError
from armtrack.formats.bag.folder import is_bag_folder


@dataclass(frozen=True)
class BatchFailure:
    source: str
    message: str


def expand_inputs(paths: list[str]) -> list[str]:
    """Files as given, a ROS 2 bag folder as one input, other folders replaced by their ``*.mcap``
    files and the bag folders in them (sorted); '-' only alone."""
    out: list[str] = []
    for p in paths:
        if p == "-" and len(paths) > 1:
            raise ArmtrackError("'-' (stdin) can only be the one input")
        if os.path.isdir(p) and not is_bag_folder(p):
            found = sorted(os.path.join(p, f) for f in os.listdir(p)
                           if f.endswith(".mcap") or is_bag_folder(os.path.join(p, f)))
            if not found:
                raise ArmtrackError(f"folder {p} holds no .mcap file and no ROS 2 bag")
            out += found
        else:
            out.append(p)
    if not out:
        raise ArmtrackError("no input file given")
    return out


def output_paths(inputs: list[str], output: str, suffix: str) -> list[str]:
    """Where each input's result goes: ``output`` itself for one input, else ``output/<stem><suffix>``."""
    if len(inputs) == 1:
        return [output]
    if output == "-":
        raise ArmtrackError("several inputs need an output folder (-o DIR), not stdout")
    if os.path.exists(output) and not os.path.isdir(output):
        raise ArmtrackError(f"several inputs need an output folder, and {output} is a file")
    os.makedirs(output, exist_ok=True)
    stems = [os.path.splitext(os.path.basename(os.path.normpath(p)))[0] for p in inputs]
    if len(set(stems)) != len(stems):
        raise ArmtrackError("two inputs have the same file name; their outputs would collide: rename one")
    return [os.path.join(output, stem + suffix) for stem in stems]


def _call(job):
    fn, source, target, kwargs = job
    try:
        return fn(source, target, **kwargs), None
    except ArmtrackError as e:
        return None, BatchFailure(source, str(e))


def run_batch(fn, inputs: list[str], outputs: list[str], jobs: int, **kwargs):
    """``fn(source, target, **kwargs)`` for every pair, ``jobs`` at a time; returns (results, failures)."""
    work = [(fn, s, t, kwargs) for s, t in zip(inputs, outputs)]
    if jobs <= 1 or len(work) == 1:
        done = [_call(w) for w in work]
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            done = list(pool.map(_call, work))
    results = [(s, r) for (_, s, _, _), (r, f) in zip(work, done) if f is None]
    failures = [f for _, f in done if f is not None]
    return results, failures


def raise_failures(failures: list[BatchFailure], total: int) -> None:
    if failures:
        detail = "; ".join(f"{f.source}: {f.message}" for f in failures)
        raise ArmtrackError(f"{len(failures)} of {total} files failed ({detail})")
