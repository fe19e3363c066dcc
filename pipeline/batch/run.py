"""Many recordings at once: one task per input, run by an engine, summarized in batch.csv/json.

``fuse``, ``report``, ``kinematics``, ``calibrate apply`` and ``evaluate`` take several files or
folders (every ``*.mcap`` and ROS 2 bag inside, sorted; a bag folder itself is one recording),
local paths or fsspec URLs. With more than one input the output is a folder, each input's
result named after it, and the batch summary is written beside them.

Each input is one :class:`Task`, run by :func:`run_task` wherever the engine puts it (this
process, a local process pool, a Dask worker): URL inputs are staged locally, URL outputs
committed whole (:mod:`armtrack.formats.remote`). A task that fails fails alone: its
:class:`Outcome` carries its ``Error:`` message, and the others go on.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field

from armtrack.errors import ArmtrackError
from armtrack.formats import remote
from armtrack.formats.bag.folder import is_bag_folder
from armtrack.pipeline.batch.stages import stage, stem

#: the batch summary's files, beside the outputs
SUMMARY_CSV = "batch.csv"
SUMMARY_JSON = "batch.json"
STATUSES = ("done", "failed", "skipped")


@dataclass(frozen=True)
class Task:
    """One input's work: the stage's name, the input and output (paths or URLs), the stage's options."""

    stage: str
    source: str
    target: str
    options: dict = field(default_factory=dict)


@dataclass
class Outcome:
    """What a task did. status: done, failed or skipped (its output was there, whole);
    seconds: the task's own time, where it ran; figures: the stage's key figures (peak errors
    against truth where the recording has it); message: why it failed; text: what the stage
    printed."""

    source: str
    target: str
    status: str
    seconds: float = 0.0
    figures: dict = field(default_factory=dict)
    message: str = ""
    text: str = ""


def expand_inputs(paths: list[str]) -> list[str]:
    """Files as given, a ROS 2 bag folder as one input, other folders replaced by their ``*.mcap``
    files and the bag folders in them (sorted); URL folders by their ``*.mcap`` objects; '-' only alone."""
    out: list[str] = []
    for p in paths:
        p = os.fspath(p)
        if p == "-" and len(paths) > 1:
            raise ArmtrackError("'-' (stdin) can only be the one input")
        if remote.is_url(p):
            if not p.endswith(".mcap") and remote.is_dir(p):
                found = remote.list_recordings(p)
                if not found:
                    raise ArmtrackError(f"folder {p} holds no .mcap file")
                out += found
            else:
                out.append(p)
            continue
        local = remote.local_path(p)
        if os.path.isdir(local) and not is_bag_folder(local):
            found = sorted(os.path.join(local, f) for f in os.listdir(local)
                           if f.endswith(".mcap") or is_bag_folder(os.path.join(local, f)))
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
    if remote.exists(output) and not remote.is_dir(output):
        raise ArmtrackError(f"several inputs need an output folder, and {output} is a file")
    names = [stem(p) + suffix for p in inputs]
    if len(set(names)) != len(names):
        raise ArmtrackError("two inputs have the same file name; their outputs would collide: rename one")
    clash = sorted(set(names) & {SUMMARY_CSV, SUMMARY_JSON, "index.html"})
    if clash:
        raise ArmtrackError(f"an input's output would be named {clash[0]}, the batch summary's name: rename that input")
    remote.make_folder(output)
    return [remote.join(output, name) for name in names]


def run_task(task: Task) -> Outcome:
    """Run one task here: stage its URL inputs, run the stage, commit its output. Never raises
    for the task's own failure; that is the Outcome's."""
    spec = stage(task.stage)
    start = time.perf_counter()
    try:
        with contextlib.ExitStack() as stack:
            source = stack.enter_context(remote.staged_input(task.source))
            options = dict(task.options)
            for name in spec.inputs:
                if options.get(name) and remote.is_url(options[name]):
                    options[name] = stack.enter_context(remote.staged_input(options[name]))
            target = task.target and stack.enter_context(
                remote.committed_output(task.target, folder=spec.marker is not None, marker=spec.marker))
            text, figures = spec.call(source, target, options)
    except ArmtrackError as e:
        return Outcome(task.source, task.target, "failed", time.perf_counter() - start, message=str(e))
    except Exception as e:  # noqa: BLE001 - a bug fails its own file, not the batch
        return Outcome(task.source, task.target, "failed", time.perf_counter() - start,
                       message=f"internal error ({type(e).__name__}: {e}); please report it with this file")
    return Outcome(task.source, task.target, "done", time.perf_counter() - start, figures, text=text)


