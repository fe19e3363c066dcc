"""Where a batch's tasks run: this process, a local process pool (``--jobs N``), or a Dask
cluster (``--scheduler ADDRESS``).

An engine takes ``(index, Task)`` pairs and yields ``(index, Outcome)`` pairs as the tasks
finish, in any order. A task that dies with its worker (killed, out of memory, a worker
without armtrack) becomes a failed Outcome; the batch goes on.

Dask is the optional ``armtrack[cluster]`` extra, imported only by :class:`DaskEngine`.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterable, Iterator

from armtrack.errors import ArmtrackError
from armtrack.pipeline.batch.run import Outcome, Task, run_task

#: how long to wait for a Dask scheduler to answer, s
CONNECT_TIMEOUT_S = 10


class InProcessEngine:
    """One task after the other, in this process."""

    in_process = True
    name = "in process"

    def run(self, tasks: Iterable[tuple[int, Task]]) -> Iterator[tuple[int, Outcome]]:
        for i, task in tasks:
            yield i, run_task(task)

    def close(self) -> None:
        pass


class ProcessPoolEngine:
    """``jobs`` local processes (each loads the compiled kernels once, then takes task after task)."""

    in_process = False

    def __init__(self, jobs: int):
        if jobs < 1:
            raise ArmtrackError("--jobs must be at least 1")
        self.jobs = jobs
        self.name = f"{jobs} local processes"

    def run(self, tasks: Iterable[tuple[int, Task]]) -> Iterator[tuple[int, Outcome]]:
        from concurrent.futures import ProcessPoolExecutor, as_completed

        tasks = list(tasks)
        if not tasks:
            return
        with ProcessPoolExecutor(max_workers=min(self.jobs, len(tasks))) as pool:
            futures = {pool.submit(run_task, task): (i, task) for i, task in tasks}
            for future in as_completed(futures):
                i, task = futures[future]
                yield i, _result(future, task, "a local worker process")

    def close(self) -> None:
        pass


class DaskEngine:
    """One task per input on the Dask cluster whose scheduler is at ``address``."""

    in_process = False

    def __init__(self, address: str):
        try:
            import distributed
        except ImportError:
            raise ArmtrackError("--scheduler (or DASK_SCHEDULER_ADDRESS) needs Dask: install the cluster extra, "
                                "pip install 'armtrack[cluster]', or use --jobs N on this machine") from None
        self.address = address
        try:
            self.client = distributed.Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as e:
            raise ArmtrackError(f"cannot reach the Dask scheduler at {address} ({type(e).__name__}: {e}); start "
                                f"one (dask scheduler) or check --scheduler / DASK_SCHEDULER_ADDRESS") from None
        workers = len(self.client.scheduler_info().get("workers", {}))
        self.name = f"Dask at {address} ({workers} workers)"

    @property
    def dashboard(self) -> str | None:
        """The cluster's own progress page (Dask's dashboard), where it has one."""
        try:
            return self.client.dashboard_link
        except Exception:  # noqa: BLE001 - no dashboard is no error
            return None

    def run(self, tasks: Iterable[tuple[int, Task]]) -> Iterator[tuple[int, Outcome]]:
        from distributed import as_completed

        tasks = list(tasks)
        if not tasks:
            return
        batch = uuid.uuid4().hex[:8]
        keys = [f"armtrack-{task.stage.replace(' ', '-')}-{os.path.basename(task.source.rstrip('/'))}-{batch}"
                for _, task in tasks]
        # a worker knows no working folder of ours: local paths go absolute (a shared filesystem's)
        sent = [_absolute(task) for _, task in tasks]
        futures = self.client.map(run_task, sent, key=keys, pure=False, retries=0)
        index = {future.key: (i, task) for future, (i, task) in zip(futures, tasks)}
        for future in as_completed(futures, loop=self.client.loop):
            i, task = index[future.key]
            outcome = _result(future, task, "a Dask worker")
            outcome.source, outcome.target = task.source, task.target  # as the user named them
            yield i, outcome

    def close(self) -> None:
        self.client.close()


def _absolute(task: Task) -> Task:
    from dataclasses import replace

    from armtrack.formats import remote
    from armtrack.pipeline.batch.stages import stage

    def absolute(path):
        return path if not path or path == "-" or remote.is_url(path) else os.path.abspath(remote.local_path(path))

    options = {k: absolute(v) if k in stage(task.stage).inputs and isinstance(v, str) else v
               for k, v in task.options.items()}
    return replace(task, source=absolute(task.source), target=absolute(task.target), options=options)


def _result(future, task: Task, where: str) -> Outcome:
    """The future's Outcome, or a failed one naming why the worker gave none."""
    try:
        return future.result()
    except (KeyboardInterrupt, SystemExit):
        raise
    except ModuleNotFoundError as e:
        message = f"{where} cannot import {e.name}: install armtrack (and its extras) on every worker"
    except BaseException as e:  # noqa: BLE001 - the worker died or could not run the task
        message = f"{where} gave no result ({type(e).__name__}: {e}); it may have run out of memory or been stopped"
    return Outcome(task.source, task.target, "failed", message=message)


def engine_for(jobs: int, scheduler: str | None):
    """The engine the options ask for."""
    if scheduler:
        return DaskEngine(scheduler)
    return InProcessEngine() if jobs <= 1 else ProcessPoolEngine(jobs)
