"""``armtrack report``: the paper's figures and a summary, as PNG, CSV, JSON and one HTML page."""

import click

from armtrack.cli.batch import batch_options, run_files
from armtrack.cli.options import RECORDING, segment_option, truth_option


@click.command("report")
@click.argument("files", nargs=-1, required=True, type=RECORDING)
@click.option("-o", "--output", required=True, type=click.Path(file_okay=False),
              help="Report folder to write (index.html, one PNG per figure, summary.csv, summary.json); "
                   "with several inputs, a folder of report folders named after them, with the study's "
                   "index.html and batch.csv / batch.json.")
@batch_options("Reports drawn")
@click.option("--pdf", is_flag=True, help="Also write report.pdf.")
@truth_option
@segment_option
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors.")
def command(files, output, jobs, scheduler, skip_existing, pdf, truth, segment_map, quiet) -> None:
    """Figures and summary of fused or kinematics FILES: epsilon, attitude, errors, trajectories.

    \b
    Example:
      armtrack fuse sim.mcap -o fused.mcap && armtrack report fused.mcap -o report
    """
    run_files("report", files, output, dict(pdf=pdf, truth=truth, segment_map=segment_map), jobs=jobs,
              scheduler=scheduler, skip_existing=skip_existing, quiet=quiet)