def in_process_only(paths: Iterable[str]) -> list[str]:
    """The paths that only this process can reach (``memory://``)."""
    return [p for p in paths if remote.protocol(p) == "memory"]


def run_batch(stage_name: str, inputs: list[str], outputs: list[str], options: dict, engine, *,
              skip_existing: bool = False, on_outcome: Callable[[Outcome], None] | None = None) -> list[Outcome]:
    """Every input through ``stage_name`` on ``engine``; the outcomes in the inputs' order.

    skip_existing: inputs whose output is already there, whole, are not run again (their row of a
    previous batch summary is carried over).
    """
    spec = stage(stage_name)
    memory = in_process_only([*inputs, *outputs])
    if memory and not engine.in_process:
        raise ArmtrackError(f"{memory[0]}: memory:// lives in one process; use --jobs 1, or file:// or "
                            f"object-store URLs for worker processes and clusters")
    on_outcome = on_outcome or (lambda outcome: None)
    outcomes: dict[int, Outcome] = {}
    previous = _previous_rows(outputs) if skip_existing and len(inputs) > 1 else {}
    tasks = []
    for i, (source, target) in enumerate(zip(inputs, outputs)):
        if skip_existing and remote.is_complete(target, mcap=spec.mcap, marker=spec.marker):
            row = previous.get(source, {})
            outcomes[i] = Outcome(source, target, "skipped", float(row.get("seconds", 0.0)), row.get("figures", {}),
                                  message="output already there")
            on_outcome(outcomes[i])
        else:
            tasks.append((i, Task(stage_name, source, target, options)))
    for i, outcome in engine.run(tasks):
        outcomes[i] = outcome
        on_outcome(outcome)
    return [outcomes[i] for i in range(len(inputs))]


def _previous_rows(outputs: list[str]) -> dict[str, dict]:
    """The rows of the batch summary a previous run left beside these outputs, by source."""
    folder = outputs[0].rsplit("/", 1)[0] if remote.is_url(outputs[0]) else os.path.dirname(outputs[0])
    path = remote.join(folder, SUMMARY_JSON)
    try:
        if not remote.is_complete(path):
            return {}
        with remote.staged_input(path) as local, open(local) as f:
            return {row["source"]: row for row in json.load(f).get("files", [])}
    except (ArmtrackError, OSError, ValueError, KeyError, TypeError, AttributeError):
        return {}  # an unreadable old summary only loses the skipped rows' figures


def summary_rows(outcomes: list[Outcome]) -> tuple[list[str], list[list]]:
    """The batch summary as a table: header and one row per input (figures as their own columns)."""
    figure_names = sorted({name for o in outcomes for name in o.figures})
    header = ["source", "status", "seconds", "output", "error", *figure_names]
    rows = [[o.source, o.status, f"{o.seconds:.3f}", o.target, o.message if o.status == "failed" else "",
             *(o.figures.get(name, "") for name in figure_names)] for o in outcomes]
    return header, rows


def write_summary(folder: str, stage_name: str, outcomes: list[Outcome], wall_s: float, engine: str) -> list[str]:
    """batch.csv and batch.json in ``folder`` (each written whole); returns their paths."""
    counts = {status: sum(o.status == status for o in outcomes) for status in STATUSES}
    files = []
    for o in outcomes:
        row = {**asdict(o), "seconds": round(o.seconds, 3)}
        row.pop("text")
        files.append(row)
    doc = {"stage": stage_name, "engine": engine, "wall_s": round(wall_s, 3),
           "totals": {"files": len(outcomes), **counts}, "files": files}
    header, rows = summary_rows(outcomes)
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    written = []
    for name, content in ((SUMMARY_CSV, text.getvalue()), (SUMMARY_JSON, json.dumps(doc, indent=2, default=float))):
        path = remote.join(folder, name)
        write_text(path, content)
        written.append(path)
    return written


def write_text(path: str, content: str) -> None:
    """A text file at ``path`` (local or URL), written whole or not at all."""
    from armtrack.formats.output import atomic_output

    with remote.committed_output(path) as local, atomic_output(local) as f:
        f.write(content.encode())


def failure_lines(outcomes: list[Outcome]) -> list[str]:
    """One ``Error:`` line per failed input, naming it."""
    return [f"Error: {o.message}" if o.source in o.message else f"Error: {o.source}: {o.message}"
            for o in outcomes if o.status == "failed"]


def failed_summary(outcomes: list[Outcome], summary: str | None) -> str | None:
    """The batch's closing error, if any input failed."""
    failed = [o for o in outcomes if o.status == "failed"]
    if not failed:
        return None
    where = f"; per file in {summary}" if summary else ""
    return f"{len(failed)} of {len(outcomes)} files failed, the others are done{where}"
