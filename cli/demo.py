"""``armtrack demo``: simulate -> calibrate -> fuse -> kinematics -> report, in one command."""

import click

from armtrack.cli.progress import Progress
from armtrack.pipeline.recordings.demo import run_demo


@click.command("demo")
@click.option("-o", "--output", default="armtrack-demo", show_default=True, type=click.Path(file_okay=False),
              help="Folder for the demo's files and its report.")
@click.option("--seed", type=int, default=1, show_default=True, help="Seeds the simulated session.")
@click.option("-q", "--quiet", is_flag=True, help="Print only where the report is.")
def command(output, seed, quiet) -> None:
    """Run the whole pipeline on a simulated session of the paper's hardware, and report.

    Prints where the report is, and the paper's headline numbers beside this run's.
    """
    result = run_demo(output, seed=seed, progress=Progress("demo", quiet))
    click.echo(result.to_text().splitlines()[0] if quiet else result.to_text())
