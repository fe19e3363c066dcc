"""The options and the run that every command over several recordings shares (``--jobs``,
``--scheduler``, ``--skip-existing``): one library call per input, on the engine asked for."""

from __future__ import annotations

import time
import click
from click.core import ParameterSource

from armtrack.cli.progress import BatchProgress
from armtrack.errors import ArmtrackError
from armtrack.formats import remote
from armtrack.pipeline.batch.run import expand_inputs, failed_summary, failure_lines, output_paths, run_batch, write_summary
from armtrack.pipeline.batch.stages import stage


def batch_options(what: str):
    """``--jobs``, ``--scheduler`` and ``--skip-existing``; ``what``: what one task makes (``Files fused``)."""
    def decorate(f):
        f = click.option("--skip-existing", is_flag=True,
                         help="Skip inputs whose output is already there and complete (resume a batch).")(f)
        f = click.option("--scheduler", metavar="ADDRESS", envvar="DASK_SCHEDULER_ADDRESS",
                         help="Run one task per file on this Dask cluster (e.g. tcp://10.0.0.5:8786; default: "
                              "$DASK_SCHEDULER_ADDRESS). Needs the armtrack[cluster] extra.")(f)
        f = click.option("-j", "--jobs", type=click.IntRange(1), default=None,
                         help=f"{what} at once, each in its own process on this machine [default: 1].")(f)
        return f
    return decorate


def chosen_engine(jobs: int | None, scheduler: str | None):
    """--jobs or --scheduler (an explicit --jobs beats the environment's scheduler)."""
    from armtrack.pipeline.batch.engines import engine_for

    source = click.get_current_context().get_parameter_source("scheduler")
    if scheduler and jobs is not None:
        if source is ParameterSource.ENVIRONMENT:
            scheduler = None
        else:
            raise ArmtrackError("give --jobs or --scheduler, not both (on a cluster, its workers set the parallelism)")
    return engine_for(jobs or 1, scheduler or None)


def run_files(command: str, files, output: str | None, options: dict, *, jobs: int | None, scheduler: str | None,
              skip_existing: bool, quiet: bool, here: dict | None = None, text_to_stdout: bool = False) -> None:
    """``command`` (a stage of pipeline.stages) over FILES, with the stage's ``options``.

    One local input and no cluster: the stage runs here, as the command always did, with
    ``here`` added to its options (what only this path takes: a progress callback, extra
    outputs; those given are refused otherwise). Else a batch: a task per input on the engine
    asked for, a progress line, one ``Error:`` line per failed input, and batch.csv/json (and
    the stage's summary page) beside the outputs.
    """
    spec = stage(command)
    inputs = expand_inputs(list(files))
    outputs = output_paths(inputs, output, spec.suffix) if output is not None else [None] * len(inputs)
    several = len(inputs) > 1
    local = not any(remote.is_url(p) for p in [*inputs, *(o for o in outputs if o)])
    here = here or {}
    if not several and local and not scheduler:
        if skip_existing and outputs[0] and remote.is_complete(outputs[0], mcap=spec.mcap, marker=spec.marker):
            if not quiet:
                click.echo(f"{outputs[0]} is already there; skipped", err=True)
            return
        text, _ = spec.call(inputs[0], outputs[0], {**options, **here})
        if not quiet and text:
            click.echo(text, err=not text_to_stdout)
        return
    given = [name for name, value in here.items() if value and name in spec.local_options]
    if given:
        raise ArmtrackError(f"{spec.local_options[given[0]]} is for one local recording run here; leave it out for "
                            f"{'several' if several else 'a remote'} input{'s' if several else ''} or a cluster")
    engine = chosen_engine(jobs, scheduler)
    progress = BatchProgress(command, len(inputs), quiet or not several)
    if getattr(engine, "dashboard", None):
        progress.note(f"{engine.name}; its dashboard: {engine.dashboard}")
    start = time.perf_counter()
    try:
        outcomes = run_batch(command, inputs, outputs, options, engine, skip_existing=skip_existing,
                             on_outcome=progress)
    finally:
        engine.close()
    if not several:
        o = outcomes[0]
        if o.status == "failed":
            raise ArmtrackError(o.message)
        if not quiet and (o.text or o.status == "skipped"):
            click.echo(o.text or f"{o.target} is already there; skipped", err=not text_to_stdout)
        return
    summary = None
    if output is not None:
        summary = write_summary(output, command, outcomes, time.perf_counter() - start, engine.name)[0]
        if spec.page is not None:
            spec.page_writer()(output, outcomes)
    if not quiet:
        for o in outcomes:
            if o.status == "done" and o.text:
                click.echo(f"{o.source}:\n{o.text}", err=not text_to_stdout)
    for line in failure_lines(outcomes):
        click.echo(line, err=True)
    closing = failed_summary(outcomes, summary)
    if closing:
        raise ArmtrackError(closing)
