"""``armtrack report``: the paper's figures and a summary, as PNG, CSV, JSON and one HTML page."""

import click

from armtrack.cli.options import RECORDING, segment_option, truth_option
from armtrack.errors import ArmtrackError
from armtrack.pipeline.batch import expand_inputs, output_paths, raise_failures, run_batch
from armtrack.pipeline.report.write import report_file


@click.command("report")
@click.argument("files", nargs=-1, required=True, type=RECORDING)
@click.option("-o", "--output", required=True, type=click.Path(file_okay=False),
              help="Report folder to write (index.html, one PNG per figure, summary.csv, summary.json); "
                   "with several inputs, a folder of report folders named after them.")
@click.option("-j", "--jobs", type=click.IntRange(1), default=1, show_default=True,
              help="Reports drawn at once, each in its own process.")
@click.option("--pdf", is_flag=True, help="Also write report.pdf.")
@truth_option
@segment_option
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors.")
def command(files, output, jobs, pdf, truth, segment_map, quiet) -> None:
    """Figures and summary of fused or kinematics FILES: epsilon, attitude, errors, trajectories.

    \b
    Example:
      armtrack fuse sim.mcap -o fused.mcap && armtrack report fused.mcap -o report
    """
    inputs = expand_inputs(list(files))
    outputs = output_paths(inputs, output, "")
    results, failures = run_batch(report_file, inputs, outputs, jobs, pdf=pdf, truth=truth, segment_map=segment_map)
    if len(inputs) == 1 and failures:
        raise ArmtrackError(failures[0].message)
    if not quiet:
        for _, result in results:
            click.echo(result.to_text(), err=True)
    raise_failures(failures, len(inputs))
